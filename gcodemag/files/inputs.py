"""Reading G-code inputs safely: once per pass for a file, once in all for stdin and FIFOs.

A regular file is opened once per pass and its first bytes are checked (meshes, binary G-code, NUL
bytes: :mod:`gcodemag.files.refusals`) through the same open file. Anything else that can be read
only once (stdin ``-``, a FIFO, ``/dev/fd/N`` from a shell's process substitution, a character
device, a socket) is copied once into a temporary file, the *spool*, on its first use; every later
pass over the same name reads the spool, so a source is never read twice. Spools are removed by
:func:`remove_spools` (the CLI calls it on its way out; it is also registered with :mod:`atexit`).
"""

from __future__ import annotations

import atexit
import contextlib
import io as _io
import os
import stat
import sys
import tempfile
from typing import Iterable, Iterator

from gcodemag.errors import InputError
from gcodemag.files.read_progress import registered
from gcodemag.files.refusals import HEAD_BYTES, refuse_non_gcode

__all__ = ["open_gcode_lines", "read_text_lines", "check_input", "readable_path", "spooled", "display_name",
           "remove_spools", "os_error", "ENCODING", "ERRORS"]

ENCODING = "utf-8"
ERRORS = "surrogateescape"  # odd bytes pass through byte-identical
_COPY = 1 << 20

#: given name -> spool path, and spool path -> given name (for messages)
_SPOOLS: dict[str, str] = {}
_NAMES: dict[str, str] = {}
_OWNER = os.getpid()  # a forked worker must not remove its parent's spools


def os_error(exc: OSError, name: str, what: str = "cannot read") -> InputError:
    """The one-line :class:`InputError` for an ``OSError`` on ``name`` (``what``: the verb that failed)."""
    if isinstance(exc, FileNotFoundError):
        return InputError("no such file", file=name)
    if isinstance(exc, IsADirectoryError):
        return InputError("is a directory, not a file", file=name)
    return InputError(f"{what}: {exc.strerror or exc}", file=name)


def _read_once(path: str) -> bool:
    """Whether ``path`` can be read only once: a FIFO (``/dev/fd/N`` of a pipe too), a character
    or block device, a socket."""
    try:
        mode = os.stat(path).st_mode
    except OSError:
        return False  # let the open report it
    return stat.S_ISFIFO(mode) or stat.S_ISCHR(mode) or stat.S_ISBLK(mode) or stat.S_ISSOCK(mode)


def check_input(path: str, what: str = "file") -> None:
    """Raise :class:`InputError` (one line) unless ``path`` is ``-`` or something readable.

    A regular file is opened and one byte read (that finds permissions and I/O errors); a FIFO or a
    device is not touched (reading it would consume it), only its existence checked.
    """
    if path == "-" or path in _SPOOLS:
        return
    try:
        st = os.stat(path)
    except FileNotFoundError:
        if os.path.islink(path):
            raise InputError(f"the symbolic link points to a missing {what}", file=path) from None
        raise InputError("no such file", file=path) from None
    except OSError as exc:
        raise os_error(exc, path) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"is a directory, not a {what}", file=path)
    if stat.S_ISREG(st.st_mode):
        try:
            with open(path, "rb") as f:
                f.read(1)
        except OSError as exc:
            raise os_error(exc, path) from None


def display_name(path: str) -> str:
    """The name the user gave for a spooled input (``<stdin>`` for ``-``), else ``path``."""
    return _NAMES.get(str(path), str(path))


def readable_path(path: str) -> str:
    """A path that can be read any number of times with the same bytes: ``path`` itself for a
    regular file, else (stdin, FIFO, device) the spool, made on the first call."""
    path = str(path)
    if path in _SPOOLS:
        return _SPOOLS[path]
    if path != "-" and not _read_once(path):
        return path
    return _spool(path)


def _spool(path: str) -> str:
    name = "<stdin>" if path == "-" else path
    # In a private folder under the input's own base name, so that whatever shows the file's name
    # (a picture's title) shows the same as for a regular file.
    folder = tempfile.mkdtemp(prefix="gcodemag-input-")
    tmp = os.path.join(folder, "stdin" if path == "-" else (os.path.basename(path) or "input"))
    _SPOOLS[path] = tmp
    _NAMES[tmp] = name
    try:
        with open(tmp, "xb") as out:
            if path == "-":
                _copy(sys.stdin.buffer, out, name)
            else:
                try:
                    src = open(path, "rb")
                except OSError as exc:
                    raise os_error(exc, path) from None
                with src:
                    _copy(src, out, name)
    except BaseException:
        remove_spools([path])
        raise
    return tmp


def _copy(src, out, name: str) -> None:
    head = b""
    checked = False
    read = getattr(src, "read1", src.read)  # what a pipe has now, not a full block
    while True:
        try:
            block = read(_COPY)
        except OSError as exc:
            raise os_error(exc, name) from None
        if not checked and (len(head) < HEAD_BYTES or not block):
            head += block[:HEAD_BYTES]
            if len(head) >= HEAD_BYTES or not block:
                refuse_non_gcode(head[:HEAD_BYTES], name)
                checked = True
        if not block:
            return
        try:
            out.write(block)
        except OSError as exc:
            raise InputError(f"cannot keep a copy of this input in {tempfile.gettempdir()}: "
                             f"{exc.strerror}", file=name) from None


@contextlib.contextmanager
def spooled(path: str) -> Iterator[str]:
    """``with spooled(path) as p``: ``p`` is :func:`readable_path`; a spool made here is removed at
    the end of the block."""
    made = str(path) not in _SPOOLS
    try:
        yield readable_path(path)
    finally:
        if made:
            remove_spools([str(path)])


def remove_spools(paths: Iterable[str] | None = None) -> None:
    """Remove the spools of ``paths`` (default: all) made by this process."""
    if os.getpid() != _OWNER:
        return
    for given in list(_SPOOLS) if paths is None else list(paths):
        tmp = _SPOOLS.pop(given, None)
        if tmp is not None:
            _NAMES.pop(tmp, None)
            with contextlib.suppress(OSError):
                os.unlink(tmp)
            with contextlib.suppress(OSError):
                os.rmdir(os.path.dirname(tmp))


atexit.register(remove_spools)



@contextlib.contextmanager
def open_gcode_lines(path: str) -> Iterator[Iterable[str]]:
    """Yield an iterator over the lines of a G-code file (``-`` for stdin), line endings kept.

    Opening the same stdin, FIFO or device name again yields the same lines (see the module).
    """
    name = "<stdin>" if path == "-" else display_name(path)
    real = readable_path(path)
    try:
        raw = open(real, "rb")
    except OSError as exc:
        raise os_error(exc, name) from None
    with raw:
        try:
            head = raw.peek(HEAD_BYTES)[:HEAD_BYTES]
        except OSError as exc:
            raise os_error(exc, name) from None
        refuse_non_gcode(head, name)
        with _io.TextIOWrapper(raw, encoding=ENCODING, errors=ERRORS, newline="") as text, \
                registered(name, raw):
            yield text


def read_text_lines(path: str) -> list[str]:
    with open_gcode_lines(path) as lines:
        return list(lines)
