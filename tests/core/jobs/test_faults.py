"""The worker dies, the main process is stopped, the output is abandoned: an error (never a
traceback), no output file, and the worker never left running.

Where a test needs the worker to be still running at some moment it does not rely on timing: the
pipe between the processes is the only queue, so the worker can be ahead of this process by at most
the pipe's capacity (plus the one message it is writing). The tests choose files and chunk sizes
whose messages add up to far more than that, and assert that precondition from the real message
sizes."""

from __future__ import annotations

import fcntl
import gc
import multiprocessing
import os
import re
import signal
import struct
import subprocess
import sys
import termios
from pathlib import Path

import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main as cli_main
from gcodemag.errors import GcodemagError
from gcodemag.files.inputs import open_gcode_lines
from gcodemag.files.outputs import atomic_write
from gcodemag.process import ProcessOptions

from .support import (BAR, CAPSULE, LINUX_FORK, PIPE_BUF, ROOT, SAMPLES, _FORKS, _KILL_NEXT_CHILD,
                      _children_of, _env, _file_lines, _message_sizes, _pipe_capacity, _processor,
                      _run, _running, _running_mentioning, _wait_for, _workers)

pytestmark = LINUX_FORK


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
