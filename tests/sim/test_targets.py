"""The check's own placement (gcodemag.sim.targets) against oracles that use only point membership
(``Shape.contains`` / ``PoleMap.domain_ids``, the spec) and closed forms; nothing of the splitter."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from shapely.geometry import Polygon

from gcodemag.polemap import parse_pole_map
from gcodemag.polemap.shapes import Box, Cylinder, Everywhere, Halfspace, MeshShape, Prism
from gcodemag.sim.bounds import boundary_distance
from gcodemag.sim.targets import FLOOR_MM, TargetPlacer, coordinate_decimals, tolerance_mm

from .conftest import REPRO_MAP


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


SHAPES = {
    "box": Box(np.array([-2.0, -1.0, 0.0]), np.array([3.0, 2.0, 2.0])),
    "halfspace": Halfspace(np.array([0.5, 0.0, 1.0]), _unit([0.3, 1.0, 0.2])),
    "cylinder_z": Cylinder(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), 2.5, 2.0),
    "cylinder_tilted": Cylinder(np.array([-1.0, 0.5, 0.2]), _unit([1.0, 0.4, 0.7]), 1.2, 3.0),
    "prism_hole": Prism(Polygon([(-3, -3), (3, -3), (3, 3), (0, 1), (-3, 3)],
                                [[(-1, -2), (1, -2), (0, -1)]]), 0.0, 2.0),
    "mesh": MeshShape(trimesh.creation.icosphere(subdivisions=2, radius=2.0)),
    "everywhere": Everywhere(),
}


def _shape(name):
    if name == "mesh":
        # trimesh's point queries (MeshShape.contains itself) need rtree, which gcodemag does not
        # declare: where it is missing, mesh maps cannot be evaluated at all
        pytest.importorskip("rtree")
    return SHAPES[name]


def _points(rng, n):
    p = rng.uniform(-4, 4, (n, 3))
    p[: n // 4, 2] = rng.choice([0.0, 2.0], n // 4)  # on the z faces of box, prism and cylinder
    return p


def _in_ball(rng, p, radius, k):
    """k random points in the open ball of each radius (inf radius: a ball of 50 mm)."""
    r = np.where(np.isfinite(radius), radius, 50.0)
    d = rng.normal(size=(len(p), k, 3))
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    s = rng.uniform(0, 1, (len(p), k)) ** (1 / 3) * r[:, None] * (1 - 1e-9)
    return p[:, None, :] + d * s[..., None]


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_ball_bound_keeps_membership(name):
    """Every point closer than the bound has the membership of the centre."""
    shape = _shape(name)
    rng = np.random.default_rng(1)
    p = _points(rng, 400)
    b = boundary_distance(shape, p)
    assert (b >= 0).all()
    q = _in_ball(rng, p, b, 40)
    inside = shape.contains(q.reshape(-1, 3)).reshape(len(p), -1)
    assert (inside == shape.contains(p)[:, None]).all()
    if name != "everywhere":
        assert np.isfinite(b).any() and (b > 0.1).any()


@pytest.mark.parametrize("name", sorted(SHAPES))
def test_ray_bound_keeps_membership(name):
    """Along the ray, every point before the bound has the membership of the start."""
    shape = _shape(name)
    rng = np.random.default_rng(2)
    p = _points(rng, 400)
    u = rng.normal(size=(400, 3))
    u[:100, 2] = 0.0                       # rays in the z faces' planes
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    b = boundary_distance(shape, p, direction=u)
    ball = boundary_distance(shape, p)
    assert (b >= ball - 1e-12).all()        # a ray bound is never below the ball's
    t = np.linspace(0, 1, 400)[None, :] * np.where(np.isfinite(b), b, 50.0)[:, None] * (1 - 1e-9)
    q = p[:, None, :] + u[:, None, :] * t[..., None]
    inside = shape.contains(q.reshape(-1, 3)).reshape(len(p), -1)
    assert (inside == shape.contains(p)[:, None]).all()


def test_box_bounds_equal_closed_forms():
    box = SHAPES["box"]
    rng = np.random.default_rng(3)
    p = rng.uniform(-5, 5, (2000, 3))
    inside = box.contains(p)
    slab = np.minimum(p - box.lo, box.hi - p).min(axis=1)
    outside = np.linalg.norm(np.maximum(np.maximum(box.lo - p, p - box.hi), 0.0), axis=1)
    b = boundary_distance(box, p)
    assert np.allclose(b[inside], slab[inside])
    assert (b[~inside] <= outside[~inside] + 1e-12).all()
    # along a ray from inside: exactly where it leaves (slab method)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        t_exit = np.where(u > 0, (box.hi - p) / u, np.where(u < 0, (box.lo - p) / u, np.inf)).min(axis=1)
    assert np.allclose(boundary_distance(box, p, direction=u)[inside], t_exit[inside])


def test_cylinder_ray_bound_is_the_wall_crossing():
    cyl = SHAPES["cylinder_z"]
    p = np.array([[0.0, 0.0, 1.0], [-4.0, 0.0, 1.0], [-4.0, 3.0, 1.0]])
    u = np.array([[1.0, 0.0, 0.0]] * 3)
    b = boundary_distance(cyl, p, direction=u)
    assert b[0] == pytest.approx(2.5) and b[1] == pytest.approx(1.5) and b[2] == math.inf


def test_true_distance_is_never_exceeded_dense_boundary():
    """Against the distance to a dense sampling of the cylinder's surface (plus its spacing)."""
    cyl = SHAPES["cylinder_tilted"]
    a = cyl.axis
    e1 = _unit(np.cross(a, [0, 0, 1]))
    e2 = np.cross(a, e1)
    th = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    s = np.linspace(0, cyl.length, 100)
    wall = (cyl.base + s[:, None, None] * a + cyl.radius * (np.cos(th)[None, :, None] * e1
                                                            + np.sin(th)[None, :, None] * e2)).reshape(-1, 3)
    rr = np.sqrt(np.linspace(0, 1, 30))[:, None] * cyl.radius
    disc = (rr[..., None] * (np.cos(th)[None, :, None] * e1 + np.sin(th)[None, :, None] * e2)).reshape(-1, 3)
    surf = np.concatenate([wall, cyl.base + disc, cyl.base + cyl.length * a + disc])
    spacing = 0.1
    rng = np.random.default_rng(4)
    p = rng.uniform(-3, 4, (300, 3))
    true_upper = np.array([np.sqrt(((surf - q) ** 2).sum(axis=1)).min() for q in p])
    assert (boundary_distance(cyl, p) <= true_upper + spacing).all()


