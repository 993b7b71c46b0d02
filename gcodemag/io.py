"""File edges: reading G-code safely and writing atomically (temporary files, then rename).

Inputs. A regular file is opened once per pass and its first bytes are checked (binary G-code, NUL
bytes) through the same open file. Anything else that can be read only once (stdin ``-``, a FIFO,
``/dev/fd/N`` from a shell's process substitution, a character device, a socket) is copied once
into a temporary file, the *spool*, on its first use; every later pass over the same name reads the
spool, so a source is never read twice. Spools are removed by :func:`remove_spools` (the CLI calls it
on its way out; it is also registered with :mod:`atexit`).

Outputs. :class:`Outputs` stages every output of a command beside its target before any input is
read (a missing folder, a directory, a read-only place fails at once), refuses an output that is one
of the inputs (compared by device and inode, so symlinks and hard links count), and renames all of
them into place only when everything succeeded. On any error, or an interrupt, the temporaries are
removed and nothing the user owns is changed.
"""

from __future__ import annotations

import atexit
import contextlib
import io as _io
import json
import os
import stat
import sys
import tempfile
import threading
from pathlib import Path
from typing import Iterable, Iterator

from .errors import InputError

__all__ = ["open_gcode_lines", "atomic_write", "BINARY_MAGIC", "read_text_lines", "check_input",
           "readable_path", "spooled", "display_name", "remove_spools", "Outputs", "same_file",
           "write_json", "json_text", "input_files"]

BINARY_MAGIC = b"GCDE"
ENCODING = "utf-8"
ERRORS = "surrogateescape"  # odd bytes pass through byte-identical
_HEAD = 4096
_COPY = 1 << 20

#: given name -> spool path, and spool path -> given name (for messages)
_SPOOLS: dict[str, str] = {}
_NAMES: dict[str, str] = {}
_OWNER = os.getpid()  # a forked worker must not remove its parent's spools


def _mesh_kind(head: bytes) -> str | None:
    """The kind of mesh file ``head`` begins, or None: a mesh passed where G-code belongs is the
    commonest first mistake (it needs slicing), and should say so rather than read as 0 moves."""
    text = head.lstrip()[:512].lower()
    if text.startswith(b"solid") and b"facet" in head.lower():
        return "an ASCII STL mesh"
    if text.startswith(b"<?xml") and b"<amf" in text:
        return "an AMF mesh"
    if any(ln.startswith(b"v ") for ln in head.splitlines()[:64]) and b"\nf " in head:
        return "an OBJ mesh"
    if head.startswith(b"ply\n") or head.startswith(b"ply\r\n"):
        return "a PLY mesh"
    if head.startswith(b"PK\x03\x04") and b"3D/3dmodel.model" in head:
        return "a 3MF project"
    if b"\x00" in head and len(head) >= 84:
        n = int.from_bytes(head[80:84], "little")
        # binary STL: an 80-byte header, a count, 50 bytes a triangle; the first normal is a unit vector
        import struct
        nx, ny, nz = struct.unpack("<3f", head[84:96]) if len(head) >= 96 else (0.0, 0.0, 1.0)
        if n > 0 and abs(nx * nx + ny * ny + nz * nz - 1.0) < 1e-3 or (n > 0 and nx == ny == nz == 0.0):
            return "a binary STL mesh"
    return None


def _check_binary(head: bytes, name: str) -> None:
    mesh = _mesh_kind(head)
    if mesh is not None:
        raise InputError(f"this is {mesh}, not G-code: slice it first (PrusaSlicer, Cura, OrcaSlicer, ...) "
                         "and give gcodemag the G-code the slicer exports", file=name)
    if head.startswith(BINARY_MAGIC):
        raise InputError(
            "this is binary G-code (.bgcode, PrusaSlicer 2.7+), which gcodemag cannot read; in "
            "PrusaSlicer switch off Printer Settings > General > Firmware > 'Supports binary G-code' "
            "(binary_gcode = 0) and export again", file=name)
    if b"\x00" in head[:_HEAD]:
        raise InputError("this does not look like G-code text (it contains NUL bytes)", file=name)


