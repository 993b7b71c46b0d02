"""docs/tutorial.md runs as written: every ``sh`` block, in order, in one shell, in a fresh folder.

The blocks marked ``text`` are output to compare by eye, or commands for the user's own machine
(installing, ``usermod``); the test checks that those are the only commands left out.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import ROOT

TUTORIAL = ROOT / "docs" / "tutorial.md"
BLOCK = re.compile(r"^```(\w+)\n(.*?)^```", re.M | re.S)
NOT_RUN = {"python3 -m venv .venv && . .venv/bin/activate && pip install .",
           'sudo usermod -aG dialout "$USER"'}


def _blocks(kind):
    return [body for k, body in BLOCK.findall(TUTORIAL.read_text(encoding="utf-8")) if k == kind]


def test_only_output_and_machine_setup_are_left_out():
    commands = {ln for body in _blocks("text") for ln in body.splitlines()
                if ln and not ln.startswith((" ", "bar.gcode"))}
    assert commands == NOT_RUN


@pytest.mark.skipif(shutil.which("prusa-slicer") is None,
                    reason="the tutorial slices with PrusaSlicer (Debian: apt-get install prusa-slicer)")
def test_every_command_of_the_tutorial_runs(tmp_path):
    (tmp_path / "samples").symlink_to(ROOT / "samples")
    script = "set -euo pipefail\n" + "\n".join(_blocks("sh"))
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
               HOME=str(tmp_path))
    r = subprocess.run(["bash", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    part = tmp_path / "my-bar"
    for name in ("bar.gcode", "bar.toml", "bar-map.png", "bar.mag.gcode", "bar.png", "bar-layers.png",
                 "bar.html", "stream.log", "cura-scripts/GcodemagMagnetise.py"):
        assert (part / name).is_file(), name
    assert "fidelity 1.00000" in r.stdout
    assert "all limits pass" in r.stdout
    log = (part / "stream.log").read_text()
    assert "M3 S255" in log and "M4 S255" in log   # the coil commands reached the printer