def test_hull_in_a_face_plane_does_not_stall():
    """A bead lying in the box's top face: that face is constant over it and does not bound it."""
    box = SHAPES["box"]
    p = np.array([[0.0, 0.0, 2.0]])
    # on the face: the membership changes _ON_MM beyond it (the closed set, as contains() reads it)
    assert boundary_distance(box, p)[0] == pytest.approx(0.0, abs=2e-9)
    # the whole bead inside the closed box: nothing changes over its hull
    b = boundary_distance(box, p, hull_lo=np.array([[-1.0, 0.0, 2.0]]), hull_hi=np.array([[1.0, 0.0, 2.0]]))
    assert b[0] == math.inf
    # a bead reaching past x = -2: that face bounds it, the top face still does not
    b = boundary_distance(box, p, hull_lo=np.array([[-3.0, 0.0, 2.0]]), hull_hi=np.array([[1.0, 0.0, 2.0]]))
    assert b[0] == pytest.approx(2.0)
    assert boundary_distance(box, p, direction=np.array([[1.0, 0.0, 0.0]]))[0] == pytest.approx(3.0)


# -- placement along beads --------------------------------------------------------------------------

BAR = REPRO_MAP

MIXED = """version = 1
frame = "bed"
default = "off"
[[region]]
name = "x"
everywhere = true
stripes = { axis = "x", from = 0, to = 20, pattern = "NSNSN" }
[[region]]
name = "block"
box = { min = [2, 2, 0], max = [14, 12, 2] }
stripes = { axis = "z", from = 0, to = 2, pattern = "SN" }
[[region]]
name = "tube"
cylinder = { base = [10, 10, 0.5], axis = [0, 0, 1], radius = 4, length = 1 }
polarity = "off"
[[region]]
name = "ell"
polygon = { points = [[4, 4], [9, 4], [9, 6], [6, 6], [6, 9], [4, 9]], z = [0, 1.5] }
polarity = "S"
[[region]]
name = "cut"
halfspace = { point = [0, 16, 0], normal = [0.2, 1, 0] }
polarity = "N"
"""


