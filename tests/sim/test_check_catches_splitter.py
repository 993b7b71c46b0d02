"""`check` judges `process` on its own: a splitter that drops a crossing, or misses one in a face plane
(the bug of issue 10), makes `check` fail and name the line."""

from __future__ import annotations

import importlib
import re

import numpy as np

import gcodemag
import gcodemag.split
from gcodemag.sim import check

PROCESS_MODULE = importlib.import_module("gcodemag.process_analysis")  # where the splitter is called

from .conftest import REPRO_MAP, SAMPLES


HEAD = ["M5 ; gcodemag: start, coil off before the first extrusion", "G21", "G90", "M83", "G1 Z2 F600",
        "G1 X97.232 Y88.412 F1200"]


def test_a_dropped_crossing_fails_check_at_that_line(tmp_path, monkeypatch):
    real = gcodemag.split.line_pieces
    dropped = {}

    def drop_one(pmap, p0, p1):
        dom, pieces = real(pmap, p0, p1)
        if not dropped and pieces:
            # the crossing whose loss costs most: the move keeps its first piece's domain throughout
            def lost(r):
                return (1.0 - (pieces[r][0][1] - pieces[r][0][0])) * float(np.linalg.norm(p1[r] - p0[r]))
            r = max(pieces, key=lost)
            dom = dom.copy()
            dom[r] = pieces[r][0][2]
            pieces = {k: v for k, v in pieces.items() if k != r}
            dropped["end"] = p1[r].copy()
        return dom, pieces

    monkeypatch.setattr(gcodemag.split, "line_pieces", drop_one)
    monkeypatch.setattr(PROCESS_MODULE, "line_pieces", drop_one)  # its own binding
    out = tmp_path / "bar.mag.gcode"
    bar_map = SAMPLES / "bar-snns.toml"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), str(bar_map), output=str(out), jobs=1)
    assert dropped, "the splitter was never asked for a crossing"
    monkeypatch.undo()

    report = check(str(out), str(bar_map), min_fidelity=0.99999)
    assert not report.ok
    assert [lim for lim in report.limits if not lim.ok][0].name == "min_fidelity_r"
    worst = report.summary["worst_moves"][0]
    line = out.read_text().splitlines()[worst["line"] - 1]
    xy = [float(v) for v in re.findall(r"[XY](-?[\d.]+)", line)]
    assert np.allclose(xy, dropped["end"][:2], atol=1e-3), line
    assert f"line {worst['line']}:" in report.text()


def _write(tmp_path, name, lines):
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n")
    return path


def test_the_face_move_of_issue_10_fails_and_its_fix_passes(tmp_path):
    """Today's splitter leaves the top-face move whole and prints it S (the output written out by
    hand, as it was); the same move split at x = 95 passes."""
    pmap = tmp_path / "bar.toml"
    pmap.write_text(REPRO_MAP)
    wrong = _write(tmp_path, "wrong.gcode", HEAD + [
        'M4 S255 ; gcodemag: S, region "bar", stripe 4/4',
        "G1 X94.057 Y91.588 E1",
        "M5 ; gcodemag: after the last extrusion"])
    right = _write(tmp_path, "right.gcode", HEAD + [
        'M4 S255 ; gcodemag: S, region "bar", stripe 4/4',
        "G1 X95 Y90.645 E0.703",
        'M3 S255 ; gcodemag: N, region "bar", stripe 3/4',
        "G1 X94.057 Y91.588 E0.297",
        "M5 ; gcodemag: after the last extrusion"])
    bad = check(str(wrong), str(pmap), min_fidelity=0.99999)
    assert not bad.ok
    assert bad.summary["fidelity_r"] < 0.8
    assert [w["line"] for w in bad.summary["worst_moves"]] == [8]
    assert "line 8:" in bad.text()
    good = check(str(right), str(pmap), min_fidelity=0.99999)
    assert good.summary["fidelity_r"] >= 0.99999
    assert good.ok, good.text()
