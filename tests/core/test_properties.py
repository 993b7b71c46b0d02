"""Properties on random segments, arcs and maps (hypothesis, seeded by its database-less profile)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gcodemag
from gcodemag.gcode.header import MARK

from .oracle import points_along, walk

coord = st.floats(min_value=0.0, max_value=40.0, allow_nan=False).map(lambda v: round(v, 3))


@st.composite
def pole_maps(draw):
    regions = []
    for k in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["box", "halfspace", "cylinder", "polygon", "everywhere"]))
        if kind == "box":
            lo = [draw(coord) for _ in range(3)]
            hi = [v + draw(st.floats(0.5, 20).map(lambda v: round(v, 2))) for v in lo]
            shape = f"box = {{ min = {lo}, max = {hi} }}"
        elif kind == "halfspace":
            n = [draw(st.integers(-3, 3)) for _ in range(3)]
            if not any(n):
                n = [1, 0, 0]
            shape = f"halfspace = {{ point = {[draw(coord) for _ in range(3)]}, normal = {n} }}"
        elif kind == "cylinder":
            shape = (f"cylinder = {{ base = [{draw(coord)}, {draw(coord)}, 0], axis = [0, 0, 1], "
                     f"radius = {draw(st.floats(1, 15).map(lambda v: round(v, 2)))}, length = 5 }}")
        elif kind == "polygon":
            cx, cy = draw(coord), draw(coord)
            r = draw(st.floats(2, 10))
            pts = [[round(cx + r * math.cos(a), 3), round(cy + r * math.sin(a), 3)]
                   for a in np.linspace(0, 2 * math.pi, 6)[:-1]]
            shape = f"polygon = {{ points = {pts}, z = [0, 4] }}"
        else:
            shape = "everywhere = true"
        if draw(st.booleans()):
            pattern = "".join(draw(st.lists(st.sampled_from("NS-"), min_size=1, max_size=6)))
            axis = draw(st.sampled_from(['"x"', '"y"', '"z"', "[1, 1, 0]"]))
            a = draw(st.floats(0, 10).map(lambda v: round(v, 2)))
            pol = f'stripes = {{ axis = {axis}, from = {a}, to = {a + 30}, pattern = "{pattern}" }}'
        else:
            pol = f'polarity = "{draw(st.sampled_from(["N", "S", "off"]))}"'
        regions.append(f'[[region]]\nname = "r{k}"\n{shape}\n{pol}\n')
    default = draw(st.sampled_from(["N", "S", "off"]))
    return f'version = 1\ndefault = "{default}"\n' + "".join(regions)


@st.composite
def toolpaths(draw):
    rel_e = draw(st.booleans())
    lines = ["G21", "G90", "M83" if rel_e else "M82", "G92 E0", "G1 X10 Y10 Z0.3 F3000"]
    x, y, z, e = 10.0, 10.0, 0.3, 0.0
    for _ in range(draw(st.integers(1, 12))):
        kind = draw(st.sampled_from(["line", "line", "vase", "arc"]))
        de = round(draw(st.floats(0.01, 3.0)), 5)
        e += de
        et = f"{de:.5f}" if rel_e else f"{e:.5f}"
        if kind == "arc":
            i, j = round(draw(st.floats(-8, 8)), 3), round(draw(st.floats(-8, 8)), 3)
            if math.hypot(i, j) < 1:
                i = 2.0
            cx, cy = x + i, y + j
            r = math.hypot(i, j)
            a = math.atan2(-j, -i) + draw(st.floats(0.2, 5.5)) * draw(st.sampled_from([1, -1]))
            nx, ny = round(cx + r * math.cos(a), 3), round(cy + r * math.sin(a), 3)
            g = draw(st.sampled_from(["G2", "G3"]))
            lines.append(f"{g} X{nx} Y{ny} I{i} J{j} E{et}")
            x, y = nx, ny
        else:
            nx, ny = draw(coord), draw(coord)
            if kind == "vase":
                z = round(z + draw(st.floats(0.01, 2)), 3)
                lines.append(f"G1 X{nx} Y{ny} Z{z} E{et}")
            else:
                lines.append(f"G1 X{nx} Y{ny} E{et}")
            x, y = nx, ny
    return "\n".join(lines) + "\n"


COIL = {"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]}


def _length(start, end, arc):
    if arc is None:
        return math.dist(start, end)
    pts = points_along(start, end, arc, np.linspace(0, 1, 400))
    return sum(math.dist(a, b) for a, b in zip(pts[:-1], pts[1:]))


@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(text=toolpaths(), map_text=pole_maps())
def test_pieces_partition_moves(tmp_path, text, map_text):
    src = tmp_path / "in.gcode"
    src.write_text(text)
    pmap = gcodemag.parse_pole_map(map_text, source="m.toml")
    out = tmp_path / "out.gcode"
    # a random map may miss the toolpath; this test is about the pieces, not that refusal
    gcodemag.process(str(src), pmap, output=str(out), allow_unmagnetised=True)
    res = out.read_text()
    pin = list(walk(text, COIL))
    pout = list(walk(res, COIL))
    # joined end to end: consecutive pieces share end points and reach every original end point
    ends_out = [p[1] for p in pout]
    for a, b in zip(pout[:-1], pout[1:]):
        assert math.dist(a[1], b[0]) < 1e-9
    for p in pin:
        assert min(math.dist(p[1], q) for q in ends_out) < 1.5e-3
    # E and length preserved to print precision
    assert sum(p[2] for p in pout) == np_approx(sum(p[2] for p in pin), 1e-3 * len(pout))
    assert sum(_length(p[0], p[1], p[4]) for p in pout) == np_approx(
        sum(_length(p[0], p[1], p[4]) for p in pin), 2e-3 * len(pout))
    # every piece lies in one polarity domain, the one the coil is set to (away from its ends)
    for start, end, de, state, arc, no in pout:
        if _length(start, end, arc) < 0.01:
            continue
        pts = np.array(points_along(start, end, arc, np.linspace(0.05, 0.95, 7)))
        ids = pmap.domain_ids(pts)
        # pieces are cut where the polarity changes (same-polarity domains are not split apart)
        if arc is None:
            assert len(set(pmap.polarity_of[ids].tolist())) == 1, (start, end)
        assert pmap.polarity_of[ids[3]] == state
    # stable under --reprocess
    again = tmp_path / "again.gcode"
    gcodemag.process(str(out), pmap, output=str(again), reprocess=True, allow_unmagnetised=True)
    assert again.read_text() == res
    assert res.count(MARK) >= 2


def np_approx(v, tol):
    import pytest
    return pytest.approx(v, abs=tol + 1e-6)
