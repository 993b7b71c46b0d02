"""The two-process pipeline (``jobs=2``): a forked worker reads and splits the moves, this process
writes. Same bytes and the same summary as ``jobs=1``, errors raised at the same place with the same
message, and the worker never left running.

Everything here is real: the real fork (multiprocessing "fork" context), real files in tmp_path,
real signals (SIGKILL, SIGTERM, SIGINT), the real CLI in a subprocess. No mocks.

Where a test needs the worker to be still running at some moment it does not rely on timing: the
pipe between the processes is the only queue, so the worker can be ahead of this process by at most
the pipe's capacity (plus the one message it is writing). The tests choose files and chunk sizes
whose messages add up to far more than that, and assert that precondition from the real message
sizes.

The tests at the end pin down chunk-size bugs this comparison found (fixed): the coil-off after
the last extrusion placed wrongly when lines after it were dropped or added, and painted poles that
depended on where the first chunk ended.
"""

from __future__ import annotations

import fcntl
import gc
import multiprocessing
import os
import pickle
import re
import select
import signal
import struct
import subprocess
import sys
import termios
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gcodemag
from gcodemag import api
from gcodemag.api import resolve_map, resolve_profile
from gcodemag.cli import main as cli_main
from gcodemag.errors import GcodemagError, InputError, ParseError
from gcodemag.io import atomic_write, open_gcode_lines
from gcodemag.polemap import PoleMap, parse_pole_map
from gcodemag.frame import part_offset
from gcodemag.process import Processor
from gcodemag.process_options import ProcessOptions
from gcodemag.process_worker import chunks as _chunks

pytestmark = pytest.mark.skipif(
    not sys.platform.startswith("linux") or "fork" not in multiprocessing.get_all_start_methods(),
    reason="the two-process pipeline forks; these tests read /proc")

ROOT = Path(__file__).resolve().parents[2]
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


@pytest.fixture(autouse=True)
def no_stray_processes():
    """Every test ends with no child of this process that it started (running or unreaped)."""
    before = _children_of(os.getpid())
    yield
    left = _children_of(os.getpid()) - before
    for pid in left:  # never leave them behind, even when failing
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
    assert not left, f"child processes left behind: {sorted(left)}"
    assert not _workers()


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


# == 1. every sample: jobs=1 and jobs=2 give the same bytes and the same summary ===================
VARIANTS = {
    "plain": {},
    "travel-off-2mm": {"coil_off_on_travel_mm": 2.0},
    "annotate": {"annotate_moves": True},
}


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("src,map_path,tools", SAMPLE_CASES)
def test_sample_same_output_and_summary(tmp_path, src, map_path, tools, variant):
    opts = VARIANTS[variant]
    results = {}
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}.gcode"
        forks = _FORKS[0]
        s = gcodemag.process(str(src), str(map_path) if map_path else None, output=str(out),
                             poles_from_tools=tools, jobs=jobs, **opts)
        # jobs=2 really forked its worker (once); jobs=1 did not fork at all
        assert _FORKS[0] - forks == (1 if jobs == 2 else 0)
        results[jobs] = (out.read_bytes(), s.to_dict())
    (b1, d1), (b2, d2) = results[1], results[2]
    assert b1 == b2
    assert d1 == d2
    assert d1["extrusion_moves"] > 0 and d1["coil_commands"] >= 2
    if tools is not None:
        assert d1["tool_changes_removed"] > 0  # filled by the worker with jobs=2
    assert d1["length_mm"]["N"] > 0 and d1["length_mm"]["S"] > 0  # both poles printed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out1.gcode", "out2.gcode"]


@pytest.mark.parametrize("src,map_path,tools", SAMPLE_CASES)
def test_sample_reprocess_same_output(tmp_path, src, map_path, tools):
    processed = tmp_path / "processed.gcode"
    gcodemag.process(str(src), str(map_path) if map_path else None, output=str(processed),
                     poles_from_tools=tools, jobs=1)
    if tools is not None:
        # painted poles refuse a processed file (its tool changes are gone): the same refusal
        errs = {}
        for jobs in (1, 2):
            with pytest.raises(InputError) as ei:
                gcodemag.process(str(processed), None, output=str(tmp_path / "r.gcode"),
                                 poles_from_tools=tools, reprocess=True, jobs=jobs)
            errs[jobs] = str(ei.value)
        assert errs[1] == errs[2]
        assert not (tmp_path / "r.gcode").exists()
        return
    results = {}
    for jobs in (1, 2):
        out = tmp_path / f"re{jobs}.gcode"
        s = gcodemag.process(str(processed), str(map_path), output=str(out), reprocess=True,
                             jobs=jobs)
        results[jobs] = (out.read_bytes(), s.to_dict())
    assert results[1][0] == results[2][0]
    assert results[1][1] == results[2][1]
    assert results[1][1]["removed_lines"] > 0
    # and redoing gives the same file (the documented property, true with either jobs)
    assert results[2][0] == processed.read_bytes()


def test_jobs_above_two_is_two(tmp_path):
    src = SAMPLES / "prusaslicer_bar.gcode"
    outs = []
    for jobs in (1, 3, 8):
        out = tmp_path / f"o{jobs}.gcode"
        forks = _FORKS[0]
        gcodemag.process(str(src), str(BAR), output=str(out), jobs=jobs)
        assert _FORKS[0] - forks == (0 if jobs == 1 else 1)
        outs.append(out.read_bytes())
    assert outs[0] == outs[1] == outs[2]


