"""Writing outputs atomically: staged beside their targets, committed together, never over an input.

:class:`Outputs` stages every output of a command beside its target before any input is read (a
missing folder, a directory, a read-only place fails at once), refuses an output that is one of the
inputs (compared by device and inode, so symlinks and hard links count), and renames all of them
into place only when everything succeeded. On any error, or an interrupt, the temporaries are
removed and nothing the user owns is changed.
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import sys
import signal
import tempfile
import threading
from pathlib import Path
from typing import Iterable

from gcodemag.errors import InputError
from gcodemag.files.inputs import ENCODING, ERRORS, os_error

__all__ = ["Outputs", "atomic_write", "write_through_temporary", "write_json", "json_text", "input_files",
           "same_file"]


def same_file(a: str, b: str) -> bool:
    """Whether two paths name the same file (device and inode: symlinks and hard links count)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


class _Staged:
    """One output: a temporary file beside the target (or the stream itself for ``-`` and for
    targets that are not regular files, such as ``/dev/null`` or a FIFO, which cannot be renamed
    over)."""

    def __init__(self, path: str, label: str, register=None) -> None:
        self.path = path
        self.label = label
        self.tmp: str | None = None
        self.stream = None
        self.direct = path == "-"
        self.target = path
        self.links = 1
        self.stale: list[str] = []
        if self.direct:
            return
        try:
            st = os.stat(path)
        except FileNotFoundError:
            st = None
        except OSError as exc:
            raise os_error(exc, path, "cannot write") from None
        if st is not None and stat.S_ISDIR(st.st_mode):
            raise InputError(f"{label} is a directory; give a file name", file=path)
        if st is not None and not stat.S_ISREG(st.st_mode):
            self.direct = True  # a device or a FIFO: written as it is, never replaced
            try:
                self.stream = open(path, "w", encoding=ENCODING, errors=ERRORS, newline="")
            except OSError as exc:
                raise os_error(exc, path, "cannot write") from None
            return
        # Through a symbolic link: replace the file it points to, and keep the link.
        self.target = os.path.realpath(path)
        if st is not None:
            self.links = st.st_nlink
        directory = os.path.dirname(self.target) or "."
        if not os.path.isdir(directory):
            raise InputError(f"cannot write the {label}: its folder does not exist", file=path)
        # A Ctrl-C between creating the temporary file and its owner knowing of it would leave it
        # behind: the terminating signals wait until it is registered (the owner's abort removes it).
        with _signals_held():
            try:
                fd, self.tmp = tempfile.mkstemp(prefix=f".{os.path.basename(self.target)}.",
                                                suffix=".tmp", dir=directory)
            except OSError as exc:
                raise InputError(f"cannot write {label} here: {exc.strerror}", file=path) from None
            if register is not None:
                register(self)
        self.stream = os.fdopen(fd, "w", encoding=ENCODING, errors=ERRORS, newline="")
        #: temporaries of this target left by a run that was killed (SIGKILL, a power cut); they
        #: are reported, not removed, as another run may be writing one right now
        prefix = f".{os.path.basename(self.target)}."
        with contextlib.suppress(OSError):
            self.stale = sorted(os.path.join(directory, n) for n in os.listdir(directory)
                                if n.startswith(prefix) and n.endswith(".tmp")
                                and os.path.join(directory, n) != self.tmp)

    def write(self, chunks: Iterable[str]) -> None:
        try:
            if self.path == "-":
                sys.stdout.flush()
                out = getattr(sys.stdout, "buffer", None)
                if out is None:  # a text-only stream (a notebook's, say)
                    out, encode = sys.stdout, False
                else:
                    encode = True
                for c in chunks:
                    out.write(c.encode(ENCODING, ERRORS) if encode else c)
                out.flush()
                return
            out = self.stream
            for c in chunks:
                out.write(c)
            out.flush()
            if self.tmp is not None:
                os.fsync(out.fileno())
        except OSError as exc:
            if self.path == "-":
                _silence_stdout()
            name = "<stdout>" if self.path == "-" else self.path
            raise InputError(f"cannot write {self.label}: {exc.strerror or exc}", file=name) from None

    def commit(self) -> None:
        if self.tmp is None:
            if self.stream is not None:
                self._close()
            return
        self._close()
        with contextlib.suppress(OSError):
            if os.path.exists(self.target):
                st = os.stat(self.target)
                os.chmod(self.tmp, st.st_mode & 0o7777)
                os.chown(self.tmp, st.st_uid, st.st_gid)
            else:
                mask = os.umask(0)
                os.umask(mask)
                os.chmod(self.tmp, 0o666 & ~mask)
        try:
            os.replace(self.tmp, self.target)
        except OSError as exc:
            raise InputError(f"cannot write {self.label}: {exc.strerror}", file=self.path) from None
        self.tmp = None

    def _close(self) -> None:
        stream, self.stream = self.stream, None
        try:
            stream.close()
        except OSError as exc:
            raise InputError(f"cannot write {self.label}: {exc.strerror}", file=self.path) from None

    def abort(self) -> None:
        if self.stream is not None and self.path != "-":
            with contextlib.suppress(OSError):
                self.stream.close()
            self.stream = None
        if self.tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.tmp)
            self.tmp = None


_HELD_SIGNALS = {getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n)}


