"""The file layer and the CLI's error paths (issues 10 and 11), with the real things: a shell's
process substitution and real FIFOs, real subprocesses of the console script, real signals, /dev/full
and a real full filesystem (a small tmpfs).

Unreadable files: the tests run as root, which reads any file whatever its mode. Where that is so
they use ``/proc/sys/vm/compact_memory``, a write-only sysctl that even root cannot open for
reading (EACCES); an unwritable folder is ``/sys``, where even root cannot create a file. As
another user, a ``chmod 000`` file and a ``chmod 555`` folder are used instead.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main
from gcodemag.errors import InputError

from .oracle import SAMPLES

ROOT = Path(__file__).resolve().parents[2]
BAR_GCODE = SAMPLES / "prusaslicer_bar.gcode"
BAR = SAMPLES / "bar-snns.toml"
CAPSULE_GCODE = SAMPLES / "prusaslicer_capsule.gcode"
CAPSULE = SAMPLES / "capsule-nssn-snns.toml"
TWO_TOOL = SAMPLES / "prusaslicer_bar_2tool.gcode"
SCRIPT = Path(sys.executable).with_name("gcodemag")  # the installed console script


def run(*args, input=None):
    return CliRunner().invoke(main, [str(a) for a in args], input=input, catch_exceptions=False)


def _env(tmpdir: Path | None = None) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    if tmpdir is not None:
        env["TMPDIR"] = str(tmpdir)  # where spools go: the test then sees that none is left
    return env


def _script(*args, tmpdir=None, cwd=None, stdout=subprocess.PIPE, **kw):
    return subprocess.run([str(SCRIPT), *map(str, args)], cwd=cwd or ROOT, env=_env(tmpdir),
                          stdout=stdout, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL,
                          timeout=300, **kw)


def _bash(command: str, tmpdir: Path, **variables) -> subprocess.CompletedProcess:
    env = _env(tmpdir)
    env.update({k: str(v) for k, v in variables.items()})
    env["GCODEMAG"] = str(SCRIPT)
    return subprocess.run(["bash", "-c", command], env=env, cwd=ROOT, capture_output=True,
                          timeout=300)


def _wait_for(pred, what: str, limit_s: float = 60.0) -> None:
    """Wait for a condition the test's construction guarantees (the limit only keeps a broken build
    from hanging the run; nothing is timed)."""
    end = time.monotonic() + limit_s
    while not pred():
        if time.monotonic() > end:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.002)


def _one_error_line(text: str) -> str:
    lines = [ln for ln in text.strip().splitlines() if not ln.startswith("warning:")]
    assert "Traceback" not in text, text
    assert len(lines) == 1 and lines[0].startswith("gcodemag: error: "), text
    return lines[0]


def _unreadable(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        p = tmp_path / "unreadable.gcode"
        p.write_text("G28\n")
        p.chmod(0)
        return p
    p = Path("/proc/sys/vm/compact_memory")
    try:
        open(p, "rb").close()
    except PermissionError:
        return p
    except OSError:
        pass
    pytest.skip("no file here that root cannot read")


def _unwritable_dir(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        d = tmp_path / "readonly"
        d.mkdir()
        d.chmod(0o555)
        return d
    try:
        fd, name = tempfile.mkstemp(dir="/sys")
    except OSError:
        return Path("/sys")
    os.close(fd)
    os.unlink(name)
    pytest.skip("no folder here where root cannot write")


F_SETPIPE_SZ = getattr(fcntl, "F_SETPIPE_SZ", 1031)  # Linux


class _Feeder:
    """Writes ``data`` into a FIFO for its first reader; any later reader gets an empty file at
    once (a program that opens the FIFO twice then fails visibly instead of hanging the run)."""

    def __init__(self, path: Path, data: bytes) -> None:
        self.path, self.data = path, data
        self.done = threading.Event()
        self.opens = 0
        self.short_read = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        fd = os.open(self.path, os.O_WRONLY)  # blocks until the first reader opens
        self.opens = 1
        # A one-page pipe: the writes end only after the reader has read, so its descriptor is
        # in place when _still_read first looks (a woken writer can outrun the reader's open).
        fcntl.fcntl(fd, F_SETPIPE_SZ, 4096)
        assert len(self.data) > 2 * 4096
        view = memoryview(self.data)
        try:
            while view:
                view = view[os.write(fd, view):]
        except BrokenPipeError:
            self.short_read = True  # the reader closed before the end
        finally:
            os.close(fd)
        while not self.done.is_set():
            if self._still_read():  # the first reader is not done yet: wait for its close
                time.sleep(0.002)
                continue
            fd = os.open(self.path, os.O_WRONLY)  # blocks until another reader opens
            os.close(fd)
            if self.done.is_set():
                return
            self.opens += 1  # a second open: it reads an empty file

    def _still_read(self) -> bool:
        target = str(self.path)
        for fd in os.listdir("/proc/self/fd"):
            try:
                if os.readlink(f"/proc/self/fd/{fd}") == target:
                    return True
            except OSError:
                pass
        return False

    def join(self) -> int:
        """Stop; return how many times a reader opened the FIFO."""
        self.done.set()
        fd = os.open(self.path, os.O_RDONLY | os.O_NONBLOCK)  # release a writer waiting in open
        self.thread.join()
        os.close(fd)
        return self.opens


def _feed_fifo(path: Path, data: bytes) -> _Feeder:
    return _Feeder(path, data)


# == 1. piped inputs are read once, completely =====================================================
@pytest.mark.parametrize("src,args", [
    (BAR_GCODE, ["--pole-map", BAR]),                            # frame = "part": two passes
    (CAPSULE_GCODE, ["--pole-map", CAPSULE, "--jobs", "2"]),      # a forked worker reads it again
    (TWO_TOOL, ["--poles-from-tools", "T0=N,T1=S"]),             # painted poles: three passes
], ids=["part-frame", "jobs-2", "painted"])
def test_process_substitution_same_bytes_as_the_file(tmp_path, src, args):
    """`gcodemag process <(cat file)` once lost the file's first 4096 bytes, with exit 0."""
    spools = tmp_path / "tmp"
    spools.mkdir()
    ref = tmp_path / "ref.gcode"
    r = _script("process", src, *args, "-o", ref, tmpdir=spools)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "piped.gcode"
    argv = " ".join(f'"{a}"' for a in map(str, args))
    r = _bash(f'"$GCODEMAG" process <(cat "$SRC") {argv} -o "$OUT"', spools, SRC=src, OUT=out)
    assert r.returncode == 0, r.stderr
    assert out.read_bytes() == ref.read_bytes()
    assert list(spools.iterdir()) == []  # the spool is gone


