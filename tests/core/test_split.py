"""The splitter's shortcuts give exactly the answer of a point-by-point lookup."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import gcodemag
from gcodemag.split import line_pieces

from .test_region_index import walk_domain_ids

CHECKER = "version = 1\n" + "".join(
    f'[[region]]\nname = "c{i}{j}"\nbox = {{ min = [{4 * i}, {4 * j}, 0], max = [{4 * i + 4}, '
    f'{4 * j + 4}, 10] }}\npolarity = "{"NS"[(i + j) % 2]}"\n' for i in range(5) for j in range(5)
) + ('[[region]]\nname = "band"\nhalfspace = { point = [0, 0, 3], normal = [0, 1, 1] }\n'
     'stripes = { axis = "z", from = 1, to = 4, pattern = "N-S" }\n')


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from([0.0, 2.0, 4.0, 5.5, 8.0, 12.0, 13.3, 20.0]),
                          st.sampled_from([0.0, 1.0, 4.0, 6.0, 8.0, 19.9]),
                          st.sampled_from([0.2, 1.0, 2.0, 3.0, 4.0])), min_size=2, max_size=40),
       st.lists(st.booleans(), min_size=40, max_size=40))
def test_inherited_domains_match_lookup(points, jumps):
    """Vertices on grid planes, chains and travels: every unsplit move's domain is its middle's."""
    pmap = gcodemag.parse_pole_map(CHECKER)
    assert pmap.planar
    pts = np.array(points, dtype=float)
    p0, p1 = pts[:-1].copy(), pts[1:].copy()
    for k in range(1, len(p0)):
        if jumps[k]:  # a travel in between: the next move starts elsewhere
            p0[k] = p0[k] + np.array([0.37, 0.11, 0.0])
    mid, splits = line_pieces(pmap, p0, p1)
    expected = pmap.domain_ids((p0 + p1) * 0.5)
    for r in range(len(p0)):
        if r not in splits:
            assert mid[r] == expected[r], r
        else:
            for t0, t1, dom in splits[r]:
                tm = (t0 + t1) / 2
                assert pmap.domain_ids((p0[r] + tm * (p1[r] - p0[r]))[None])[0] == dom


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.integers(0, 9), st.integers(0, 9), st.integers(1, 4), st.integers(1, 4),
                          st.sampled_from(["N", "S", "off", "stripes"])), min_size=8, max_size=20),
       st.booleans())
def test_box_index_matches_region_walk(boxes, with_cylinder):
    """Maps of many (overlapping) boxes use a grid index; it must agree with walking every region,
    on the boxes' faces too."""
    regions = []
    for k, (x, y, w, h, pol) in enumerate(boxes):
        shape = f"box = {{ min = [{2 * x}, {2 * y}, 0], max = [{2 * x + 2 * w}, {2 * y + 2 * h}, 4] }}"
        spec = ('stripes = { axis = "x", from = 0, to = 20, pattern = "NS-N" }' if pol == "stripes"
                else f'polarity = "{pol}"')
        regions.append(f'[[region]]\nname = "b{k}"\n{shape}\n{spec}\n')
    if with_cylinder:
        regions.insert(3, '[[region]]\nname = "cyl"\ncylinder = { base = [10, 10, 0], '
                          'axis = [0, 0, 1], radius = 5, length = 3 }\npolarity = "S"\n')
    pmap = gcodemag.parse_pole_map("version = 1\n" + "".join(regions))
    rng = np.random.default_rng(len(boxes))
    pts = np.column_stack([rng.uniform(-2, 30, 3000), rng.uniform(-2, 30, 3000), rng.uniform(-1, 5, 3000)])
    pts[:1000, :2] = np.round(pts[:1000, :2] / 2) * 2  # on faces
    pts[1000:1300, 2] = 4.0
    assert np.array_equal(pmap.domain_ids(pts), walk_domain_ids(pmap, pts))