def test_reproducer_face_move_is_split_at_the_stripe_edge():
    pmap = parse_pole_map(BAR)
    placer = TargetPlacer(pmap)
    p0 = np.array([[97.232, 88.412, 2.0], [97.232, 88.412, 1.9]])
    p1 = np.array([[94.057, 91.588, 2.0], [94.057, 91.588, 1.9]])
    dom, pieces = placer.lines(p0, p1)
    t95 = (97.232 - 95.0) / (97.232 - 94.057)
    for r in (0, 1):
        (a0, a1, da), (b0, b1, db) = pieces[r]
        assert (a0, b1) == (0.0, 1.0) and a1 == pytest.approx(t95, abs=1e-9) == b0
        assert pmap.polarity_of[da] == "S" and pmap.polarity_of[db] == "N"


def _oracle_errors(pmap, p_of, lengths, dom, pieces, step_mm=0.01, margin_mm=2e-4):
    """Sample every bead every step_mm: the domain there must be the piece's, except within margin
    of a piece's ends. Returns the bead rows that disagree."""
    bad = []
    for r, L in enumerate(lengths):
        if L <= 0:
            continue
        s = np.arange(step_mm / 2, L, step_mm)
        got = pmap.domain_ids(p_of(r, s / L))
        plist = pieces.get(r, [(0.0, 1.0, int(dom[r]))])
        ends = np.array([q[0] for q in plist[1:]]) * L
        want = np.empty(len(s), dtype=np.int64)
        for a, b, d in plist:
            want[(s >= a * L) & (s <= b * L)] = d
        near = np.zeros(len(s), dtype=bool)
        for e in ends:
            near |= np.abs(s - e) < margin_mm
        if np.any((got != want) & ~near):
            bad.append(r)
    return bad