def test_stdin_same_bytes_as_the_file(tmp_path):
    ref = tmp_path / "ref.gcode"
    assert _script("process", BAR_GCODE, "--pole-map", BAR, "-o", ref).returncode == 0
    r = subprocess.run([str(SCRIPT), "process", "-", "--pole-map", str(BAR), "-o", "-"],
                       input=BAR_GCODE.read_bytes(), capture_output=True, env=_env(), timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout == ref.read_bytes()


def test_fifo_with_a_writer_thread_through_the_api(tmp_path):
    """A named FIFO, written by a thread: process, jobs=2 (the worker reads the spool)."""
    fifo = tmp_path / "in.gcode"
    os.mkfifo(fifo)
    writer = _feed_fifo(fifo, CAPSULE_GCODE.read_bytes())
    out = tmp_path / "fifo.mag.gcode"
    s = gcodemag.process(str(fifo), str(CAPSULE), output=str(out), jobs=2)
    assert writer.join() == 1  # opened once
    ref = tmp_path / "ref.mag.gcode"
    s_ref = gcodemag.process(str(CAPSULE_GCODE), str(CAPSULE), output=str(ref), jobs=1)
    assert out.read_bytes() == ref.read_bytes()
    assert s.toggles == s_ref.toggles and s.frame_offset_mm == s_ref.frame_offset_mm


def test_check_reads_a_fifo_once(tmp_path):
    processed = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(BAR_GCODE), str(BAR), output=str(processed))
    ref = run("check", processed, "--pole-map", BAR)
    fifo = tmp_path / "bar.mag.gcode.fifo"
    os.mkfifo(fifo)
    writer = _feed_fifo(fifo, processed.read_bytes())
    piped = run("check", fifo, "--pole-map", BAR)
    assert writer.join() == 1
    assert piped.exit_code == ref.exit_code == 0
    # the same report; only the first line names the file
    assert piped.output.split("\n", 1)[1] == ref.output.split("\n", 1)[1]
    assert piped.output.startswith(f"{fifo}: ")


