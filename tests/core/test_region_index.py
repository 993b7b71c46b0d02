"""The region index against brute force: on random maps of many overlapping regions (boxes,
cylinders, polygon prisms, half-spaces, stripes), the indexed ``domain_ids``, ``regions_near``,
``line_pieces`` and ``arc_pieces`` agree with walking every region for every point (later wins), on
shared boundaries too: coordinates are drawn on a 0.5 mm lattice so points and moves lie on faces,
stripe edges and cylinder walls."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import gcodemag
from gcodemag.gcode.moves import MOVE_DTYPE
from gcodemag.polemap.shapes import TOL_MM
from gcodemag.split import arc_pieces, line_pieces

POLS = ["N", "S", "off"]


def lattice(data, lo, hi):
    """A coordinate on the 0.5 mm lattice, so shapes share faces and points lie on them."""
    return data.draw(st.integers(2 * lo, 2 * hi)) / 2.0


def region_text(data, k: int) -> str:
    kind = data.draw(st.sampled_from(["box", "box", "box", "cylinder", "tilted", "polygon",
                                      "halfspace", "everywhere"]))
    x, y, z = lattice(data, 0, 16), lattice(data, 0, 16), lattice(data, 0, 3)
    w, h, t = lattice(data, 1, 6), lattice(data, 1, 6), lattice(data, 1, 3)
    if kind == "box":
        shape = f"box = {{ min = [{x}, {y}, {z}], max = [{x + w}, {y + h}, {z + t}] }}"
    elif kind == "cylinder":
        shape = f"cylinder = {{ base = [{x}, {y}, {z}], axis = [0, 0, 1], radius = {w / 2}, length = {t} }}"
    elif kind == "tilted":
        shape = f"cylinder = {{ base = [{x}, {y}, {z}], axis = [1, 1, 0.5], radius = {w / 2}, length = {h} }}"
    elif kind == "polygon":
        shape = (f"polygon = {{ points = [[{x}, {y}], [{x + w}, {y}], [{x}, {y + h}]], "
                 f"z = [{z}, {z + t}] }}")
    elif kind == "halfspace":
        normal = data.draw(st.sampled_from(["[1, 0, 0]", "[0, -1, 0]", "[1, 1, 0]", "[0, 0, 1]"]))
        shape = f"halfspace = {{ point = [{x}, {y}, {z}], normal = {normal} }}"
    else:
        shape = "everywhere = true"
    if data.draw(st.booleans()):
        axis = data.draw(st.sampled_from(['"x"', '"y"', '"z"', "[1, 1, 0]"]))
        a = lattice(data, 0, 10)
        pattern = "".join(data.draw(st.lists(st.sampled_from("NS-"), min_size=2, max_size=6)))
        spec = f'stripes = {{ axis = {axis}, from = {a}, to = {a + len(pattern)}, pattern = "{pattern}" }}'
    else:
        spec = f'polarity = "{data.draw(st.sampled_from(POLS))}"'
    return f'[[region]]\nname = "r{k}"\n{shape}\n{spec}\n'


def random_map(data, n_min=8, n_max=40):
    n = data.draw(st.integers(n_min, n_max))
    text = "version = 1\n" + "".join(region_text(data, k) for k in range(n))
    return gcodemag.parse_pole_map(text)


def walk_domain_ids(pmap, pts):
    """Every region for every point, the later winning: the reference."""
    out = np.zeros(len(pts), dtype=np.int64)
    for r, first in zip(pmap.regions, pmap._first_id):
        inside = r.shape.contains(pts)
        if r.stripes is None:
            out[inside] = first
        else:
            idx = r.stripes.index(r.stripes.coordinate(pts))
            hit = inside & (idx >= 0)
            out[hit] = first + idx[hit]
    return out


def lattice_points(rng, n):
    pts = np.column_stack([rng.uniform(-2, 24, n), rng.uniform(-2, 24, n), rng.uniform(-1, 7, n)])
    on = rng.random((n, 3)) < 0.6       # most coordinates on the lattice: faces, edges, corners
    pts[on] = np.round(pts[on] * 2) / 2
    return pts


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.data())
def test_domain_ids_match_walking_every_region(data):
    pmap = random_map(data)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    pts = lattice_points(rng, 4000)
    assert np.array_equal(pmap.domain_ids(pts), walk_domain_ids(pmap, pts))


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.data())
def test_regions_near_lists_every_region_holding_a_point_of_the_box(data):
    pmap = random_map(data)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    lo = lattice_points(rng, 60)
    hi = lo + np.round(rng.uniform(0, 4, (60, 3)) * 2) / 2
    rows, regs = pmap.regions_near(lo, hi)
    listed = set(zip(rows.tolist(), regs.tolist()))
    # Points of each box (its corners, faces and inside): any region holding one must be listed.
    for q in range(len(lo)):
        u = np.round(rng.random((200, 3)) * 4) / 4
        pts = lo[q] + u * (hi[q] - lo[q])
        for k, r in enumerate(pmap.regions):
            if r.shape.contains(pts).any():
                assert (q, k) in listed, (q, k)
    assert np.all(np.diff(rows) >= 0)


def reference_pieces(pmap, a, b):
    """Pieces of one straight move from every plane and every curved boundary of the map, the
    domain of each interval by walking every region."""
    d = b - a
    tol = TOL_MM / max(float(np.linalg.norm(d)), 1e-12)
    normals, offsets = pmap.planes
    ts = []
    if len(offsets):
        den = normals @ d
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (offsets - normals @ a) / den
        ts += t[(den != 0) & (t > tol) & (t < 1 - tol)].tolist()
    for r in pmap.regions:
        for _, tc in r.shape.segment_crossings(a[None], b[None]):
            ts += [x for x in tc.tolist() if tol < x < 1 - tol]
    bounds = [0.0]
    for t in sorted(ts):
        if t - bounds[-1] > tol:
            bounds.append(t)
    if 1.0 - bounds[-1] <= tol and len(bounds) > 1:
        bounds.pop()
    bounds.append(1.0)
    mids = np.array([(t0 + t1) / 2 for t0, t1 in zip(bounds[:-1], bounds[1:])])
    ids = walk_domain_ids(pmap, a + mids[:, None] * d).tolist()
    pieces = []
    for j, dom in enumerate(ids):
        if pieces and pieces[-1][2] == dom:
            pieces[-1] = (pieces[-1][0], bounds[j + 1], dom)
        else:
            pieces.append((bounds[j], bounds[j + 1], dom))
    return pieces, tol


def lattice_moves(rng, n):
    p0 = lattice_points(rng, n)
    step = np.round(rng.uniform(-6, 6, (n, 3)) * 2) / 2
    flat = rng.random(n) < 0.7                 # mostly layer moves, many lying in a face
    step[flat, 2] = 0.0
    along = rng.random(n) < 0.3                # some along one axis (in faces, along edges)
    step[along, rng.integers(0, 2)] = 0.0
    p1 = p0 + step
    keep = np.linalg.norm(p1 - p0, axis=1) > 0.01
    return p0[keep], p1[keep]


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.data())
def test_line_pieces_match_every_plane_and_every_region(data):
    pmap = random_map(data)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    p0, p1 = lattice_moves(rng, 300)
    # Chains of moves (each starting where the last ended) exercise the inherited middle domains.
    p0[1::2] = p1[::2][:len(p0[1::2])]
    dom, splits = line_pieces(pmap, p0, p1)
    for r in range(len(p0)):
        want, tol = reference_pieces(pmap, p0[r], p1[r])
        got = splits.get(r, [(0.0, 1.0, int(dom[r]))])
        assert [g[2] for g in got] == [w[2] for w in want], r
        for (g0, g1, _), (w0, w1, _) in zip(got, want):
            assert abs(g0 - w0) <= tol and abs(g1 - w1) <= tol, r


def arc_rows(rng, n):
    rows = np.zeros(n, dtype=MOVE_DTYPE)
    cx, cy = np.round(rng.uniform(0, 20, n) * 2) / 2, np.round(rng.uniform(0, 20, n) * 2) / 2
    r = np.round(rng.uniform(0.5, 6, n) * 2) / 2
    a0 = rng.uniform(0, 2 * math.pi, n)
    sweep = rng.uniform(0.2, 5.5, n)
    z0 = np.round(rng.uniform(0, 6, n) * 2) / 2
    rows["x0"], rows["y0"], rows["z0"] = cx + r * np.cos(a0), cy + r * np.sin(a0), z0
    rows["x1"], rows["y1"] = cx + r * np.cos(a0 + sweep), cy + r * np.sin(a0 + sweep)
    rows["z1"] = np.where(rng.random(n) < 0.2, z0 + 0.5, z0)
    rows["cx"], rows["cy"] = cx, cy
    rows["arc"] = 3
    return rows


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.data())
def test_arc_pieces_hold_one_domain_each(data):
    """Arcs have no simple dense reference; instead every piece holds one domain: points sampled
    inside each piece (away from its ends by the splitter's tolerance) all take the piece's domain
    by walking every region, and neighbouring pieces differ."""
    from gcodemag.gcode.arcs import arc_geometries
    from gcodemag.split import _arc_points
    pmap = random_map(data, 8, 25)
    rng = np.random.default_rng(data.draw(st.integers(0, 2**31)))
    rows = arc_rows(rng, 40)
    dom, splits = arc_pieces(pmap, rows)
    for j in range(len(rows)):
        geo = arc_geometries(rows[j:j + 1])[0]
        pieces = splits.get(j, [(0.0, 1.0, int(dom[j]))])
        tol = 2 * TOL_MM / max(geo[3], 1e-12)
        for (t0, t1, d), nxt in zip(pieces, pieces[1:] + [None]):
            assert nxt is None or nxt[2] != d
            if t1 - t0 <= 2 * tol:
                continue
            t = np.linspace(t0 + tol, t1 - tol, 64)
            pts = _arc_points(np.repeat(rows[j:j + 1], len(t)), np.repeat(geo[None], len(t), axis=0), t)
            ids = walk_domain_ids(pmap, pts)
            assert np.all(ids == d), (j, t0, t1, d, np.unique(ids))