def test_auto_jobs_small_file_runs_in_one_process(tmp_path):
    src = SAMPLES / "prusaslicer_capsule.gcode"
    assert src.stat().st_size < api.AUTO_JOBS_MIN_BYTES
    forks = _FORKS[0]
    gcodemag.process(str(src), str(CAPSULE), output=str(tmp_path / "o.gcode"))
    assert _FORKS[0] == forks


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs a second CPU")
def test_auto_jobs_large_file(tmp_path):
    """jobs=None: a file over AUTO_JOBS_MIN_BYTES forks the worker (same output); with another
    thread running in this process it does not fork (forking a threaded process is unsafe)."""
    text = (SAMPLES / "slic3r_capsule.gcode").read_text()
    big = tmp_path / "big.gcode"
    big.write_text(text + "; padding to pass the size threshold\n" * (
        api.AUTO_JOBS_MIN_BYTES // 30))
    assert big.stat().st_size > api.AUTO_JOBS_MIN_BYTES
    if threading.active_count() != 1:
        pytest.skip("another test left a thread running in this process: auto stays at one job")
    outs = {}
    for label, jobs in (("one", 1), ("auto", None)):
        forks = _FORKS[0]
        s = gcodemag.process(str(big), str(CAPSULE), output=str(tmp_path / f"{label}.gcode"),
                             jobs=jobs)
        outs[label] = ((tmp_path / f"{label}.gcode").read_bytes(), s.to_dict(), _FORKS[0] - forks)
    assert outs["one"][2] == 0 and outs["auto"][2] == 1
    assert outs["one"][:2] == outs["auto"][:2]

    release = threading.Event()
    t = threading.Thread(target=release.wait)
    t.start()
    try:
        forks = _FORKS[0]
        gcodemag.process(str(big), str(CAPSULE), output=str(tmp_path / "threaded.gcode"))
        assert _FORKS[0] == forks
    finally:
        release.set()
        t.join()
    assert (tmp_path / "threaded.gcode").read_bytes() == outs["one"][0]


# == 2. many chunks, through Processor.run directly ===============================================
CHUNK_CASES = [
    pytest.param(SAMPLES / "prusaslicer_bar.gcode", BAR, None, k, id=f"prusaslicer_bar-{k}")
    for k in (1, 7, 64, 333)
] + [
    pytest.param(SAMPLES / "cura_bar_2tool.gcode", None, ((0, "N"), (1, "S")), k,
                 id=f"cura_bar_2tool:tools-{k}") for k in (1, 7, 64, 333)
] + [
    pytest.param(SAMPLES / "prusaslicer_capsule_vase.gcode", CAPSULE, None, k,
                 id=f"capsule_vase-{k}") for k in (64, 333)
]


@pytest.mark.parametrize("src,map_path,tools,chunk_lines", CHUNK_CASES)
def test_many_chunks_same_text(src, map_path, tools, chunk_lines):
    opts = {"coil_off_on_travel_mm": 2.0, "annotate_moves": True}
    ref = _processor(src, map_path, tools=tools, **opts)  # one process, default chunk size
    ref_text = "".join(_run(ref, src, two=False))
    one = _processor(src, map_path, tools=tools, chunk_lines=chunk_lines, jobs=1, **opts)
    one_text = "".join(_run(one, src, two=False))
    two = _processor(src, map_path, tools=tools, chunk_lines=chunk_lines, jobs=2, **opts)
    forks = _FORKS[0]
    two_chunks = _run(two, src, two=True)
    assert _FORKS[0] - forks == 1
    n_lines = len(src.read_text().splitlines())
    assert len(two_chunks) >= n_lines // chunk_lines  # one string per chunk (+ the end)
    assert one_text == ref_text
    assert "".join(two_chunks) == ref_text
    assert two.summary.to_dict() == one.summary.to_dict()
    # (float sums differ in the last digits with the chunking; the counts do not)
    counts = ("extrusion_moves", "split_moves", "pieces_added", "toggles", "coil_commands",
              "pauses", "tool_changes_removed", "lines_in", "warnings")
    assert [getattr(two.summary, f) for f in counts] == [getattr(ref.summary, f) for f in counts]
    # The analysis was done in the worker: this process's reader never read a chunk (it only
    # counts the first comment line that the header check passes through).
    assert one.reader.line_no >= n_lines - 1
    assert two.reader.line_no <= 1
    assert not _workers()


def test_worker_runs_while_iterating_and_is_gone_after():
    src = SAMPLES / "prusaslicer_bar.gcode"
    k = 4
    sizes = _message_sizes(src, BAR, k)
    # precondition: after the first message the worker still has far more to write than the pipe
    # holds, so it cannot have finished when this process has taken one chunk
    assert sum(sizes[1:]) > 3 * _pipe_capacity()
    proc = _processor(src, BAR, chunk_lines=k, jobs=2)
    with open_gcode_lines(str(src)) as lines:
        gen = proc.run(lines, reopen=_file_lines(src))
        first = next(gen)
        workers = _workers()
        assert [w.name for w in workers] == [WORKER_NAME]
        (w,) = workers
        assert w.is_alive() and w.daemon and w.pid in _children_of(os.getpid())
        rest = list(gen)
    assert not w.is_alive() and w.exitcode == 0
    assert w.pid not in _children_of(os.getpid())  # waited for: no zombie
    assert not multiprocessing.active_children()
    ref = _processor(src, BAR)
    assert first + "".join(rest) == "".join(_run(ref, src, two=False))


def test_no_reopen_means_one_process():
    src = SAMPLES / "prusaslicer_bar.gcode"
    proc = _processor(src, BAR, chunk_lines=64, jobs=2)
    forks = _FORKS[0]
    text = "".join(_run(proc, src, two=False))
    assert _FORKS[0] == forks
    assert text == "".join(_run(_processor(src, BAR), src, two=False))


# == random programs: property =====================================================================
coord = st.floats(min_value=-2.0, max_value=42.0, allow_nan=False).map(lambda v: round(v, 3))


@st.composite
def programs(draw, *, pauses=True, tool_lines=True, painted=True):
    rel_e = draw(st.booleans())
    tools = painted and draw(st.booleans())
    lines = []
    if draw(st.booleans()):
        lines.append("; generated by a test")
    lines += ["G21", "G90", "M83" if rel_e else "M82", "G92 E0", "G1 Z0.2 F1200"]
    e = 0.0
    x = y = 5.0
    for _ in range(draw(st.integers(0, 80))):
        kind = draw(st.sampled_from(["ext"] * 8 + ["travel"] * 3 + [
            "arc", "z", "g92e", "g92x", "comment", "blank", "fan"]
            + ["pause"] * pauses + ["tool"] * tool_lines))
        if kind == "ext":
            nx, ny = draw(coord), draw(coord)
            de = round(draw(st.floats(0.001, 2.0)), 5)
            e = de if rel_e else round(e + de, 5)
            f = f" F{draw(st.integers(300, 3000))}" if draw(st.booleans()) else ""
            cmt = " ; perimeter" if draw(st.integers(0, 5)) == 0 else ""
            lines.append(f"G1 X{nx} Y{ny} E{e:.5f}{f}{cmt}")
            x, y = nx, ny
        elif kind == "travel":
            x, y = draw(coord), draw(coord)
            lines.append(f"G0 X{x} Y{y} F6000")
        elif kind == "arc":
            r = round(draw(st.floats(0.5, 8.0)), 3)
            de = round(draw(st.floats(0.01, 2.0)), 5)
            e = de if rel_e else round(e + de, 5)
            g = draw(st.sampled_from(["G2", "G3"]))
            lines.append(f"{g} X{round(x + 2 * r, 3)} Y{y} I{r} J0 E{e:.5f}")
            x = round(x + 2 * r, 3)
        elif kind == "z":
            lines.append(f"G1 Z{round(draw(st.floats(0.2, 3.0)), 2)}")
        elif kind == "g92e":
            lines.append("G92 E0")
            e = 0.0
        elif kind == "g92x":
            shift = draw(st.integers(-3, 3))
            lines.append(f"G92 X{round(x + shift, 3)}")
            x = round(x + shift, 3)
        elif kind == "pause":
            lines.append(draw(st.sampled_from(["M600", "M0", "PAUSE", "M601"])))
        elif kind == "comment":
            lines.append(";TYPE:" + draw(st.sampled_from(["Perimeter", "Skirt", "Solid infill"])))
        elif kind == "blank":
            lines.append("")
        elif kind == "tool":
            lines.append(draw(st.sampled_from(["T0", "T1"])))
        else:
            lines.append("M106 S255")
    bad = draw(st.sampled_from([None, None, None, "G1 X1..2 Y3 E4", "G1 Xnan E1", "G1 X E1"]))
    if bad is not None:
        lines.insert(draw(st.integers(0, len(lines))), bad)
    nl = draw(st.sampled_from(["\n", "\r\n"]))
    text = nl.join(lines) + (nl if draw(st.booleans()) else "")
    return text, tools


def _attempt(lines, options, reopen):
    """Output text and summary, or the error (type, message, place)."""
    pmap = parse_pole_map(STRIPES_TOML, source="stripes.toml")
    proc = Processor(pmap, resolve_profile(None), options, file="prog.gcode")
    try:
        return "".join(proc.run(iter(lines), reopen=reopen)), proc.summary.to_dict()
    except GcodemagError as exc:
        return type(exc), str(exc), exc.line, exc.col


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prog=programs(), chunk_lines=st.integers(1, 40),
       travel=st.sampled_from([None, 0.0, 2.0]), annotate=st.booleans())
def test_random_programs_same_output_or_same_error(prog, chunk_lines, travel, annotate):
    """The pipeline property: with the same chunks, two processes give exactly what one gives
    (text and summary), or the same error at the same place."""
    text, tools = prog
    lines = text.splitlines(keepends=True)
    opts = dict(coil_off_on_travel_mm=travel, annotate_moves=annotate, chunk_lines=chunk_lines,
                tool_polarity=((0, "N"), (1, "S")) if tools else None)
    one = _attempt(lines, ProcessOptions(jobs=1, **opts), None)
    forks = _FORKS[0]
    two = _attempt(lines, ProcessOptions(jobs=2, **opts), lambda: iter(lines))
    assert _FORKS[0] - forks == 1
    assert two == one
    assert not _workers()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(prog=programs(), chunk_lines=st.integers(1, 40), travel=st.sampled_from([None, 0.0, 2.0]),
       annotate=st.booleans())
def test_random_programs_chunks_do_not_matter(prog, chunk_lines, travel, annotate):
    """jobs=2 with small chunks gives the text of jobs=1 with the default chunk size (pauses, tool
    lines and painted poles included)."""
    text, tools = prog
    lines = text.splitlines(keepends=True)
    opts = dict(coil_off_on_travel_mm=travel, annotate_moves=annotate,
                tool_polarity=((0, "N"), (1, "S")) if tools else None)
    one = _attempt(lines, ProcessOptions(jobs=1, **opts), None)
    two = _attempt(lines, ProcessOptions(jobs=2, chunk_lines=chunk_lines, **opts),
                   lambda: iter(lines))
    if isinstance(one[0], str):
        assert two[0] == one[0]
    else:
        assert two == one


# == 3. a malformed line deep in a file ============================================================
def test_parse_error_deep_same_as_one_process(tmp_path):
    src = tmp_path / "deep.gcode"
    src.write_text(_zigzag_program(4000, bad_at=3000))
    errors, emitted = {}, {}
    for jobs in (1, 2):
        pmap = parse_pole_map(STRIPES_TOML, source="stripes.toml")
        proc = Processor(pmap, resolve_profile(None), ProcessOptions(jobs=jobs, chunk_lines=256),
                         file=str(src))
        got = []
        forks = _FORKS[0]
        with open_gcode_lines(str(src)) as lines:
            with pytest.raises(ParseError) as ei:
                for text in proc.run(lines, reopen=_file_lines(src) if jobs == 2 else None):
                    got.append(text)
        assert _FORKS[0] - forks == (1 if jobs == 2 else 0)
        errors[jobs] = ei.value
        emitted[jobs] = got
        assert not _workers()
    e1, e2 = errors[1], errors[2]
    assert type(e2) is ParseError
    assert (e2.file, e2.line, e2.col) == (e1.file, e1.line, e1.col) == (str(src), 3000, 4)
    assert str(e2) == str(e1)
    assert f"{src}:3000:4: " in str(e2) and "1..2" in str(e2) and "^" in str(e2)
    # the error is several chunks in, and the same chunks were written before it
    assert len(emitted[1]) == 2999 // 256 >= 10
    assert emitted[2] == emitted[1]


def test_parse_error_through_api(tmp_path):
    src = tmp_path / "deep.gcode"
    src.write_text(_zigzag_program(40000, bad_at=35001))
    errs = {}
    for jobs in (1, 2):
        out = tmp_path / f"out{jobs}.gcode"
        with pytest.raises(ParseError) as ei:
            gcodemag.process(str(src), parse_pole_map(STRIPES_TOML, source="s.toml"),
                             output=str(out), jobs=jobs)
        errs[jobs] = ei.value
        assert not out.exists()
    assert str(errs[2]) == str(errs[1])
    assert (errs[2].line, errs[2].col) == (errs[1].line, errs[1].col) == (35001, 4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep.gcode"]


@pytest.mark.parametrize("in_place", [False, True], ids=["-o", "--in-place"])
def test_parse_error_cli_jobs_2(tmp_path, in_place):
    """60k lines, the bad one at 50001: several default (16384-line) chunks in."""
    src = tmp_path / "deep-cli.gcode"
    src.write_text(_zigzag_program(60000, bad_at=50001))
    before = src.read_bytes()
    mp = tmp_path / "stripes.toml"
    mp.write_text(STRIPES_TOML)
    out = tmp_path / "out.gcode"
    args = ["process", src, "--pole-map", mp, "--jobs", "2"]
    args += ["--in-place"] if in_place else ["-o", out]
    r = _cli(*args)
    err = r.stderr.decode()
    assert r.returncode == 2, err
    assert f"{src}:50001:4: " in err and "malformed number '1..2'" in err
    assert "G1 X1..2 Y3 E4" in err and "^" in err
    assert "Traceback" not in err and "Traceback" not in r.stdout.decode()
    assert not out.exists()
    assert src.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["deep-cli.gcode", "stripes.toml"]
    assert _running_mentioning(str(src)) == []  # no worker left behind by the CLI process


def test_worker_side_input_error_same_as_one_process(tmp_path):
    """An InputError raised by the analysis itself (a tool with no painted polarity) comes back
    from the worker with its place in the file."""
    src = SAMPLES / "cura_capsule_2tool.gcode"
    errs = {}
    for jobs in (1, 2):
        out = tmp_path / f"o{jobs}.gcode"
        with pytest.raises(InputError) as ei:
            gcodemag.process(str(src), None, poles_from_tools="T0=N", output=str(out), jobs=jobs)
        errs[jobs] = ei.value
        assert not out.exists()
    assert type(errs[2]) is InputError
    assert str(errs[2]) == str(errs[1])
    assert errs[2].line == errs[1].line is not None
    assert "T1" in str(errs[2])


# == 4. an already-processed file ==================================================================
def test_already_processed_refused(tmp_path):
    src = SAMPLES / "prusaslicer_bar.gcode"
    processed = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(src), str(BAR), output=str(processed), jobs=1)
    before = processed.read_bytes()
    errs = {}
    for jobs in (1, 2):
        out = tmp_path / f"again{jobs}.gcode"
        with pytest.raises(InputError) as ei:
            gcodemag.process(str(processed), str(BAR), output=str(out), jobs=jobs)
        errs[jobs] = ei.value
        assert not out.exists()
        assert not _workers()
    assert type(errs[2]) is InputError
    assert str(errs[2]) == str(errs[1])
    assert "already processed" in str(errs[2]) and errs[2].line == errs[1].line
    # in place too: refused, file untouched
    with pytest.raises(InputError):
        gcodemag.process(str(processed), str(BAR), in_place=True, jobs=2)
    assert processed.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bar.mag.gcode"]


def test_already_processed_refused_many_chunks():
    """Processor level, small chunks: this process refuses at its first chunk; the worker (which
    refuses too) is stopped."""
    src = SAMPLES / "prusaslicer_bar.gcode"
    first = "".join(_run(_processor(src, BAR), src, two=False)).splitlines(keepends=True)
    for jobs in (1, 2):
        proc = _processor(src, BAR, chunk_lines=7, jobs=jobs)
        with pytest.raises(InputError, match="already processed"):
            list(proc.run(iter(first), reopen=lambda: iter(first)))
        assert not _workers()


# == 5. fault injection: the worker dies ===========================================================
def test_worker_killed_after_first_chunk(tmp_path):
    """SIGKILL the worker after the first chunk was received: the chunks this process still got
    are written (a prefix of the right output), then GcodemagError "ended unexpectedly"; through
    the atomic writer the output file does not appear."""
    src = SAMPLES / "prusaslicer_bar.gcode"
    k = 4
    sizes = _message_sizes(src, BAR, k)
    # precondition 1: the worker cannot have finished after one chunk was taken
    assert sum(sizes[1:]) > 3 * _pipe_capacity()
    # precondition 2: every message is one atomic pipe write, so a killed worker leaves whole
    # messages only (the case of a message cut short is the next test)
    assert max(sizes) <= PIPE_BUF
    ref_chunks = _run(_processor(src, BAR, chunk_lines=k), src, two=False)
    proc = _processor(src, BAR, chunk_lines=k, jobs=2)
    got = []
    victims = []

    def consume(gen):
        for text in gen:
            got.append(text)
            if len(got) == 1:
                (w,) = _workers()
                assert w.is_alive()
                os.kill(w.pid, signal.SIGKILL)
                victims.append(w)
            yield text

    out = tmp_path / "out.gcode"
    with open_gcode_lines(str(src)) as lines:
        with pytest.raises(GcodemagError) as ei:
            atomic_write(str(out), consume(proc.run(lines, reopen=_file_lines(src))))
    assert type(ei.value) is GcodemagError
    msg = str(ei.value)
    assert "the analysis worker process ended unexpectedly" in msg and "--jobs 1" in msg
    assert re.search(r"ended unexpectedly( \(exit code -9\))?;", msg)
    (w,) = victims
    assert not w.is_alive() and w.exitcode == -signal.SIGKILL
    assert got == ref_chunks[:len(got)] and len(got) < len(ref_chunks)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_worker_killed_mid_message():
    """SIGKILL the worker while it is writing a message larger than the pipe (the usual case with
    the default chunk size: a chunk's analysis is hundreds of kB). This process then reads a cut-off
    message; it must still raise GcodemagError "ended unexpectedly" (not a bare OSError).

    (Connection.recv raises OSError("got end of file during message") for a message cut short;
    it once escaped as a traceback.)"""
    src = SAMPLES / "prusaslicer_capsule.gcode"
    k = 16384
    sizes = _message_sizes(src, CAPSULE, k)
    cap = _pipe_capacity()
    assert len(sizes) >= 3 and sizes[1] > cap  # the second message cannot fit in the pipe
    proc = _processor(src, CAPSULE, chunk_lines=k, jobs=2)
    with open_gcode_lines(str(src)) as lines:
        gen = proc.run(lines, reopen=_file_lines(src))
        next(gen)
        (w,) = _workers()
        # This process's end of the pipe (white box: the generator's local). Once more than the
        # 4-byte length header of message 2 is in the pipe, its body is there in part only.
        fd = gen.gi_frame.f_locals["stage"]._recv.fileno()

        def available():
            return struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]

        _wait_for(lambda: available() > 4, "the worker to start writing its second message")
        os.kill(w.pid, signal.SIGKILL)
        try:
            with pytest.raises(GcodemagError, match="ended unexpectedly"):
                for _ in gen:
                    pass
        finally:
            gen.close()
    assert not w.is_alive() and w.exitcode == -signal.SIGKILL