def test_preview_of_process_substitution_same_picture(tmp_path):
    """The preview reads its file more than once (and maps it): a pipe is spooled under its own
    base name, so the picture (whose title is the file's name) equals that of a regular file."""
    spools = tmp_path / "tmp"
    spools.mkdir()
    r = _bash('exec 3< "$SRC"; "$GCODEMAG" preview <(cat "$SRC") --pole-map "$MAP" -o "$OUT" '
              '&& basename <(true)', spools, SRC=BAR_GCODE, MAP=BAR, OUT=tmp_path / "piped.png")
    assert r.returncode == 0, r.stderr
    fd_name = r.stdout.decode().strip().splitlines()[-1]  # the name bash gives the pipe (63)
    same_name = tmp_path / "fd" / fd_name
    same_name.parent.mkdir()
    shutil.copy(BAR_GCODE, same_name)
    assert run("preview", same_name, "--pole-map", BAR, "-o", tmp_path / "ref.png").exit_code == 0
    assert (tmp_path / "piped.png").read_bytes() == (tmp_path / "ref.png").read_bytes()
    assert list(spools.iterdir()) == []


def test_stream_source_from_a_fifo_sends_every_line(tmp_path):
    from gcodemag.emulate import EmulatorConfig, VirtualPrinter
    from gcodemag.profiles import load_profile
    from gcodemag.stream.profile import stream_profile_from
    coil = stream_profile_from(load_profile()).coil_commands
    processed = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(BAR_GCODE), str(BAR), output=str(processed))

    def sent(path):
        with VirtualPrinter(EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01,
                                           coil_commands=coil)) as printer:
            r = run("stream", path, "--port", printer.port, "--startup-wait", "1", "--no-keys")
            assert r.exit_code == 0, r.output
            return [a.command for a in printer.accepted() if a.n and a.command != "M105"]
    ref = sent(processed)
    fifo = tmp_path / "job.fifo"
    os.mkfifo(fifo)
    writer = _feed_fifo(fifo, processed.read_bytes())
    piped = sent(fifo)
    assert writer.join() == 1
    assert piped == ref and len(ref) > 1000


# == 2. no output names an input; all outputs or none ==============================================
@pytest.fixture
def work(tmp_path):
    src = tmp_path / "part.gcode"
    shutil.copy(BAR_GCODE, src)
    mp = tmp_path / "map.toml"
    shutil.copy(BAR, mp)
    prof = tmp_path / "mine.toml"
    prof.write_text('[profile]\nname = "mine"\nextends = "sandraw-s180"\n')
    return tmp_path, src, mp, prof


def _snapshot(folder: Path) -> dict:
    return {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file() or p.is_symlink()}


@pytest.mark.parametrize("extra,what", [
    (["-o", "{out}", "--report", "{src}"], "report would overwrite the input"),
    (["-o", "{map}"], "output would overwrite the pole map"),
    (["-o", "{out}", "--report", "{map}"], "report would overwrite the pole map"),
    (["-o", "{prof}"], "output would overwrite the profile"),
    (["-o", "{out}", "--report", "{out}"], "report and output name the same file"),
    (["-o", "{out}", "--report", "{srclink}"], "report would overwrite the input"),
    (["-o", "{out}", "--report", "{srchard}"], "report would overwrite the input"),
    (["--in-place", "--report", "{src}"], "report would overwrite the input"),
    (["-o", "{src}", "--report", "{srclink}"], "report would overwrite the input"),
    (["-o", "-", "--report", "-"], "both go to stdout"),
], ids=["report=input", "out=map", "report=map", "out=profile", "report=out", "report=symlink",
        "report=hardlink", "in-place-report=input", "out=input-report=link", "both-stdout"])
def test_an_output_naming_an_input_is_refused(work, extra, what):
    tmp, src, mp, prof = work
    (tmp / "link.gcode").symlink_to(src)
    os.link(src, tmp / "hard.gcode")
    names = {"src": src, "map": mp, "prof": prof, "out": tmp / "out.gcode",
             "srclink": tmp / "link.gcode", "srchard": tmp / "hard.gcode"}
    before = _snapshot(tmp)
    args = [a.format(**names) for a in extra]
    r = run("process", src, "--pole-map", mp, "--profile", prof, *args)
    assert r.exit_code == 2
    assert what in _one_error_line(r.output)
    assert _snapshot(tmp) == before


@pytest.mark.parametrize("command", [
    ["check", "{src}", "--pole-map", "{map}", "--json", "{map}"],
    ["check", "{src}", "--json", "{src}"],
    ["preview", "{src}", "--pole-map", "{map}", "-o", "{map}"],
    ["preview", "{src}", "-o", "{srclink}"],
    ["stream", "{src}", "--port", "/nonexistent/tty", "--log", "{src}"],
], ids=["check-json=map", "check-json=input", "preview=map", "preview=input-link", "stream-log=input"])
def test_other_commands_refuse_an_output_naming_an_input(work, command):
    tmp, src, mp, prof = work
    (tmp / "link.gcode").symlink_to(src)
    before = _snapshot(tmp)
    r = run(*[a.format(src=src, map=mp, srclink=tmp / "link.gcode") for a in command])
    assert r.exit_code == 2
    assert "would overwrite the" in _one_error_line(r.output)
    assert _snapshot(tmp) == before