def _random_beads(rng, n):
    p0 = rng.uniform([-1, -1, -0.2], [21, 21, 2.2], (n, 3))
    p1 = p0 + rng.normal(0, 3, (n, 3)) * np.array([1, 1, 0.2])
    # snapped onto faces and edges: in the z planes of the block, tube and prism, on stripe edges,
    # along a polygon edge, tangent to the tube
    k = n // 8
    for j, z in enumerate((0.0, 2.0, 0.5, 1.5, 1.0)):
        p0[j * k:(j + 1) * k, 2] = p1[j * k:(j + 1) * k, 2] = z
    a = 5 * k
    p0[a:a + k, 0] = p1[a:a + k, 0] = rng.choice([4.0, 8.0, 12.0, 2.0, 14.0], k)
    b = a + k
    p0[b:b + k // 2] = np.column_stack([rng.uniform(3, 10, k // 2), np.full(k // 2, 6.0),
                                        rng.uniform(0, 1.5, k // 2)])
    p1[b:b + k // 2] = p0[b:b + k // 2] + np.array([3.0, 0.0, 0.0])
    c = b + k // 2
    p0[c:c + k // 2] = np.column_stack([np.full(k // 2, 14.0), rng.uniform(5, 9, k // 2),
                                        np.full(k // 2, 1.0)])
    p1[c:c + k // 2] = p0[c:c + k // 2] + np.array([0.0, 3.0, 0.0])
    return p0, p1


def test_lines_agree_with_dense_sampling_including_degenerate_beads():
    pmap = parse_pole_map(MIXED)
    rng = np.random.default_rng(5)
    p0, p1 = _random_beads(rng, 800)
    dom, pieces = TargetPlacer(pmap).lines(p0, p1)
    L = np.linalg.norm(p1 - p0, axis=1)
    assert len(pieces) > 200

    def p_of(r, t):
        return p0[r] + t[:, None] * (p1[r] - p0[r])

    assert _oracle_errors(pmap, p_of, L, dom, pieces) == []


def test_arcs_agree_with_dense_sampling_flat_and_helical():
    from gcodemag.gcode.arcs import arc_geometry, arc_point
    from gcodemag.gcode.moves import MOVE_DTYPE
    pmap = parse_pole_map(MIXED)
    rng = np.random.default_rng(6)
    n = 300
    recs = np.zeros(n, dtype=MOVE_DTYPE)
    c = rng.uniform(2, 18, (n, 2))
    r = rng.uniform(0.5, 5, n)
    a0 = rng.uniform(0, 2 * np.pi, n)
    a1 = a0 + rng.uniform(-5, 5, n)
    recs["cx"], recs["cy"] = c[:, 0], c[:, 1]
    recs["x0"], recs["y0"] = c[:, 0] + r * np.cos(a0), c[:, 1] + r * np.sin(a0)
    recs["x1"], recs["y1"] = c[:, 0] + r * np.cos(a1), c[:, 1] + r * np.sin(a1)
    recs["z0"] = rng.choice([0.0, 0.5, 1.0, 1.5, 2.0, 0.7], n)
    recs["z1"] = np.where(np.arange(n) % 3 == 0, recs["z0"] + 0.3, recs["z0"])   # a third helical
    recs["arc"] = np.where(a1 < a0, 2, 3)
    recs["cx"][:20], recs["cy"][:20] = 10.0, 10.0                                  # on the tube's wall
    recs["x0"][:20], recs["y0"][:20] = 14.0, 10.0
    recs["x1"][:20], recs["y1"][:20] = 10.0, 14.0
    dom, pieces = TargetPlacer(pmap).arcs(recs)
    geo = [arc_geometry(q["x0"], q["y0"], q["x1"], q["y1"], q["cx"], q["cy"], q["arc"] == 2, 0) for q in recs]
    L = np.array([math.hypot(abs(g[2]) * g[0], q["z1"] - q["z0"]) for g, q in zip(geo, recs)])
    assert len(pieces) > 50

    def p_of(k, t):
        g = geo[k]
        q = recs[k]
        return arc_point(q["cx"], q["cy"], g[0], g[1], g[2], q["z0"], q["z1"], t)

    # The first 20 lie on the tube's wall: membership there is float noise (the sampled radius is
    # 4 +- 1e-15), so they are not compared; that they are traced at all (the wall held them at
    # distance 0 before arcs about the axis were recognised) is the point.
    bad = _oracle_errors(pmap, p_of, L, dom, pieces)
    assert [r for r in bad if r >= 20] == []


def test_a_domain_just_wider_than_the_floor_is_found():
    text = BAR.replace('pattern = "SNNS"', 'pattern = "SN", widths = [19.99985, 0.00015]')
    pmap = parse_pole_map(text)
    # a bead grazing nothing, just crossing the thin last stripe at a shallow angle in the top face
    p0 = np.array([[99.0, 88.0, 2.0]])
    p1 = np.array([[101.0, 88.01, 2.0]])
    dom, pieces = TargetPlacer(pmap).lines(p0, p1)
    pols = [pmap.polarity_of[d] for _, _, d in pieces[0]]
    assert pols == ["S", "N", "off"]
    assert (pieces[0][1][1] - pieces[0][1][0]) * np.linalg.norm(p1 - p0) >= FLOOR_MM


def test_pieces_shorter_than_the_tolerance_are_not_targets():
    pmap = parse_pole_map(BAR)
    # ends 0.0004 mm past the stripe edge at x = 95
    p0 = np.array([[97.0, 90.0, 1.0]])
    p1 = np.array([[94.9996, 90.0, 1.0]])
    placer = TargetPlacer(pmap)
    dom, pieces = placer.lines(p0, p1, tol_mm=0.001)
    assert pieces == {} and pmap.polarity_of[dom[0]] == "S"
    dom, pieces = placer.lines(p0, p1, tol_mm=0.0)
    assert len(pieces[0]) == 2


def test_coordinate_decimals_and_tolerance():
    from gcodemag.gcode.moves import MOVE_DTYPE
    m = np.zeros(3, dtype=MOVE_DTYPE)
    m["x1"], m["y1"], m["z1"] = [95.123, 10.5, 3.0], [1.25, 2.0, 7.0], [0.2, 0.4, 0.6]
    assert coordinate_decimals(m) == 3
    m["x1"][0] = 95.12345
    assert coordinate_decimals(m) == 5
    assert tolerance_mm(5) == pytest.approx(1e-5) and tolerance_mm(2) == pytest.approx(1e-3)