def _pipe_inodes(pid: int, mode: str) -> dict[int, int]:
    """inode -> fd of the pipe ends process ``pid`` holds open for ``mode`` ("r" or "w")."""
    out = {}
    for name in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{name}")
            with open(f"/proc/{pid}/fdinfo/{name}") as f:
                flags = int(next(ln for ln in f if ln.startswith("flags:")).split()[1], 8)
        except (FileNotFoundError, StopIteration):
            continue
        m = re.fullmatch(r"pipe:\[(\d+)\]", link)
        if m and (flags & 3) == (os.O_RDONLY if mode == "r" else os.O_WRONLY):
            out[int(m.group(1))] = int(name)
    return out


def _spawn_process_to_stdout(src: Path, *, new_session: bool = False) -> subprocess.Popen:
    """`gcodemag process SRC --pole-map CAPSULE -o - --jobs 2` in a subprocess, its output piped
    (a test that does not read it yet holds the main process mid-run)."""
    return subprocess.Popen([sys.executable, "-m", "gcodemag.cli", "process", str(src), "--pole-map",
                             str(CAPSULE), "-o", "-", "--jobs", "2"], cwd=ROOT, env=_env(),
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=new_session)


def test_worker_killed_mid_message_cli(tmp_path):
    """The same through the CLI (a worker killed by the OOM killer): exit 2 with the message, no
    traceback. The main process is held before it takes the second chunk by writing its output to a
    pipe this test does not read yet; the worker then fills its own pipe with part of that chunk.
"""
    src = tmp_path / "oom.gcode"
    src.write_bytes((SAMPLES / "prusaslicer_capsule.gcode").read_bytes())
    assert _message_sizes(src, CAPSULE, ProcessOptions().chunk_lines)[1] > _pipe_capacity()
    p = _spawn_process_to_stdout(src)
    worker = None
    peeks = []
    try:
        _wait_for(lambda: _children_of(p.pid), "the worker process to be forked")
        (worker,) = _children_of(p.pid)
        # The pipe the worker writes and the main process reads: look at it through /proc.
        reads = _pipe_inodes(p.pid, "r")
        for inode, fd in _pipe_inodes(worker, "w").items():
            if inode in reads:
                peeks.append(os.open(f"/proc/{p.pid}/fd/{reads[inode]}",
                                     os.O_RDONLY | os.O_NONBLOCK))

        def in_pipe():
            return max(struct.unpack("i", fcntl.ioctl(fd, termios.FIONREAD, b"\0\0\0\0"))[0]
                       for fd in peeks)
        assert peeks
        _wait_for(lambda: in_pipe() > 4, "the worker to start writing its second message")
        os.kill(worker, signal.SIGKILL)
        out, err = p.communicate(timeout=120)
    finally:
        for fd in peeks:
            os.close(fd)
        if p.poll() is None:
            p.kill()
            p.communicate()
        if worker is not None and _running(worker):
            os.kill(worker, signal.SIGKILL)
    err = err.decode()
    assert "Traceback" not in err, err
    assert p.returncode == 2
    assert "gcodemag: error: the analysis worker process ended unexpectedly" in err