def test_in_place_with_an_unwritable_report_changes_nothing(work):
    tmp, src, mp, _ = work
    before = _snapshot(tmp)
    bad = _unwritable_dir(tmp) / "report.json"
    r = run("process", src, "--pole-map", mp, "--in-place", "--report", bad)
    assert r.exit_code == 2
    assert "report" in _one_error_line(r.output)
    assert {k: v for k, v in _snapshot(tmp).items()} == before


def test_a_failing_report_leaves_no_output(work, dev_full):
    """The G-code is complete before the report fails (/dev/full): neither is written."""
    tmp, src, mp, _ = work
    before = _snapshot(tmp)
    r = run("process", src, "--pole-map", mp, "-o", tmp / "out.gcode", "--report", "/dev/full")
    assert r.exit_code == 2
    assert "No space left on device" in _one_error_line(r.output)
    assert _snapshot(tmp) == before


def test_output_equal_to_input_is_in_place(work):
    tmp, src, mp, _ = work
    ref = tmp / "ref.gcode"
    assert run("process", src, "--pole-map", mp, "-o", ref).exit_code == 0
    r = run("process", src, "--pole-map", mp, "-o", src)
    assert r.exit_code == 0
    assert src.read_bytes() == ref.read_bytes()


def test_in_place_through_a_symlink_edits_the_target_and_keeps_mode(work):
    tmp, src, mp, _ = work
    ref = tmp / "ref.gcode"
    assert run("process", src, "--pole-map", mp, "-o", ref).exit_code == 0
    src.chmod(0o640)
    link = tmp / "sliced.gcode"
    link.symlink_to(src.name)
    r = run("process", "--pole-map", mp, "--in-place", link)
    assert r.exit_code == 0, r.output
    assert link.is_symlink() and os.readlink(link) == src.name
    assert src.read_bytes() == ref.read_bytes()
    assert stat.S_IMODE(src.stat().st_mode) == 0o640
    assert sorted(p.name for p in tmp.iterdir()) == ["map.toml", "mine.toml", "part.gcode",
                                                    "ref.gcode", "sliced.gcode"]


def test_in_place_on_a_hard_link_says_the_other_names_keep_the_slicer_file(work):
    tmp, src, mp, _ = work
    original = src.read_bytes()
    other = tmp / "other.gcode"
    os.link(src, other)
    r = run("process", src, "--pole-map", mp, "--in-place")
    assert r.exit_code == 0
    assert "had 2 hard links" in r.output
    assert other.read_bytes() == original and src.read_bytes() != original


def test_in_place_refuses_a_pipe(tmp_path):
    spools = tmp_path / "tmp"
    spools.mkdir()
    r = _bash('"$GCODEMAG" process --pole-map "$MAP" --in-place <(cat "$SRC")', spools,
              MAP=BAR, SRC=BAR_GCODE)
    assert r.returncode == 2
    assert "regular file" in _one_error_line(r.stderr.decode())


# == 3. bad paths: every command, every path option ================================================
#: (command path, parameter name) -> ("in" | "out", how it is given: "" positional, else the flag)
PATH_PARAMS = {
    ("process", "input"): ("in", ""), ("process", "pole_map"): ("in", "--pole-map"),
    ("process", "profile"): ("in", "--profile"), ("process", "output"): ("out", "-o"),
    ("process", "report"): ("out", "--report"),
    ("check", "file"): ("in", ""), ("check", "pole_map"): ("in", "--pole-map"),
    ("check", "profile"): ("in", "--profile"), ("check", "json_path"): ("out", "--json"),
    ("preview", "file"): ("in", ""), ("preview", "pole_map"): ("in", "--pole-map"),
    ("preview", "profile"): ("in", "--profile"), ("preview", "output"): ("out", "-o"),
    ("coil fit", "csv_path"): ("in", ""), ("coil fit", "profile"): ("in", "--profile"),
    ("stream", "input"): ("in", ""), ("stream", "port"): ("in", "--port"),
    ("stream", "profile"): ("in", "--profile"), ("stream", "pole_map"): ("in", "--pole-map"),
    ("stream", "log_path"): ("out", "--log"),
    ("emulate", "profile"): ("in", "--profile"), ("emulate", "link_path"): ("out", "--link"),
    ("emulate", "coil_log_path"): ("out", "--coil-log"),
    ("profiles", "name"): ("in", ""),
    ("info", "file"): ("in", ""), ("info", "profile"): ("in", "--profile"),
    ("map new", "file"): ("in", ""), ("map new", "profile"): ("in", "--profile"),
    ("map new", "output"): ("out", "-o"),
    ("field", "files"): ("in", ""), ("field", "pole_maps"): ("in", "--pole-map"),
    ("field", "profile"): ("in", "--profile"), ("field", "json_path"): ("out", "--json"),
    ("field", "picture"): ("out", "-o"),
}
#: string parameters that are not paths
NOT_PATHS = {("process", "poles_from_tools"), ("preview", "layers"), ("preview", "section"),
             ("map new", "extent_mm"),
             ("map new", "stripes"), ("map new", "halves"), ("map new", "polarity"),
             ("slicer install-cura", "folder"),  # a folder, made if missing (as Cura does)
             ("field", "model"), ("field", "frame"), ("field", "lines"), ("field", "plane"),
             ("field", "points")}


