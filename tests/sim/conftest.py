"""Helpers for the simulator tests: small profiles and hand-made G-code."""

import pathlib

import pytest

from gcodemag.profiles import load_profile

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"

#: The bed map of issue 10's reproducer: the bar's box with stripes S|N|N|S along x; its top face
#: (z = 2) is where the splitter once left moves unsplit.
REPRO_MAP = """version = 1
frame = "bed"
default = "off"
[[region]]
name = "bar"
box = { min = [80, 87.5, 0], max = [100, 92.5, 2] }
stripes = { axis = "x", from = 80.0, to = 100.0, pattern = "SNNS" }
"""

#: A planner whose numbers are easy by hand: 1000 mm/s^2 everywhere, junction deviation (so moves
#: start and end at rest), no slowdown.
JD_PLANNER = """
[planner]
max_feedrate_mm_s = { x = 500, y = 500, z = 12, e = 120 }
max_accel_mm_s2 = { x = 1000, y = 1000, z = 1000, e = 10000 }
print_accel_mm_s2 = 1000
retract_accel_mm_s2 = 1000
travel_accel_mm_s2 = 1000
junction_deviation_mm = 0.05
min_segment_time_s = 0
"""


@pytest.fixture
def make_profile(tmp_path):
    """make_profile(body, extends="sandraw-s180") -> Profile from a TOML written in tmp_path."""
    count = [0]

    def make(body: str, extends: str = "sandraw-s180"):
        count[0] += 1
        p = tmp_path / f"test{count[0]}.toml"
        p.write_text(f'[profile]\nname = "test{count[0]}"\nextends = "{extends}"\n' + body)
        return load_profile(str(p))

    return make


def line_moves(n, *, dx=10.0, feed_mm_min=6000, e_per_mm=0.01, y=100.0, x0=0.0):
    """n collinear extrusion moves along +X, each dx long."""
    out = []
    e = 0.0
    for i in range(n):
        e += dx * e_per_mm
        f = f" F{feed_mm_min}" if i == 0 else ""
        out.append(f"G1 X{x0 + dx * (i + 1):.3f} Y{y:.3f} E{e:.5f}{f}\n")
    return out