@pytest.mark.parametrize("in_place", [False, True], ids=["output", "in_place"])
def test_worker_death_through_api_leaves_no_output(tmp_path, in_place):
    """The worker dies right after the fork (SIGKILL, from a real fork hook): api.process raises
    GcodemagError, writes nothing, and an in-place input is untouched."""
    src = tmp_path / "bar.gcode"
    src.write_bytes((SAMPLES / "prusaslicer_bar.gcode").read_bytes())
    before = src.read_bytes()
    out = tmp_path / "out.gcode"
    _KILL_NEXT_CHILD[0] = True
    try:
        with pytest.raises(GcodemagError) as ei:
            if in_place:
                gcodemag.process(str(src), str(BAR), in_place=True, jobs=2)
            else:
                gcodemag.process(str(src), str(BAR), output=str(out), jobs=2)
    finally:
        _KILL_NEXT_CHILD[0] = False
    assert type(ei.value) is GcodemagError
    assert "ended unexpectedly" in str(ei.value)
    assert src.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bar.gcode"]


def test_worker_death_cli_exit_2(tmp_path):
    src = tmp_path / "bar.gcode"
    src.write_bytes((SAMPLES / "prusaslicer_bar.gcode").read_bytes())
    out = tmp_path / "out.gcode"
    _KILL_NEXT_CHILD[0] = True
    try:
        r = CliRunner().invoke(cli_main, ["process", str(src), "--pole-map", str(BAR), "-o",
                                          str(out), "--jobs", "2"], catch_exceptions=False)
    finally:
        _KILL_NEXT_CHILD[0] = False
    assert r.exit_code == 2
    assert "gcodemag: error: the analysis worker process ended unexpectedly" in r.output
    assert "Traceback" not in r.output
    assert not out.exists()