def _commands(group: click.Group, prefix=()):
    for name, cmd in sorted(group.commands.items()):
        if isinstance(cmd, click.Group):
            yield from _commands(cmd, prefix + (name,))
        else:
            yield " ".join(prefix + (name,)), cmd


def test_every_path_parameter_is_listed():
    """A new command or option that takes a string must be classified here (and so is tested)."""
    found = set()
    for name, cmd in _commands(main):
        for p in cmd.params:
            if p.name == "help" or not isinstance(p.type, (click.types.StringParamType,
                                                           click.Path, click.File)):
                continue
            found.add((name, p.name))
    assert found == set(PATH_PARAMS) | NOT_PATHS


def _heating_csv(path: Path) -> None:
    import math
    rows = ["time_s,temp_c,current_a"]
    for k in range(400):
        t = 4.0 * k
        on = t < 800
        temp = 25 + 30 * (1 - math.exp(-t / 120)) if on else \
            25 + 30 * (1 - math.exp(-800 / 120)) * math.exp(-(t - 800) / 120)
        rows.append(f"{t:.1f},{temp:.4f},{3.0 if on else 0.0}")
    path.write_text("\n".join(rows) + "\n")


def _bed_map(tmp: Path) -> Path:
    """The bar's map in bed coordinates (with a bed map nothing reads the G-code early)."""
    m = tmp / "bed-map.toml"
    m.write_text('version = 1\nframe = "bed"\n[[region]]\nname = "bar"\n'
                 'box = { min = [90, 95, 0], max = [110, 100, 2] }\npolarity = "N"\n')
    return m


def _valid(tmp: Path) -> dict[str, dict[str, str]]:
    """A command line per command with every other path valid (positional first)."""
    csv = tmp / "heating.csv"
    _heating_csv(csv)
    g = str(BAR_GCODE)
    return {
        "process": {"": g, "--pole-map": str(_bed_map(tmp)), "-o": str(tmp / "out.gcode")},
        "check": {"": g, "--pole-map": str(BAR), "--json": str(tmp / "check.json")},
        "preview": {"": g, "--pole-map": str(BAR), "-o": str(tmp / "p.png")},
        "coil fit": {"": str(csv)},
        "stream": {"": g, "--port": "loop://", "--startup-wait": "0", "--no-keys": None, "--allow-no-coil": None},
        "emulate": {"--time-scale": "0", "--run-for-s": "0", "--coil-log": str(tmp / "coil.tsv")},
        "profiles": {},
        "info": {"": g, "--no-time": None},
        "map new": {"": g, "--polarity": "N", "-o": str(tmp / "new.toml")},
        "field": {"": g, "--pole-map": str(BAR), "--json": str(tmp / "field.json"),
                  "-o": str(tmp / "field.png"), "--plane": "none"},
    }


def _bad(kind: str, io_: str, flag: str, tmp: Path) -> str:
    bad = tmp / "bad"
    bad.mkdir(exist_ok=True)
    if kind == "missing":
        return str(bad / "nope.toml") if io_ == "in" else str(bad / "no-folder" / "x.out")
    if kind == "directory":
        return str(bad) + "/"
    if io_ == "in":
        return str(_unreadable(tmp))
    return str(_unwritable_dir(tmp) / "x.out")


@pytest.mark.parametrize("kind", ["missing", "directory", "unreadable"])
@pytest.mark.parametrize("command,param", sorted(PATH_PARAMS))
def test_bad_path_one_line_exit_2_nothing_written(tmp_path, command, param, kind):
    io_, flag = PATH_PARAMS[(command, param)]
    args = dict(_valid(tmp_path)[command])
    bad = _bad(kind, io_, flag, tmp_path)
    args[flag] = bad
    argv = command.split()
    if "" in args:
        argv.append(args.pop(""))
    for k, v in args.items():
        argv += [k] if v is None else [k, v]
    before = {p for p in tmp_path.rglob("*")}
    r = CliRunner().invoke(main, argv, catch_exceptions=False)  # a traceback raises here
    assert r.exit_code == 2, r.output
    line = _one_error_line(r.output)
    assert bad.rstrip("/") in line
    assert {p for p in tmp_path.rglob("*")} == before  # no output, no temporary file


