"""File edges: reading G-code safely and writing atomically (temporary file, then rename)."""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

from .errors import InputError

__all__ = ["open_gcode_lines", "atomic_write", "BINARY_MAGIC", "read_text_lines", "write_json"]

BINARY_MAGIC = b"GCDE"
ENCODING = "utf-8"
ERRORS = "surrogateescape"  # odd bytes pass through byte-identical


def _check_binary(head: bytes, name: str) -> None:
    if head.startswith(BINARY_MAGIC):
        raise InputError(
            "this is binary G-code (.bgcode, PrusaSlicer 2.7+), which gcodemag cannot read; in "
            "PrusaSlicer switch off Printer Settings > General > Firmware > 'Supports binary G-code' "
            "(binary_gcode = 0) and export again", file=name)
    if b"\x00" in head[:4096]:
        raise InputError("this does not look like G-code text (it contains NUL bytes)", file=name)


@contextlib.contextmanager
def open_gcode_lines(path: str) -> Iterator[Iterable[str]]:
    """Yield an iterator over the lines of a G-code file (``-`` for stdin), line endings kept."""
    if path == "-":
        raw = sys.stdin.buffer
        head = raw.peek(4096)[:4096] if hasattr(raw, "peek") else b""
        _check_binary(head, "<stdin>")
        import io
        stream = io.TextIOWrapper(raw, encoding=ENCODING, errors=ERRORS, newline="")
        yield stream
        return
    p = Path(path)
    try:
        with open(p, "rb") as fb:
            head = fb.read(4096)
    except FileNotFoundError:
        raise InputError("no such file", file=path) from None
    except IsADirectoryError:
        raise InputError("is a directory, not a G-code file", file=path) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror}", file=path) from None
    _check_binary(head, path)
    with open(p, encoding=ENCODING, errors=ERRORS, newline="") as f:
        yield f


def read_text_lines(path: str) -> list[str]:
    with open_gcode_lines(path) as lines:
        return list(lines)


def atomic_write(path: str, chunks: Iterable[str]) -> None:
    """Write ``chunks`` to ``path`` through a temporary file in the same folder, then rename.

    If anything fails while the chunks are produced, the temporary file is removed and ``path`` is
    left as it was (the user's input is never truncated or half-written). ``-`` writes to stdout.
    """
    if path == "-":
        out = sys.stdout
        for c in chunks:
            out.write(c)
        out.flush()
        return
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise InputError(f"cannot write here: {exc.strerror}", file=path) from None
    try:
        with os.fdopen(fd, "w", encoding=ENCODING, errors=ERRORS, newline="") as f:
            for c in chunks:
                f.write(c)
            f.flush()
            os.fsync(f.fileno())
        with contextlib.suppress(OSError):
            if target.exists():
                os.chmod(tmp, target.stat().st_mode & 0o7777)
            else:
                mask = os.umask(0)
                os.umask(mask)
                os.chmod(tmp, 0o666 & ~mask)
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_json(path: str, data: dict) -> None:
    """Write ``data`` as indented JSON, atomically (numpy scalars and arrays as plain values)."""
    atomic_write(path, [json.dumps(data, indent=2, default=_json_default) + "\n"])


def _json_default(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
