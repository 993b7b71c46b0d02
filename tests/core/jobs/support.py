"""What the two-process pipeline tests (``jobs=2``) share: fork accounting through real fork hooks,
/proc process inspection, the processors and inputs they run.

Everything is real: the real fork (multiprocessing "fork" context), real files in tmp_path, real
signals, the real CLI in a subprocess. No mocks.
"""

from __future__ import annotations

import fcntl
import multiprocessing
import os
import pickle
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcodemag.api import resolve_map, resolve_profile
from gcodemag.files.inputs import open_gcode_lines
from gcodemag.polemap import PoleMap
from gcodemag.frame import part_offset
from gcodemag.process import Processor
from gcodemag.process_options import ProcessOptions
from gcodemag.process_worker import chunks as _chunks

LINUX_FORK = pytest.mark.skipif(
    not sys.platform.startswith("linux") or "fork" not in multiprocessing.get_all_start_methods(),
    reason="the two-process pipeline forks; these tests read /proc")

ROOT = Path(__file__).resolve().parents[3]
SAMPLES = ROOT / "samples"
BAR = SAMPLES / "bar-snns.toml"
CAPSULE = SAMPLES / "capsule-nssn-snns.toml"
WORKER_NAME = "gcodemag-analysis"
PIPE_BUF = getattr(select, "PIPE_BUF", 4096)
F_GETPIPE_SZ = getattr(fcntl, "F_GETPIPE_SZ", 1032)

# A bed-frame map (no part offset to compute): stripes N|S every 5 mm along X from 0 to 40.
STRIPES_TOML = """\
version = 1
frame = "bed"
default = "off"

[[region]]
name = "stripes"
everywhere = true
stripes = { axis = "x", from = 0.0, to = 40.0, pattern = "NSNSNSNS" }
"""


# -- fork accounting and fault injection through real fork hooks ----------------------------------
_FORKS = [0]            # forks made by this (pytest) process, counted in the parent after each fork
_KILL_NEXT_CHILD = [False]   # armed: the next forked child SIGKILLs itself right after the fork


def _after_fork_parent() -> None:
    _FORKS[0] += 1


def _after_fork_child() -> None:
    if _KILL_NEXT_CHILD[0]:
        os.kill(os.getpid(), signal.SIGKILL)


os.register_at_fork(after_in_parent=_after_fork_parent, after_in_child=_after_fork_child)


# -- processes -------------------------------------------------------------------------------------
def _stat(pid: int) -> tuple[str, int] | None:
    """(state, parent pid) of a process, None if there is none."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            text = f.read()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], int(fields[1])


def _children_of(pid: int) -> set[int]:
    """Every process whose parent is ``pid`` (zombies included: a child not waited for shows)."""
    out = set()
    for name in os.listdir("/proc"):
        if name.isdigit():
            st_ = _stat(int(name))
            if st_ is not None and st_[1] == pid:
                out.add(int(name))
    return out


def _running(pid: int) -> bool:
    st_ = _stat(pid)
    return st_ is not None and st_[0] not in ("Z", "X")


def _cmdline(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().replace(b"\0", b" ").decode(errors="replace")
    except (FileNotFoundError, ProcessLookupError):
        return ""


def _running_mentioning(marker: str) -> list[int]:
    """Live processes (not zombies) whose command line contains ``marker`` (a unique tmp path)."""
    return [int(n) for n in os.listdir("/proc")
            if n.isdigit() and int(n) != os.getpid() and marker in _cmdline(int(n))
            and _running(int(n))]


def _workers():
    return [p for p in multiprocessing.active_children() if p.name == WORKER_NAME]


def _pipe_capacity() -> int:
    r, w = os.pipe()
    try:
        return fcntl.fcntl(r, F_GETPIPE_SZ)
    finally:
        os.close(r)
        os.close(w)


# -- inputs ----------------------------------------------------------------------------------------
def _map_for(path: Path) -> Path:
    return CAPSULE if "capsule" in path.name else BAR


def _sample_cases():
    for p in sorted(SAMPLES.glob("*.gcode")):
        yield pytest.param(p, _map_for(p), None, id=p.name)
        if "_2tool" in p.name:
            yield pytest.param(p, None, "T0=N,T1=S", id=p.name + ":T0=N,T1=S")


SAMPLE_CASES = list(_sample_cases())


def _file_lines(path):
    """A reopen(): the file read again, lines as gcodemag reads them."""
    def reopen():
        with open_gcode_lines(str(path)) as lines:
            yield from lines
    return reopen


def _processor(path: Path, map_path: Path | None, *, tools=None, **options) -> Processor:
    """A Processor as api.process builds it (the part-frame map placed on the printed part)."""
    prof = resolve_profile(None)
    if map_path is None:
        pmap = PoleMap([], source="<tools>")
    else:
        pmap = resolve_map(str(map_path))
        if pmap.frame == "part":
            with open_gcode_lines(str(path)) as lines:
                offset, _ = part_offset(lines, pmap, file=str(path), firmware=prof.firmware)
            pmap = pmap.translated(offset)
    return Processor(pmap, prof, ProcessOptions(tool_polarity=tools, **options), file=str(path))


def _run(proc: Processor, path: Path, *, two: bool) -> list[str]:
    """All output chunks of proc.run over the file (reopen given only for the two-process run)."""
    with open_gcode_lines(str(path)) as lines:
        return list(proc.run(lines, reopen=_file_lines(path) if two else None))


def _message_sizes(path: Path, map_path: Path | None, chunk_lines: int, **kw) -> list[int]:
    """Bytes the worker writes to the pipe for each chunk (pickled message + 4-byte length)."""
    proc = _processor(path, map_path, chunk_lines=chunk_lines, **kw)
    sizes = []
    with open_gcode_lines(str(path)) as lines:
        for chunk, first in _chunks(lines, chunk_lines):
            chunk = proc._prepare(chunk, first, [])
            sizes.append(4 + len(pickle.dumps(("chunk", proc._analyse(chunk)),
                                              protocol=pickle.DEFAULT_PROTOCOL)))
    return sizes


def _zigzag_program(n_moves: int, *, bad_at: int | None = None,
                    bad: str = "G1 X1..2 Y3 E4") -> str:
    """A plain program: zig-zag extrusions across the N|S boundary at X5 of STRIPES_TOML (every
    move is split in two); ``bad`` replaces file line ``bad_at`` (1-based)."""
    lines = ["; zig-zag test program", "G21", "G90", "M83", "G1 Z0.2 F1200", "G1 X3 Y0 F3000"]
    for i in range(n_moves):
        x = 7 if i % 2 == 0 else 3
        lines.append(f"G1 X{x} Y{(i * 0.05) % 40:.3f} E0.5")
    lines.append("M400")
    if bad_at is not None:
        assert len(lines) >= bad_at
        lines[bad_at - 1] = bad
    return "\n".join(lines) + "\n"


def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args, input: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "gcodemag.cli", *map(str, args)], cwd=ROOT,
                          env=_env(), input=input, capture_output=True, timeout=300,
                          stdin=subprocess.DEVNULL if input is None else None)


def _wait_for(pred, what: str, limit_s: float = 60.0) -> None:
    """Wait for a condition that the test's construction guarantees (the limit only keeps a broken
    build from hanging the run; nothing is timed)."""
    end = time.monotonic() + limit_s
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.002)