@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT/SIGTERM/SIGHUP for a few system calls (they are delivered, and their handlers
    run, when the block ends). Only the main thread runs Python's signal handlers; elsewhere, or
    without pthread_sigmask, nothing is held."""
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _silence_stdout() -> None:
    """After stdout failed (a full disk, a closed pipe), keep Python's exit from failing again on
    the text still buffered there."""
    with contextlib.suppress(OSError, ValueError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


class Outputs:
    """All the outputs of one command, committed together.

    >>> with Outputs(inputs={"input": "part.gcode"}) as outs:          # doctest: +SKIP
    ...     gcode = outs.add("part.mag.gcode", "output")
    ...     gcode.write(lines)
    ... # renamed into place here, only if the block succeeded

    ``inputs`` maps a label ("input", "pole map", ...) to a path (or a list of paths); an output
    naming one of them is refused, except the one given as ``in_place``. Nothing is renamed unless
    the block succeeds; the renames then happen in the order the outputs were added.
    """

    def __init__(self, inputs: dict[str, str | Iterable[str] | None] | None = None,
                 in_place: str | None = None) -> None:
        self.inputs: list[tuple[str, str]] = []
        for label, paths in (inputs or {}).items():
            if paths is None:
                continue
            for p in ([paths] if isinstance(paths, (str, os.PathLike)) else paths):
                if p is not None and str(p) != "-":
                    self.inputs.append((label, str(p)))
        self.in_place = in_place
        self.staged: list[_Staged] = []

    def check(self, path: str | None, label: str) -> None:
        """Refuse ``path`` if it names an input or an output already added."""
        if path is None:
            return
        if path == "-":
            if any(s.path == "-" for s in self.staged):
                raise InputError(f"{label} and another output both go to stdout; give a file name")
            return
        for what, p in self.inputs:
            if same_file(path, p) and not (self.in_place is not None and what == "input"
                                           and label == "output" and same_file(path, self.in_place)):
                raise InputError(f"{label} would overwrite the {what} {p}; give another name",
                                 file=path)
        for s in self.staged:
            if s.path != "-" and (same_file(path, s.path) or os.path.realpath(path) == s.target):
                raise InputError(f"{label} and {s.label} name the same file", file=path)

    def add(self, path: str, label: str) -> _Staged:
        self.check(path, label)
        s = _Staged(path, label, register=self.staged.append)
        if s not in self.staged:      # "-", a device or a FIFO: no temporary file to register
            self.staged.append(s)
        return s

    def probe(self, path: str | None, label: str) -> None:
        """Check ``path`` as :meth:`add` does (not an input, its folder writable) for an output that
        something else writes later; nothing is left behind."""
        if path is None:
            return
        s = self.add(path, label)
        self.staged.remove(s)
        s.abort()

    def commit(self) -> None:
        for s in self.staged:
            s.commit()

    def abort(self) -> None:
        for s in self.staged:
            s.abort()

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, typ, exc, tb) -> None:
        if typ is not None:
            self.abort()
            return
        try:
            self.commit()
        except BaseException:
            self.abort()
            raise


def atomic_write(path: str, chunks: Iterable[str]) -> None:
    """Write ``chunks`` to ``path`` through a temporary file in the same folder, then rename.

    If anything fails while the chunks are produced, the temporary file is removed and ``path`` is
    left as it was (the user's input is never truncated or half-written). ``-`` writes to stdout.
    """
    with Outputs() as outs:
        outs.add(path, "output").write(chunks)


def write_through_temporary(output: str, write) -> None:
    """``write(tmp_path)`` a file that a library writes by name (matplotlib, trimesh) through a
    temporary file beside ``output``, then rename it into place (no half-written pictures)."""
    target = Path(output)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=target.suffix,
                               dir=str(target.parent) or ".")
    os.close(fd)
    try:
        write(tmp)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes 0600; a picture is an ordinary file
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json(path: str, data: dict) -> None:
    """Write ``data`` as indented JSON, atomically (numpy scalars and arrays as plain values)."""
    atomic_write(path, [json_text(data)])


def json_text(data: dict) -> str:
    return json.dumps(data, indent=2, default=_json_default) + "\n"


def _json_default(o):
    import numpy as np
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)


def input_files(input: str | None = None, pole_map=None, profile=None) -> dict[str, list[str]]:
    """The files a command reads, by label, for :class:`Outputs` (no output may name
    one): the G-code, the pole map and its meshes, the profile and the profiles it extends."""
    files: dict[str, list[str]] = {}
    if input is not None:
        files["input"] = [str(input)]
    if pole_map is not None:
        map_files = _map_files(pole_map)
        files["pole map"] = map_files[:1]
        files["mesh of the pole map"] = map_files[1:]
    from gcodemag.profiles import resolve_profile
    files["profile"] = list(resolve_profile(profile).files)
    return files


def _map_files(pole_map) -> list[str]:
    """The pole map's file and the mesh files its regions name (outputs may not overwrite them)."""
    from gcodemag.polemap import PoleMap
    if pole_map is None or isinstance(pole_map, PoleMap):
        return []
    path = Path(pole_map)
    files = [str(path)]
    try:
        import tomllib
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        for region in data.get("region", []) if isinstance(data.get("region"), list) else []:
            mesh = region.get("mesh") if isinstance(region, dict) else None
            if isinstance(mesh, dict) and isinstance(mesh.get("file"), str):
                files.append(str(path.parent / mesh["file"]))
    except (OSError, ValueError):
        pass  # the map loaded already; this only widens the check
    return files