def test_main_process_terminated_leaves_no_worker(tmp_path):
    """SIGTERM to the gcodemag process (a slicer or `timeout` stopping its post-processing script)
    must not leave the worker running. The main process is held mid-run by writing to a pipe this
    test does not read.

    (The forked worker once kept its inherited copy of the pipe's read end, so with the main
    process gone its write never failed and it blocked in pipe_write forever.)"""
    src = tmp_path / "term.gcode"
    src.write_bytes((SAMPLES / "prusaslicer_capsule.gcode").read_bytes())
    p = _spawn_process_to_stdout(src)
    worker = None
    try:
        _wait_for(lambda: _children_of(p.pid), "the worker process to be forked")
        (worker,) = _children_of(p.pid)
        p.send_signal(signal.SIGTERM)
        assert p.wait(timeout=60) == -signal.SIGTERM
        p.stdout.close()
        p.stderr.close()
        try:  # the worker should notice at once (its next write to the pipe fails)
            _wait_for(lambda: not _running(worker), "the orphaned worker to exit", limit_s=5)
        except AssertionError:
            fds = sorted(f"{n} -> {os.readlink(f'/proc/{worker}/fd/{n}')}"
                         for n in os.listdir(f"/proc/{worker}/fd"))
            raise AssertionError(
                f"worker {worker} still running 5 s after the main process died; it holds "
                f"(note a pipe open for both reading and writing): {fds}") from None
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
        if worker is not None and _running(worker):
            os.kill(worker, signal.SIGKILL)


