"""A mismatch shorter than the file's coordinate precision is not drawn as misplacement (issue 10,
item 4): the boundary of a processed file is written at its precision, so it lands up to that far
from the exact one."""

from __future__ import annotations

import numpy as np

from gcodemag.preview import load_toolpath
from gcodemag.sim import check

MAP = """version = 1
frame = "bed"
default = "off"
[[region]]
name = "bar"
box = { min = [80, 87.5, 0], max = [100, 92.5, 2] }
stripes = { axis = "x", from = 80.0, to = 100.0, pattern = "SNNS", widths = [5, 5, 5.0004, 4.9996] }
"""


def _file(tmp_path, split_x):
    """A move across the stripe edge at x = 95.0004, switched to N at split_x instead (3 decimals)."""
    path = tmp_path / f"split_{split_x}.gcode"
    path.write_text("\n".join([
        "M5 ; gcodemag: start", "G21", "G90", "M83", "G1 Z1 F600", "G1 X97 Y90 F1200",
        'M4 S255 ; gcodemag: S', f"G1 X{split_x} Y90 E0.5",
        'M3 S255 ; gcodemag: N', "G1 X93 Y90 E0.5", "M5 ; gcodemag: end"]) + "\n")
    return path


def _mismatched_mm(tp):
    s = tp.seg
    bad = (s["kind"] == 1) & (s["target"] >= 0) & (s["realised"] != s["target"])
    d = np.column_stack([s[a + "1"][bad] - s[a + "0"][bad] for a in "xyz"])
    return float(np.sqrt((d ** 2).sum(axis=1)).sum())


def test_a_boundary_off_by_less_than_the_precision_is_not_drawn_or_counted(tmp_path):
    pmap = tmp_path / "bar.toml"
    pmap.write_text(MAP)
    near = _file(tmp_path, "95")           # 0.0004 mm from the edge: below 0.001 mm (3 decimals)
    far = _file(tmp_path, "94.99")         # 0.0104 mm from it: real misplacement
    assert _mismatched_mm(load_toolpath(str(near), str(pmap))) == 0.0
    assert _mismatched_mm(load_toolpath(str(far), str(pmap))) > 0.01
    rep = check(str(near), str(pmap), min_fidelity=0.99999)
    assert rep.summary["misplaced_mm"] == 0.0 and rep.summary["worst_moves"] == []
    rep = check(str(far), str(pmap), min_fidelity=0.99999)
    assert rep.summary["misplaced_mm"] > 0.01