@pytest.mark.parametrize("frame", ["part", "bed"])
def test_missing_input_real_subprocess(tmp_path, frame):
    """The issue's reproducer (a FileNotFoundError traceback from os.path.getsize: with a
    bed-frame map nothing opened the file before that)."""
    m = _bed_map(tmp_path) if frame == "bed" else Path(shutil.copy(BAR, tmp_path / "map.toml"))
    r = _script("process", "nope.gcode", "--pole-map", m, "-o", "x.gcode", cwd=tmp_path)
    assert r.returncode == 2
    assert _one_error_line(r.stderr.decode()) == "gcodemag: error: nope.gcode: no such file"
    assert sorted(p.name for p in tmp_path.iterdir()) == [m.name]


def test_dangling_symlink_input(tmp_path):
    link = tmp_path / "sliced.gcode"
    link.symlink_to(tmp_path / "gone.gcode")
    r = run("process", link, "--pole-map", BAR, "-o", tmp_path / "o.gcode")
    assert r.exit_code == 2
    assert "points to a missing" in _one_error_line(r.output)


# == 4. a bare profile name is a shipped profile, whatever the folder holds ========================
@pytest.mark.parametrize("entry", ["dir", "file"])
def test_bare_profile_name_in_a_folder_holding_that_name(tmp_path, entry):
    if entry == "dir":
        (tmp_path / "klipper").mkdir()
    else:
        (tmp_path / "klipper").write_text("not a profile\n")
    r = _script("profiles", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "klipper" in r.stdout.decode()
    r = _script("profiles", "klipper", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "SET_PIN" in r.stdout.decode()
    r = _script("process", BAR_GCODE, "--pole-map", BAR, "--profile", "klipper", "-o", "o.gcode",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "SET_PIN" in (tmp_path / "o.gcode").read_text()


def test_profile_path_needs_a_separator_or_toml(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "mine.toml").write_text('[profile]\nname = "mine"\nextends = "klipper"\n')
    r = run("profiles", "mine.toml")
    assert r.exit_code == 0 and 'name = "mine"' in r.output
    r = run("profiles", "./nope")
    assert "profile file not found" in _one_error_line(r.output)
    r = run("profiles", "mine")
    assert "unknown profile 'mine'" in _one_error_line(r.output)


# == 5. a map that receives no extrusion ===========================================================
def _map(tmp: Path, frame: str, box: str, extent: str = "") -> Path:
    p = tmp / f"{frame}.toml"
    p.write_text(f'version = 1\nframe = "{frame}"\n{extent}[[region]]\nname = "bar"\n'
                 f'box = {box}\nstripes = {{ axis = "x", from = 0.0, to = 20.0, pattern = "SNNS" }}\n')
    return p


def test_bed_map_far_from_the_part_exits_2_with_bounds_and_hint(tmp_path):
    m = _map(tmp_path, "bed", "{ min = [0, 0, 0], max = [20, 5, 2] }")
    out = tmp_path / "o.gcode"
    r = run("process", BAR_GCODE, "--pole-map", m, "-o", out)
    assert r.exit_code == 2
    line = _one_error_line(r.output)
    assert "X 0.00..20.00 Y 0.00..5.00 Z 0.00..2.00" in line  # the map's bounds
    assert "the part's extrusion X " in line and "Z 0.20..2.00" in line  # the part's bounds
    assert 'did you mean frame = "part"' in line and "--allow-unmagnetised" in line
    assert not out.exists()
    r = run("process", BAR_GCODE, "--pole-map", m, "-o", out, "--allow-unmagnetised")
    assert r.exit_code == 0 and out.exists()
    assert "coil toggles 0" in r.output


def test_part_map_given_in_bed_coordinates_hints_bed(tmp_path):
    # the bar lies at X 90..110, Y 95..100 on the bed: a part-frame map written in bed coordinates
    m = _map(tmp_path, "part", "{ min = [90, 95, 0], max = [110, 100, 2] }",
             "extent = { min = [90, 95, 0], max = [110, 100, 2] }\n")
    with pytest.raises(InputError, match='did you mean frame = "bed"') as ei:
        gcodemag.process(str(BAR_GCODE), str(m), output=str(tmp_path / "o.gcode"))
    assert "no extrusion falls in any region" in str(ei.value)
    assert not (tmp_path / "o.gcode").exists()


def test_allow_unmagnetised_api_keyword(tmp_path):
    m = _map(tmp_path, "bed", "{ min = [0, 0, 0], max = [20, 5, 2] }")
    s = gcodemag.process(str(BAR_GCODE), str(m), output=str(tmp_path / "o.gcode"),
                         allow_unmagnetised=True)
    assert s.toggles == 0 and s.length_mm["N"] == s.length_mm["S"] == 0.0


# == 6. environment: full disk, signals ============================================================
@pytest.fixture
def dev_full():
    if not stat.S_ISCHR(os.stat("/dev/full").st_mode):
        pytest.skip("/dev/full is not the device here (something replaced it)")
    yield
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)  # a device is written, never replaced


def test_default_polarity_magnetises_without_regions_hit(tmp_path):
    """default = "N" magnetises the part even where no region applies: a warning, not a refusal."""
    m = _map(tmp_path, "bed", "{ min = [0, 0, 0], max = [20, 5, 2] }").read_text()
    (tmp_path / "n.toml").write_text(m.replace('frame = "bed"\n', 'frame = "bed"\ndefault = "N"\n'))
    s = gcodemag.process(str(BAR_GCODE), str(tmp_path / "n.toml"), output=str(tmp_path / "o.gcode"))
    assert s.length_mm["N"] > 0
    assert any('region "bar" matches no extrusion' in w for w in s.warnings)


def test_stdout_on_a_full_disk(tmp_path, dev_full):
    with open("/dev/full", "wb") as full:
        r = _script("process", BAR_GCODE, "--pole-map", BAR, "-o", "-", stdout=full)
    assert r.returncode == 2
    assert "No space left on device" in _one_error_line(r.stderr.decode())


def test_output_on_dev_full(tmp_path, dev_full):
    """(gcodemag once renamed its temporary file over /dev/full, replacing the device.)"""
    r = _script("process", BAR_GCODE, "--pole-map", BAR, "-o", "/dev/full")
    assert r.returncode == 2
    assert "No space left on device" in _one_error_line(r.stderr.decode())


@pytest.fixture
def small_fs(tmp_path):
    """A real filesystem with little room (tmpfs, 48 KB): the input fits, its output does not."""
    mnt = tmp_path / "small"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=48k", "tmpfs", str(mnt)],
                       capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", str(mnt)], check=True)


def test_in_place_on_a_full_disk_leaves_the_input(small_fs):
    src = small_fs / "bar.gcode"
    shutil.copy(BAR_GCODE, src)  # 38 KB; the processed file is 65 KB
    r = _script("process", src, "--pole-map", BAR, "--in-place")
    assert r.returncode == 2
    assert "No space left on device" in _one_error_line(r.stderr.decode())
    assert src.read_bytes() == BAR_GCODE.read_bytes()
    assert [p.name for p in small_fs.iterdir()] == ["bar.gcode"]


def _blocked_on_fifo(tmp_path, *extra):
    """A real `gcodemag process FIFO -o out` that has staged its output and waits for input."""
    fifo = tmp_path / "in.gcode"
    os.mkfifo(fifo)
    spools = tmp_path / "tmp"
    spools.mkdir()
    p = subprocess.Popen([str(SCRIPT), "process", str(fifo), "--pole-map", str(BAR), "-o",
                          str(tmp_path / "out.gcode"), *extra], env=_env(spools),
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    return p, fifo, spools


def test_sigterm_leaves_no_temporary_file(tmp_path):
    p, fifo, spools = _blocked_on_fifo(tmp_path)
    try:
        _wait_for(lambda: any(n.startswith(".out.gcode.") for n in os.listdir(tmp_path)),
                  "the staged output")
        # feed half the file and keep the FIFO open: the process is mid-read, spool half full
        w = open(fifo, "wb")
        w.write(BAR_GCODE.read_bytes()[:20000])
        w.flush()
        _wait_for(lambda: any(os.path.getsize(f) for d in spools.iterdir() for f in d.iterdir())
                  if any(spools.iterdir()) else False, "the spool to fill")
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=120)
        w.close()
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == -signal.SIGTERM  # ends by the signal, as its sender expects
    assert "Traceback" not in err.decode()
    assert err.decode().strip() == "gcodemag: terminated (SIGTERM); nothing was written"
    assert sorted(os.listdir(tmp_path)) == ["in.gcode", "tmp"]
    assert list(spools.iterdir()) == []


def _mapped(pid: int, fragment: str) -> bool:
    try:
        with open(f"/proc/{pid}/maps") as f:
            return fragment in f.read()
    except OSError:
        return False


@pytest.mark.parametrize("when", ["imports", "blocked-on-input"])
def test_ctrl_c_gives_one_line_and_130(tmp_path, when):
    """Ctrl-C while the modules are importing (numpy's extension is mapped: the imports are under
    way, as they take far longer than the rest of start-up), and while waiting for input."""
    p, fifo, spools = _blocked_on_fifo(tmp_path)
    try:
        if when == "imports":
            _wait_for(lambda: _mapped(p.pid, "_multiarray_umath"), "numpy to load")
        else:
            _wait_for(lambda: any(n.startswith(".out.gcode.") for n in os.listdir(tmp_path)),
                      "the staged output")
        os.killpg(p.pid, signal.SIGINT)
        out, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert "Traceback" not in err.decode(), err.decode()
    assert p.returncode == 130
    assert err.decode().strip() == "gcodemag: interrupted"
    assert sorted(os.listdir(tmp_path)) == ["in.gcode", "tmp"]


def test_output_naming_a_mesh_of_the_map_is_refused(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    trimesh.creation.box(extents=(20, 5, 2)).export(tmp_path / "box.stl")
    before = (tmp_path / "box.stl").read_bytes()
    m = tmp_path / "mesh.toml"
    m.write_text('version = 1\nframe = "bed"\n[[region]]\nname = "m"\nmesh = { file = "box.stl" }\n'
                 'polarity = "N"\n')
    r = run("process", BAR_GCODE, "--pole-map", m, "-o", tmp_path / "o.gcode", "--report",
            tmp_path / "box.stl")
    assert r.exit_code == 2
    assert "report would overwrite the mesh of the pole map" in _one_error_line(r.output)
    assert (tmp_path / "box.stl").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box.stl", "mesh.toml"]


def test_sigkill_leaves_a_temporary_file_that_the_next_run_reports(tmp_path):
    """SIGKILL cannot be handled: the staged temporary file stays. The next run names it."""
    p, fifo, spools = _blocked_on_fifo(tmp_path)
    try:
        _wait_for(lambda: any(n.startswith(".out.gcode.") for n in os.listdir(tmp_path)),
                  "the staged output")
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    (stale,) = [n for n in os.listdir(tmp_path) if n.startswith(".out.gcode.")]
    r = run("process", BAR_GCODE, "--pole-map", BAR, "-o", tmp_path / "out.gcode")
    assert r.exit_code == 0
    assert f"warning: {tmp_path / stale}: a temporary file left by an earlier run" in r.output
    assert (tmp_path / stale).exists()  # reported, not removed
    for d in spools.iterdir():  # what the killed run left in its TMPDIR (nothing could remove it)
        shutil.rmtree(d) if d.is_dir() else d.unlink()


def test_one_job_record_and_keywords_give_the_same_file(tmp_path):
    """api.process takes its options as one ProcessJob; keywords override the record's fields."""
    import dataclasses

    from gcodemag import ProcessJob
    src, bar = BAR_GCODE, BAR
    by_kw, by_job = tmp_path / "kw.gcode", tmp_path / "job.gcode"
    gcodemag.process(str(src), str(bar), output=str(by_kw), annotate_moves=True, jobs=1)
    job = ProcessJob(output=str(tmp_path / "other.gcode"), annotate_moves=True, jobs=1)
    gcodemag.process(str(src), str(bar), job, output=str(by_job))
    assert by_job.read_bytes() == by_kw.read_bytes()
    assert not (tmp_path / "other.gcode").exists()  # the keyword won over the record's output
    with pytest.raises(TypeError):
        gcodemag.process(str(src), str(bar), annotate_move=True)
    assert {f.name for f in dataclasses.fields(ProcessJob)} >= {"output", "jobs", "thermal_guard"}


def test_ctrl_c_just_after_the_temporary_is_made_leaves_nothing(tmp_path, monkeypatch):
    """The race the Ctrl-C tests hit under load: a real SIGINT arriving between the temporary
    output's creation and its registration. The signal waits for the registration, so the
    interrupted run removes the file."""
    import tempfile as _tempfile

    from gcodemag.files import outputs

    real = _tempfile.mkstemp

    def mkstemp_then_sigint(*a, **kw):
        made = real(*a, **kw)
        os.kill(os.getpid(), signal.SIGINT)   # delivered at once unless held
        return made

    monkeypatch.setattr(outputs.tempfile, "mkstemp", mkstemp_then_sigint)
    with pytest.raises(KeyboardInterrupt):
        with outputs.Outputs([]) as outs:
            outs.add(str(tmp_path / "out.gcode"), "output")
            raise AssertionError("the interrupt should have come before this")
    assert os.listdir(tmp_path) == []