def test_ctrl_c_cli_leaves_no_worker(tmp_path):
    """Ctrl-C (SIGINT to the whole process group) mid-run: exit 130, no traceback, no worker."""
    src = tmp_path / "intr.gcode"
    src.write_bytes((SAMPLES / "prusaslicer_capsule.gcode").read_bytes())
    p = _spawn_process_to_stdout(src, new_session=True)
    worker = None
    try:
        _wait_for(lambda: _children_of(p.pid), "the worker process to be forked")
        (worker,) = _children_of(p.pid)
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=120)
        assert p.returncode == 130, err.decode()
        assert "gcodemag: interrupted" in err.decode()
        assert "Traceback" not in err.decode()
        assert not _running(worker)
        assert _running_mentioning(str(src)) == []
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
        if worker is not None and _running(worker):
            os.kill(worker, signal.SIGKILL)


# == 6. abandoning the output =====================================================================
@pytest.mark.parametrize("how", ["close", "drop"])
def test_abandoned_generator_stops_worker(how):
    src = SAMPLES / "prusaslicer_bar.gcode"
    k = 4
    assert sum(_message_sizes(src, BAR, k)[1:]) > 3 * _pipe_capacity()  # still running after one
    proc = _processor(src, BAR, chunk_lines=k, jobs=2)
    with open_gcode_lines(str(src)) as lines:
        gen = proc.run(lines, reopen=_file_lines(src))
        next(gen)
        (w,) = _workers()
        assert w.is_alive()
        if how == "close":
            gen.close()
        else:
            del gen  # the last reference: CPython finalises the generator now
            gc.collect()
        assert not w.is_alive()
        assert w.exitcode == -signal.SIGKILL  # killed, not finished
        assert w.pid not in _children_of(os.getpid())  # and waited for
    assert not multiprocessing.active_children()


