"""The bulk arc paths give what the one-arc-at-a-time code gives: geometry and written pieces."""

import math

import numpy as np

from gcodemag.gcode.arcs import arc_geometries, arc_geometry
from gcodemag.gcode.arcwriter import batch_arc_piece_texts
from gcodemag.gcode.reader import GcodeReader
from gcodemag.gcode.writer import piece_texts


def random_arcs(rng, n, *, rel_e):
    """A file of n I/J arcs from random starts (end points rounded, as slicers write them)."""
    out = ["G21", "G90", "M83" if rel_e else "M82", "G1 X0 Y0 Z0.2 F3000"]
    x = y = e = 0.0
    for k in range(n):
        cx, cy = x + rng.uniform(-30, 30), y + rng.uniform(-30, 30)
        r = math.hypot(x - cx, y - cy)
        a = math.atan2(y - cy, x - cx) + rng.uniform(-6.2, 6.2)
        dec = int(rng.integers(2, 6))
        nx, ny = round(cx + r * math.cos(a), dec), round(cy + r * math.sin(a), dec)
        de = rng.uniform(0.01, 3)
        e = de if rel_e else e + de
        words = [f"G{rng.choice([2, 3])}", f"X{nx:.{dec}f}", f"Y{ny:.{dec}f}", f"I{cx - x:.3f}",
                 f"J{cy - y:.3f}", f"E{e:.5f}"]
        if k % 7 == 3:
            words.insert(3, f"Z{0.2 + 0.01 * k:.2f}")
        if k % 5 == 1:
            words.append(f"F{rng.integers(600, 6000)}")
        out.append(" ".join(words))
        x, y = nx, ny
    return [line + "\n" for line in out]


def test_arc_geometries_are_arc_geometry_row_by_row():
    rng = np.random.default_rng(3)
    moves = GcodeReader().read_chunk(random_arcs(rng, 2000, rel_e=True)).moves
    moves = moves[moves["arc"] != 0]
    moves["turns"][::9] = 2
    moves["x1"][::13], moves["y1"][::13] = moves["x0"][::13], moves["y0"][::13]  # full circles
    want = []
    for row in moves:
        r, a0, sweep = arc_geometry(row["x0"], row["y0"], row["x1"], row["y1"], row["cx"], row["cy"],
                                    row["arc"] == 2, int(row["turns"]))
        want.append((r, a0, sweep, math.hypot(abs(sweep) * r, row["z1"] - row["z0"])))
    assert np.array_equal(arc_geometries(moves), np.array(want))


def test_bulk_arc_pieces_are_the_general_writers_text():
    rng = np.random.default_rng(15)
    for rel_e in (True, False):
        lines = random_arcs(rng, 600, rel_e=rel_e)
        recs = GcodeReader().read_chunk(lines).moves
        recs = recs[recs["arc"] != 0]
        keys = np.arange(len(recs))
        splits = {}
        for j in keys.tolist():
            ts = np.sort(rng.uniform(0, 1, int(rng.integers(1, 6)))).tolist()
            bounds = [0.0, *ts, 1.0]
            splits[j] = [(a, b, k % 2) for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:]))]
        got = batch_arc_piece_texts(lines, splits, keys, recs, "\n")
        assert len(got) > 0.9 * len(splits)
        for j, texts in got.items():
            want, _ = piece_texts(lines[recs[j]["idx"]], recs[j], splits[j], offset=(0.0, 0.0, 0.0),
                                  default_end="\n")
            assert texts == want, j