def _os_error(exc: OSError, name: str, what: str = "cannot read") -> InputError:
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
        raise _os_error(exc, path) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"is a directory, not a {what}", file=path)
    if stat.S_ISREG(st.st_mode):
        try:
            with open(path, "rb") as f:
                f.read(1)
        except OSError as exc:
            raise _os_error(exc, path) from None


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
                    raise _os_error(exc, path) from None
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
            raise _os_error(exc, name) from None
        if not checked and (len(head) < _HEAD or not block):
            head += block[:_HEAD]
            if len(head) >= _HEAD or not block:
                _check_binary(head[:_HEAD], name)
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


#: The inputs being read now, for a progress display in another thread: name -> [fd, size, pass].
#: Only this module adds and removes entries, under the lock, before the file is closed.
_READING: dict[str, list[int]] = {}
_PASSES: dict[str, int] = {}
_READING_LOCK = threading.Lock()


def reading_progress() -> tuple[str, int, int, int] | None:
    """(name, bytes read, size in bytes, pass) of the input opened last that is still open, or None.

    Read from the operating system's file position, so it costs the reader nothing; the position
    runs ahead of the lines handed out by at most one buffer. ``pass`` counts the times the same
    input was opened by this process (``process`` reads a file twice for some maps).
    """
    with _READING_LOCK:
        if not _READING:
            return None
        name, (fd, size, n) = next(reversed(_READING.items()))
        try:
            pos = os.lseek(fd, 0, os.SEEK_CUR)
        except OSError:
            return None
    return name, min(pos, size), size, n


@contextlib.contextmanager
def _registered(name: str, raw) -> Iterator[None]:
    try:
        fd, size = raw.fileno(), os.fstat(raw.fileno()).st_size
    except (OSError, ValueError):
        yield
        return
    with _READING_LOCK:
        _PASSES[name] = _PASSES.get(name, 0) + 1
        _READING[name] = [fd, size, _PASSES[name]]
    try:
        yield
    finally:
        with _READING_LOCK:
            _READING.pop(name, None)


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
        raise _os_error(exc, name) from None
    with raw:
        try:
            head = raw.peek(_HEAD)[:_HEAD]
        except OSError as exc:
            raise _os_error(exc, name) from None
        _check_binary(head, name)
        with _io.TextIOWrapper(raw, encoding=ENCODING, errors=ERRORS, newline="") as text, \
                _registered(name, raw):
            yield text


def read_text_lines(path: str) -> list[str]:
    with open_gcode_lines(path) as lines:
        return list(lines)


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

    def __init__(self, path: str, label: str) -> None:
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
            raise _os_error(exc, path, "cannot write") from None
        if st is not None and stat.S_ISDIR(st.st_mode):
            raise InputError(f"{label} is a directory; give a file name", file=path)
        if st is not None and not stat.S_ISREG(st.st_mode):
            self.direct = True  # a device or a FIFO: written as it is, never replaced
            try:
                self.stream = open(path, "w", encoding=ENCODING, errors=ERRORS, newline="")
            except OSError as exc:
                raise _os_error(exc, path, "cannot write") from None
            return
        # Through a symbolic link: replace the file it points to, and keep the link.
        self.target = os.path.realpath(path)
        if st is not None:
            self.links = st.st_nlink
        directory = os.path.dirname(self.target) or "."
        if not os.path.isdir(directory):
            raise InputError(f"cannot write the {label}: its folder does not exist", file=path)
        try:
            fd, self.tmp = tempfile.mkstemp(prefix=f".{os.path.basename(self.target)}.",
                                            suffix=".tmp", dir=directory)
        except OSError as exc:
            raise InputError(f"cannot write {label} here: {exc.strerror}", file=path) from None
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
        s = _Staged(path, label)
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
    """The files a command reads, by label, for :class:`gcodemag.io.Outputs` (no output may name
    one): the G-code, the pole map and its meshes, the profile and the profiles it extends."""
    files: dict[str, list[str]] = {}
    if input is not None:
        files["input"] = [str(input)]
    if pole_map is not None:
        map_files = _map_files(pole_map)
        files["pole map"] = map_files[:1]
        files["mesh of the pole map"] = map_files[1:]
    from .profiles import resolve_profile
    files["profile"] = list(resolve_profile(profile).files)
    return files


def _map_files(pole_map) -> list[str]:
    """The pole map's file and the mesh files its regions name (outputs may not overwrite them)."""
    from .polemap import PoleMap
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