def test_generator_never_started_forks_nothing():
    src = SAMPLES / "prusaslicer_bar.gcode"
    proc = _processor(src, BAR, jobs=2)
    forks = _FORKS[0]
    with open_gcode_lines(str(src)) as lines:
        gen = proc.run(lines, reopen=_file_lines(src))
        gen.close()
    assert _FORKS[0] == forks


# == 7. thermal guard =============================================================================
@pytest.mark.parametrize("name", ["cura_bar.gcode", "prusaslicer_capsule_vase.gcode"])
def test_thermal_guard_same_output(tmp_path, name):
    src = SAMPLES / name
    res = {}
    for jobs in (1, 2):
        out = tmp_path / f"g{jobs}.gcode"
        forks = _FORKS[0]
        s = gcodemag.process(str(src), str(_map_for(src)), output=str(out), thermal_guard=True,
                             jobs=jobs)
        assert _FORKS[0] - forks == (1 if jobs == 2 else 0)
        res[jobs] = (out.read_bytes(), s.to_dict())
    assert res[1][0] == res[2][0]
    assert res[1][1] == res[2][1]
    assert res[1][1]["thermal_guard"]["changed"]  # the guard did insert dwells here


# == 8. the CLI option ============================================================================
@pytest.mark.parametrize("value", ["0", "-1", "two"])
def test_cli_bad_jobs_is_usage_error(tmp_path, value):
    out = tmp_path / "o.gcode"
    r = CliRunner().invoke(cli_main, ["process", str(SAMPLES / "prusaslicer_bar.gcode"),
                                      "--pole-map", str(BAR), "-o", str(out), "--jobs", value])
    assert r.exit_code == 2
    assert "Invalid value for '--jobs'" in r.output
    assert "Traceback" not in r.output
    assert not out.exists()


def test_cli_jobs_1_and_2_same_file(tmp_path):
    src = SAMPLES / "cura_capsule.gcode"
    outs = []
    for jobs in (1, 2):
        out = tmp_path / f"o{jobs}.gcode"
        rep = tmp_path / f"r{jobs}.json"
        r = _cli("process", src, "--pole-map", CAPSULE, "-o", out, "--report", rep,
                 "--jobs", jobs)
        assert r.returncode == 0, r.stderr.decode()
        assert f"wrote {out}" in r.stdout.decode()
        report = rep.read_text().replace(str(out), "OUT")
        outs.append((out.read_bytes(), r.stdout.decode().replace(str(out), "OUT"), report))
    assert outs[0] == outs[1]


