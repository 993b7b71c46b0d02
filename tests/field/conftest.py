"""Shared inputs of the field tests: the PrusaSlicer samples processed with their maps, and
hand-written G-code whose moments are known by hand."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
BAR_MAP = SAMPLES / "bar-snns.toml"
CAPSULE_MAP = SAMPLES / "capsule-nssn-snns.toml"
CAPSULE8_MAP = SAMPLES / "capsule-nssnnssn.toml"

#: M0 of the closed-form checks (MAGNETICS.md): 100 kA/m, J = mu0 M0 = 0.12566 T.
M0_A_M = 100e3


def gcodemag_cli(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    """The real command (``python -m gcodemag.cli``), as a user runs it."""
    run = subprocess.run([sys.executable, "-m", "gcodemag.cli", *args], capture_output=True, text=True)
    if check and run.returncode != 0:
        raise AssertionError(f"gcodemag {' '.join(args)}: exit {run.returncode}\n{run.stdout}\n{run.stderr}")
    return run


@pytest.fixture(scope="session")
def processed(tmp_path_factory, processed) -> dict[str, Path]:
    """bar (SNNS), capsule (NSSN/SNNS) and capsule8 (NSSNNSSN), processed with the defaults (the
    session's runs, which other tests read too), under the names the field reports print."""
    d = tmp_path_factory.mktemp("field_processed")
    out = {}
    for name, src, pmap in (("bar", "prusaslicer_bar.gcode", BAR_MAP),
                            ("capsule", "prusaslicer_capsule.gcode", CAPSULE_MAP),
                            ("capsule8", "prusaslicer_capsule.gcode", CAPSULE8_MAP)):
        target = d / f"{name}.mag.gcode"
        shutil.copyfile(processed(SAMPLES / src, pmap).path, target)
        out[name] = target
    return out


def serpentine_block(path: Path, *, layers: int = 10, lines: int = 11, length_mm: float = 20.0,
                     pitch_mm: float = 0.45, layer_mm: float = 0.2, e_per_mm: float = 0.04,
                     x0: float = 90.0, y0: float = 97.5) -> float:
    """A block of back-and-forth lines along X (absolute E, 1.75 mm filament), no coil commands.
    Returns the total E (mm)."""
    out = ["; hand-made block", "; filament_diameter = 1.75", "G21", "G90", "M82", "G92 E0",
           f"G0 X{x0:.3f} Y{y0 + pitch_mm / 2:.3f} Z{layer_mm:.3f} F3000"]
    e = 0.0
    for k in range(layers):
        z = layer_mm * (k + 1)
        for j in range(lines):
            y = y0 + pitch_mm * (j + 0.5)
            a, b = (x0, x0 + length_mm) if j % 2 == 0 else (x0 + length_mm, x0)
            out.append(f"G0 X{a:.3f} Y{y:.3f} Z{z:.3f} F3000")
            e += e_per_mm * length_mm
            out.append(f"G1 X{b:.3f} Y{y:.3f} E{e:.5f} F1200")
    path.write_text("\n".join(out) + "\n")
    return e
