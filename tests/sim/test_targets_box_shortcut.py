"""The tracer's shortcut for box maps (RegionMembership.constant_over_box): beads lying wholly inside or
wholly outside every box they meet skip the bounds. It must change no answer: checked against the
full tracer (the shortcut switched off) and against dense point sampling with ``PoleMap.domain_ids``
(the spec), on random checkerboards of touching boxes with striped boxes over them, and beads snapped
onto faces, edges and corners, ending on faces, and running inside a face's on-boundary band.

More examples by hand: PLACEMENT_EXAMPLES=2000 python -m pytest -q tests/sim/test_targets_box_shortcut.py
"""

from __future__ import annotations

import os

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcodemag.polemap import parse_pole_map
from gcodemag.sim.targets import TargetPlacer

from .test_targets import _oracle_errors

SETTINGS = settings(max_examples=int(os.environ.get("PLACEMENT_EXAMPLES", "60")), deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _checkerboard(n, cell_mm, band):
    """n x n touching boxes of cell_mm (z 0..2), and, when ``band``, a striped box over the middle."""
    out = ['version = 1', 'frame = "bed"', 'default = "off"']
    for i in range(n):
        for j in range(n):
            lo = [i * cell_mm, j * cell_mm, 0]
            hi = [(i + 1) * cell_mm, (j + 1) * cell_mm, 2]
            out += ["[[region]]", f'name = "c{i}_{j}"', f"box = {{ min = {lo}, max = {hi} }}",
                    f'polarity = "{"NS"[(i + j) % 2]}"']
    if band:
        axis, lo, hi = band
        out += ["[[region]]", 'name = "band"',
                f"box = {{ min = {lo}, max = {hi} }}",
                f'stripes = {{ axis = "{axis}", from = {lo["xyz".index(axis)]}, '
                f'to = {hi["xyz".index(axis)]}, pattern = "NSSN" }}']
    return parse_pole_map("\n".join(out))


@st.composite
def board_and_beads(draw):
    n = draw(st.integers(2, 4))
    cell = draw(st.sampled_from([1.0, 2.5, 4.0]))
    extent = n * cell
    band = None
    if draw(st.booleans()):
        axis = draw(st.sampled_from("xyz"))
        lo = [0.25 * extent, 0.25 * extent, 0.5]
        hi = [0.75 * extent, 0.75 * extent, 1.5]
        band = (axis, lo, hi)
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    m = 120
    p0 = rng.uniform(-0.5, extent + 0.5, (m, 3))
    p0[:, 2] = rng.uniform(-0.2, 2.2, m)
    p1 = p0 + rng.normal(0, cell, (m, 3)) * np.array([1, 1, 0.1])
    grid = np.arange(n + 1) * cell
    k = m // 6
    # ends snapped onto cell faces (every piece of a processed file starts and ends on one)
    p0[:k, 0] = rng.choice(grid, k)
    p1[k:2 * k, 1] = rng.choice(grid, k)
    # lying in a face plane, in a z face, along an edge, through a corner
    p0[2 * k:3 * k, 0] = p1[2 * k:3 * k, 0] = rng.choice(grid, k)
    p0[3 * k:4 * k, 2] = p1[3 * k:4 * k, 2] = rng.choice([0.0, 2.0, 0.5, 1.0, 1.5], k)
    e = 4 * k
    p0[e:e + k, :2] = rng.choice(grid, (k, 2))
    p1[e:e + k, :2] = p0[e:e + k, :2] + rng.choice([-1, 1], (k, 2)) * cell * rng.uniform(0.2, 1.5, (k, 1))
    # inside a face's on-boundary band (1e-9 mm) and just outside it
    f = 5 * k
    p0[f:, 0] = p1[f:, 0] = rng.choice(grid, m - f) + rng.choice([0.5e-9, -0.5e-9, 2e-9, -2e-9], m - f)
    return _checkerboard(n, cell, band), p0, p1


@SETTINGS
@given(board_and_beads())
def test_box_shortcut_changes_no_answer(case):
    pmap, p0, p1 = case
    placer = TargetPlacer(pmap)
    dom, pieces = placer.lines(p0, p1)
    full = TargetPlacer(pmap)
    full.regions.constant_over_box = lambda pb, pr, hlo, hhi, m: np.zeros(m, dtype=bool)
    dom_full, pieces_full = full.lines(p0, p1)
    assert np.array_equal(dom, dom_full)
    assert pieces == pieces_full

    L = np.linalg.norm(p1 - p0, axis=1)

    def p_of(r, t):
        return p0[r] + t[:, None] * (p1[r] - p0[r])

    assert _oracle_errors(pmap, p_of, L, dom, pieces) == []


def test_the_shortcut_takes_most_beads_of_a_processed_layer():
    """Not a timing: the shortcut must actually apply to beads that end on the faces they meet (the
    pieces a processed file is made of), or the check pays the full tracer for every one."""
    pmap = _checkerboard(3, 10.0, None)
    x = np.array([0.0, 10.0, 20.0, 30.0])
    p0 = np.column_stack([x[:-1], np.full(3, 5.0), np.full(3, 0.2)])
    p1 = np.column_stack([x[1:], np.full(3, 5.0), np.full(3, 0.2)])
    placer = TargetPlacer(pmap)
    seen = {}
    real = placer.regions.constant_over_box

    def spy(pb, pr, hlo, hhi, m):
        seen["const"] = real(pb, pr, hlo, hhi, m)
        return seen["const"]

    placer.regions.constant_over_box = spy
    dom, pieces = placer.lines(p0, p1)
    assert seen["const"].all()
    assert pieces == {}
    assert [pmap.polarity_of[d] for d in dom] == ["N", "S", "N"]


@st.composite
def board_and_arcs(draw):
    from gcodemag.gcode.moves import MOVE_DTYPE
    n = draw(st.integers(2, 4))
    cell = draw(st.sampled_from([1.0, 2.5, 4.0]))
    extent = n * cell
    band = None
    if draw(st.booleans()):
        band = (draw(st.sampled_from("xyz")), [0.25 * extent, 0.25 * extent, 0.5],
                [0.75 * extent, 0.75 * extent, 1.5])
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    m = 80
    grid = np.arange(n + 1) * cell
    c = rng.uniform(0, extent, (m, 2))
    r = rng.uniform(0.1, cell, m)
    a0 = rng.uniform(0, 2 * np.pi, m)
    a1 = a0 + rng.uniform(-4, 4, m)
    # arcs that start on a face (the pieces of a processed file): centre placed so that the start
    # point's x lies on a grid line
    k = m // 3
    x_face = rng.choice(grid, k)
    c[:k, 0] = x_face - r[:k] * np.cos(a0[:k])
    recs = np.zeros(m, dtype=MOVE_DTYPE)
    recs["cx"], recs["cy"] = c[:, 0], c[:, 1]
    recs["x0"], recs["y0"] = c[:, 0] + r * np.cos(a0), c[:, 1] + r * np.sin(a0)
    recs["x0"][:k] = x_face
    recs["x1"], recs["y1"] = c[:, 0] + r * np.cos(a1), c[:, 1] + r * np.sin(a1)
    recs["z0"] = rng.choice([0.0, 0.5, 1.0, 1.5, 2.0, 0.7], m)
    recs["z1"] = np.where(np.arange(m) % 4 == 0, recs["z0"] + 0.3, recs["z0"])
    recs["arc"] = np.where(a1 < a0, 2, 3)
    return _checkerboard(n, cell, band), recs


@SETTINGS
@given(board_and_arcs())
def test_box_shortcut_changes_no_arc_answer(case):
    from gcodemag.gcode.arcs import arc_geometries, arc_point
    pmap, recs = case
    dom, pieces = TargetPlacer(pmap).arcs(recs)
    full = TargetPlacer(pmap)
    full.regions.constant_over_box = lambda pb, pr, hlo, hhi, m: np.zeros(m, dtype=bool)
    dom_full, pieces_full = full.arcs(recs)
    assert np.array_equal(dom, dom_full)
    assert pieces == pieces_full
    r, a0, sweep, L = arc_geometries(recs).T

    def p_of(k, t):
        q = recs[k]
        return arc_point(q["cx"], q["cy"], r[k], a0[k], sweep[k], q["z0"], q["z1"], t)

    assert _oracle_errors(pmap, p_of, L, dom, pieces) == []
