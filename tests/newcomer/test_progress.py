"""Progress bars on a real terminal (a pseudo-terminal), and silence everywhere else."""

from __future__ import annotations

import fcntl
import os
import pty
import struct
import subprocess
import sys
import termios

import pytest

from tests.conftest import SAMPLES

CAPSULE = "capsule6.gcode"  # the Cura capsule printed six times over: long enough to be watched
GCODEMAG = [sys.executable, "-m", "gcodemag.cli"]


@pytest.fixture
def work(tmp_path):
    text = (SAMPLES / "cura_capsule.gcode").read_text(encoding="utf-8")
    (tmp_path / CAPSULE).write_text(text * 6, encoding="utf-8")
    return tmp_path


def _on_a_terminal(args, env_extra, cwd):
    """Run with stderr on a 100-column pty; returns (exit code, what the terminal got)."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    env = {k: v for k, v in os.environ.items() if k not in ("SLIC3R_PP_OUTPUT_NAME", "GCODEMAG_PROGRESS")}
    env.update(env_extra)
    p = subprocess.Popen(GCODEMAG + args, stdout=subprocess.DEVNULL, stderr=slave, env=env, cwd=cwd)
    os.close(slave)
    out = b""
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # EIO: the child closed its side
            break
        if not data:
            break
        out += data
    os.close(master)
    return p.wait(timeout=120), out.decode("utf-8", "replace")


CASES = {
    "process": ["process", CAPSULE, "--pole-map", str(SAMPLES / "capsule-nssn-snns.toml"), "-o", "o.gcode",
                "--allow-unmagnetised"],
    "check": ["check", CAPSULE],
    "preview": ["preview", CAPSULE, "-o", "o.png"],
    "info": ["info", CAPSULE],
}


@pytest.mark.parametrize("command", sorted(CASES))
def test_a_bar_with_eta_on_a_terminal(work, command):
    rc, out = _on_a_terminal(CASES[command], {"GCODEMAG_PROGRESS_DELAY_S": "0"}, work)
    assert rc in (0, 1), out
    assert f"{command} {CAPSULE}" in out and "%|" in out and "<" in out, out  # [elapsed<eta]
    assert out.rstrip().endswith(" ") or "\r" in out  # the bar clears itself (leave=False)


@pytest.mark.parametrize("env", [{"GCODEMAG_PROGRESS_DELAY_S": "60"},  # work shorter than the delay
                                 {"GCODEMAG_PROGRESS_DELAY_S": "0", "SLIC3R_PP_OUTPUT_NAME": "x.gcode"},
                                 {"GCODEMAG_PROGRESS_DELAY_S": "0", "GCODEMAG_PROGRESS": "0"}],
                         ids=["short-work", "inside-a-slicer", "switched-off"])
def test_no_bar_for_short_work_inside_a_slicer_or_when_off(work, env):
    rc, out = _on_a_terminal(CASES["check"], env, work)
    assert rc in (0, 1) and "%|" not in out, out


def test_no_bar_when_stderr_is_not_a_terminal(work):
    r = subprocess.run(GCODEMAG + CASES["check"], capture_output=True, text=True, cwd=work,
                       env=dict(os.environ, GCODEMAG_PROGRESS_DELAY_S="0"))
    assert "%|" not in r.stderr and "%|" not in r.stdout


def test_stream_with_a_pole_map_shows_percent_and_eta(tmp_path):
    """`stream --pole-map` processes first, so the job has a size and a simulated ETA (it showed
    'progress ?' throughout). Through the real CLI to the virtual printer on a real pty."""
    from gcodemag.emulate import EmulatorConfig, VirtualPrinter
    from gcodemag.profiles import load_profile
    from gcodemag.stream.profile import stream_profile_from
    coil = stream_profile_from(load_profile("sandraw-s180")).coil_commands
    with VirtualPrinter(EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01, coil_commands=coil)) as printer:
        r = subprocess.run(GCODEMAG + ["stream", str(SAMPLES / "prusaslicer_bar.gcode"), "--pole-map",
                                       str(SAMPLES / "bar-snns.toml"), "--port", printer.port, "--no-keys",
                                       "--startup-wait", "1"], capture_output=True, text=True, timeout=300)
        taken = [a.command for a in printer.accepted() if a.n]
    assert r.returncode == 0, r.stderr
    assert "processed" in r.stderr and "before sending" in r.stderr
    assert "progress ?" not in r.stdout and "progress 100.0%" in r.stdout
    assert "(simulated)" in r.stdout
    assert "M3 S255" in taken and "M4 S255" in taken   # the processed job reached the printer