@pytest.mark.parametrize("map_path", [BAR, "stripes"], ids=["part-frame", "bed-frame"])
def test_cli_jobs_2_from_stdin(tmp_path, map_path):
    """Stdin: a part-frame map spools it to a temporary file (which the worker reads again); a
    bed-frame map reads it once, in one process. Same output as from the file either way."""
    if map_path == "stripes":
        map_path = tmp_path / "stripes.toml"
        map_path.write_text(STRIPES_TOML)
    src = SAMPLES / "prusaslicer_bar.gcode"
    ref = tmp_path / "ref.gcode"
    gcodemag.process(str(src), str(map_path), output=str(ref), jobs=1)
    out = tmp_path / "stdin.gcode"
    r = _cli("process", "-", "--pole-map", map_path, "-o", out, "--jobs", "2",
             input=src.read_bytes())
    assert r.returncode == 0, r.stderr.decode()
    assert out.read_bytes() == ref.read_bytes()


# == chunk-size bugs found while comparing chunk sizes (not specific to jobs=2; fixed) ============
def _coil_states(text: str) -> list[tuple[int, str]]:
    """(output line, coil state) of every extruded piece, read by the tests' independent oracle."""
    from .oracle import walk
    prof = resolve_profile(None)
    coil = {pol: list(prof.coil_commands(pol)) for pol in ("N", "S", "off")}
    return [(no, state) for _, _, _, state, _, no in walk(text, coil)]


def test_dropped_tool_line_after_last_extrusion_keeps_its_coil(tmp_path):
    """--poles-from-tools drops T lines. A T line after the last extrusion (the usual default chunk
    size) made the final coil-off land one line early: before the last extrusion, which was then
    printed unmagnetised. Every extrusion of this T0 file must be printed N.

    (The emitter once assumed the lines after a chunk's last extrusion were copied one for one,
    but a dropped T line removes one and a pause's coil-off adds some.)"""
    src = tmp_path / "t.gcode"
    src.write_text("G21\nG90\nM83\nT0\nG1 Z0.2 F1200\nG1 X100 Y100 E1\nG1 X101 Y100 E1\n"
                   "G1 X102 Y100 E1\nT1\nG0 X0 Y0\n")
    outs = {}
    for jobs in (1, 2):
        out = tmp_path / f"o{jobs}.gcode"
        gcodemag.process(str(src), None, poles_from_tools="T0=N,T1=S", output=str(out), jobs=jobs)
        outs[jobs] = out.read_text()
    assert outs[1] == outs[2]
    states = _coil_states(outs[1])
    assert len(states) == 3
    assert [s for _, s in states] == ["N", "N", "N"], outs[1]


def test_pause_after_last_extrusion_final_off_right_after_it():
    """"switched off right after the last extrusion": with a pause after the last extrusion, the
    final coil-off must come right after it, whatever the chunk size (it came after the travel
    that follows, with the default chunk size: the pause's inserted lines were not counted).
"""
    text = ("G21\nG90\nM83\nG1 Z0.2 F1200\nG1 X1 Y1 E1\nG1 X2 Y1 E1\nG0 X30 Y30 F6000\n"
            "M600\nG0 X0 Y0 F6000\n")
    lines = text.splitlines(keepends=True)
    got = {}
    for k in (1, 3, 16384):
        res = _attempt(lines, ProcessOptions(chunk_lines=k, jobs=2), lambda: iter(lines))
        assert isinstance(res[0], str), res
        out = res[0].splitlines()
        last = out.index("G1 X2 Y1 E1")
        assert out[last + 1] == "M5 ; gcodemag: after the last extrusion", (k, res[0])
        got[k] = res[0]
    assert got[1] == got[3] == got[16384]


def test_painted_poles_start_gcode_stays_off_whatever_the_chunk_size():
    """Painted poles leave the start G-code (moves before the first ;TYPE: comment) at the map
    default. Whether they did depended on the chunk size: a chunk read before any feature comment
    was painted with the tool's polarity.

    (The painter once judged from the feature comments read so far; the processor now holds the
    first chunks back until it knows.)"""
    text = ("G21\nG90\nM83\nT0\nG1 Z0.2 F1200\nG1 X1 Y1 E1 ; purge\nG1 X9 Y1 E1 ; purge\n"
            ";TYPE:Perimeter\nG1 X10 Y10 E1\nG1 X11 Y10 E1\n")
    lines = text.splitlines(keepends=True)
    pmap = PoleMap([], source="<tools>")
    texts = {}
    for k in (16384, 6, 2):
        proc = Processor(pmap, resolve_profile(None),
                         ProcessOptions(chunk_lines=k, jobs=2, annotate_moves=True,
                                        tool_polarity=((0, "N"), (1, "S"))), file="p.gcode")
        texts[k] = "".join(proc.run(iter(lines), reopen=lambda: iter(lines)))
        poles = re.findall(r"^(G1 X\S+ Y\S+ E1).* ; pole=(\w+)$", texts[k], re.M)
        assert poles == [("G1 X1 Y1 E1", "off"), ("G1 X9 Y1 E1", "off"),
                         ("G1 X10 Y10 E1", "N"), ("G1 X11 Y10 E1", "N")], (k, texts[k])
    assert texts[2] == texts[6] == texts[16384]
