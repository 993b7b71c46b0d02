"""The splitter at every degenerate configuration, against a dense point-sampling oracle.

Random maps (boxes, half-spaces, Z and tilted cylinders, polygon prisms, meshes (a cube, an
octahedron; straight moves only: arcs against meshes are sampled), everywhere; polarities or
stripes along axis or tilted directions; overlapping, later wins) and random moves snapped onto the
map: lying in a boundary plane, starting or ending on one, along an edge (two planes), through a
vertex (three planes), tangent to or along a cylinder wall; straight moves in chains (so the
splitter's inherited domains are exercised) and arcs (flat on a plane, tangent to a plane, through a
vertex, on or tangent to a cylinder wall, helices, extra turns).

The oracle uses only ``PoleMap.domain_ids``: it samples every move every 1e-3 mm plus its end
points. Every piece's samples must have the piece's domain, except runs no longer than twice the
splitter's ``TOL_MM`` (pieces shorter than that are not made); neighbouring pieces differ.

CI runs 200 examples per property test (about 8 s for the file). The hand run at 2,000 examples
(derandomized, so it is the same run every time; about a minute):

    SPLIT_EXAMPLES=2000 python -m pytest -q tests/core/test_split_degenerate.py --hypothesis-show-statistics
"""

from __future__ import annotations

import math
import os
import pathlib
import tempfile

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gcodemag
from gcodemag.gcode.arcs import arc_geometry, arc_point
from gcodemag.gcode.moves import MOVE_DTYPE
from gcodemag.polemap.shapes import TOL_MM
from gcodemag.split import arc_pieces, line_pieces

EXAMPLES = int(os.environ.get("SPLIT_EXAMPLES", "200"))
STEP_MM = 1e-3
GRID_MM = 0.25
NORMALS = [(1, 0, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1), (1, 1, 0), (1, 0, 1), (1, -2, 0), (1, 1, 1)]
AXES = ['"x"', '"y"', '"z"', "[1, 1, 0]", "[1, 0, 2]"]
SETTINGS = settings(max_examples=EXAMPLES, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def grid(data, lo=0, hi=40) -> float:
    return data.draw(st.integers(lo, hi)) * GRID_MM


def vec(data, lo=0, hi=40) -> list[float]:
    return [grid(data, lo, hi) for _ in range(3)]


def fmt(v) -> str:
    return "[" + ", ".join(repr(float(x)) for x in v) + "]"


MESH_DIR = pathlib.Path(tempfile.mkdtemp(prefix="gcodemag-split-meshes-"))


def mesh_file(kind: str, c: list[float], a: float) -> str:
    """A closed STL around grid point c: a cube of half-size a (faces in axis planes) or an
    octahedron of radius a (tilted faces, vertices on the grid). Written once per shape."""
    name = f"{kind}-{'_'.join(map(repr, c))}-{a!r}.stl"
    path = MESH_DIR / name
    if not path.exists():
        if kind == "cube":
            mesh = trimesh.creation.box(extents=[2 * a] * 3)
        else:
            v = np.array([[a, 0, 0], [-a, 0, 0], [0, a, 0], [0, -a, 0], [0, 0, a], [0, 0, -a]])
            f = [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5],
                 [0, 3, 5]]
            mesh = trimesh.Trimesh(v, f)
        mesh.apply_translation(c)
        mesh.export(path)
    return name


def shape_toml(data, kind=None) -> str:
    kind = kind or data.draw(st.sampled_from(["box", "box", "halfspace", "cylinder", "zcylinder",
                                              "polygon", "mesh", "everywhere"]))
    if kind == "mesh":
        name = mesh_file(data.draw(st.sampled_from(["cube", "octahedron"])), vec(data, 4, 36),
                         grid(data, 2, 16))
        return f'mesh = {{ file = "{name}" }}'

    if kind == "box":
        lo = vec(data, 0, 32)
        hi = [a + grid(data, 1, 24) for a in lo]
        return f"box = {{ min = {fmt(lo)}, max = {fmt(hi)} }}"
    if kind == "halfspace":
        return (f"halfspace = {{ point = {fmt(vec(data))}, "
                f"normal = {fmt(data.draw(st.sampled_from(NORMALS)))} }}")
    if kind in ("cylinder", "zcylinder"):
        axis = (0, 0, data.draw(st.sampled_from([1, -1]))) if kind == "zcylinder" else \
            data.draw(st.sampled_from([(1, 0, 1), (0, 1, 2), (1, 0, 0)]))
        return (f"cylinder = {{ base = {fmt(vec(data))}, axis = {fmt(axis)}, "
                f"radius = {grid(data, 2, 16)!r}, length = {grid(data, 2, 24)!r} }}")
    if kind == "polygon":
        x, y = grid(data, 0, 30), grid(data, 0, 30)
        w, h = grid(data, 2, 16), grid(data, 2, 16)
        s = max(grid(data, -8, 8), GRID_MM - w)   # keeps the ring simple
        pts = data.draw(st.sampled_from([
            [(x, y), (x + w, y), (x + w + s, y + h), (x, y + h)],       # one tilted edge
            [(x, y), (x + w, y), (x, y + h)],                           # a triangle
        ]))
        z0 = grid(data, 0, 20)
        ring = "[" + ", ".join(f"[{a!r}, {b!r}]" for a, b in pts) + "]"
        return f"polygon = {{ points = {ring}, z = [{z0!r}, {z0 + grid(data, 1, 16)!r}] }}"
    return "everywhere = true"


def polarity_toml(data) -> str:
    if data.draw(st.booleans()):
        return f'polarity = "{data.draw(st.sampled_from(["N", "S", "off"]))}"'
    a = grid(data, -4, 20)
    pattern = "".join(data.draw(st.lists(st.sampled_from("NS-"), min_size=2, max_size=4)))
    return (f'stripes = {{ axis = {data.draw(st.sampled_from(AXES))}, from = {a!r}, '
            f'to = {a + grid(data, 4, 40)!r}, pattern = "{pattern}" }}')


def random_map(data, planar: bool, meshes: bool = False):
    regions = []
    for k in range(data.draw(st.integers(1, 4))):
        while True:
            shape = shape_toml(data)
            if (not planar or "cylinder" not in shape) and (meshes or "mesh" not in shape) \
                    and not (planar and "mesh" in shape):
                break
        regions.append(f'[[region]]\nname = "r{k}"\n{shape}\n{polarity_toml(data)}\n')
    if not planar and data.draw(st.booleans()):  # a Z cylinder on top, for tangents and walls
        regions.append(f'[[region]]\nname = "wall"\n{shape_toml(data, "zcylinder")}\n'
                       f'{polarity_toml(data)}\n')
    default = data.draw(st.sampled_from(["off", "N", "S"]))
    return gcodemag.parse_pole_map(f'version = 1\ndefault = "{default}"\n' + "".join(regions),
                                   base_dir=MESH_DIR)


# -- snapping ----------------------------------------------------------------------------------------
def planes_of(pmap):
    """The map's planes, and the planes of its mesh faces (to snap moves into mesh faces)."""
    normals, offsets = pmap.planes
    out = list(zip(normals, offsets))
    for r in pmap.regions:
        if r.shape.kind == "mesh":
            n = r.shape.mesh.face_normals
            d = np.einsum("ij,ij->i", n, r.shape.mesh.triangles[:, 0])
            out += list(dict.fromkeys(zip(map(tuple, np.round(n, 12)), np.round(d, 12))))
    return [(np.asarray(n, dtype=float), float(d)) for n, d in out]


def on_plane(q, plane):
    n, d = plane
    return q + (d - n @ q) * n


def meet(planes):
    """A point on every given plane (least squares) and the direction they share (or None)."""
    n = np.array([p[0] for p in planes])
    d = np.array([p[1] for p in planes])
    if np.linalg.matrix_rank(n, tol=1e-9) < len(planes):
        return None, None
    point = np.linalg.lstsq(n, d, rcond=None)[0]
    direction = np.cross(n[0], n[1]) if len(planes) == 2 else None
    return point, direction


def z_walls(pmap):
    return [r.shape for r in pmap.regions
            if r.shape.kind == "cylinder" and abs(r.shape.axis[2]) == 1.0]


def snapped_segment(data, pmap):
    """One straight move snapped onto the map's planes, edges, vertices or cylinder walls."""
    planes = planes_of(pmap)
    q0, q1 = np.array(vec(data, -4, 44)), np.array(vec(data, -4, 44))
    how = data.draw(st.sampled_from(["in_plane", "start_on", "end_on", "edge", "vertex", "corner_start",
                                     "tangent", "along_wall", "random"]))
    if how in ("in_plane", "start_on", "end_on") and planes:
        plane = data.draw(st.sampled_from(planes))
        a = on_plane(q0, plane) if how != "end_on" else q0
        b = on_plane(q1, plane) if how != "start_on" else q1
        return a, b
    if how == "edge" and len(planes) >= 2:
        point, direction = meet(data.draw(st.lists(st.sampled_from(planes), min_size=2, max_size=2)))
        if point is not None:
            return point - grid(data, 0, 40) * direction, point + grid(data, 0, 40) * direction
    if how in ("vertex", "corner_start") and len(planes) >= 3:
        vertex, _ = meet(data.draw(st.lists(st.sampled_from(planes), min_size=3, max_size=3)))
        if vertex is not None:
            u = np.array(vec(data, -8, 8))
            if how == "corner_start":
                return vertex, vertex + u
            return vertex - u * grid(data, 1, 8), vertex + u * grid(data, 1, 8)
    walls = z_walls(pmap)
    if how in ("tangent", "along_wall") and walls:
        cyl = data.draw(st.sampled_from(walls))
        ang = math.radians(data.draw(st.sampled_from([0, 30, 45, 90, 135, 180, 270, 300])))
        e = np.array([math.cos(ang), math.sin(ang), 0.0])
        touch = cyl.base + cyl.radius * e
        touch[2] += cyl.axis[2] * min(grid(data, 0, 24), cyl.length)   # within its height
        if how == "tangent":
            t = np.array([-e[1], e[0], 0.0])
            back = grid(data, 0, 20)
            ahead = back if data.draw(st.booleans()) else grid(data, 1, 20)  # middle on the wall
            return touch - t * back, touch + t * ahead
        return touch, touch + np.array([0.0, 0.0, grid(data, -40, 40)])
    return q0, q1


def chain(data, pmap):
    """Consecutive moves; about half continue from the previous end (inheritance in the splitter)."""
    p0, p1 = [], []
    for _ in range(data.draw(st.integers(1, 10))):
        a, b = snapped_segment(data, pmap)
        if p1 and data.draw(st.booleans()):
            a = p1[-1]
        p0.append(np.asarray(a, dtype=float))
        p1.append(np.asarray(b, dtype=float))
    return np.array(p0), np.array(p1)


# -- the oracle --------------------------------------------------------------------------------------
def check_pieces(pmap, points_at, length_mm, pieces, what):
    """pieces [(t0, t1, dom)] covering [0, 1]; points_at(t) -> (n, 3) along the move."""
    assert pieces[0][0] == 0.0 and pieces[-1][1] == 1.0, (what, pieces)
    for (_, ta, da), (tb, _, db) in zip(pieces[:-1], pieces[1:]):
        assert ta == tb and da != db, (what, pieces)
    n = max(2, int(math.ceil(length_mm / STEP_MM)))
    t = np.linspace(0.0, 1.0, n + 1)
    seen = pmap.domain_ids(points_at(t))
    ends = np.array([p[1] for p in pieces])
    expected = np.array([p[2] for p in pieces])[np.minimum(np.searchsorted(ends, t, side="left"),
                                                           len(pieces) - 1)]
    bad = seen != expected
    bad[0] = bad[-1] = False   # a single end point has no length
    if not bad.any():
        return
    # Runs of disagreeing samples: none may be longer than the pieces the splitter leaves out.
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
    for start, stop in zip(edges[::2], edges[1::2]):
        run_mm = (t[stop - 1] - t[start]) * length_mm
        assert run_mm <= 2 * TOL_MM, (what, pieces, float(t[start]), float(t[stop - 1]),
                                      run_mm, set(seen[start:stop].tolist()))


def segment_pieces(mid, splits, r):
    return splits.get(r) or [(0.0, 1.0, int(mid[r]))]


@SETTINGS
@given(st.data(), st.sampled_from(["planar", "curved", "meshes"]))
def test_straight_moves_match_the_oracle(data, maps):
    pmap = random_map(data, maps == "planar", meshes=maps == "meshes")
    p0, p1 = chain(data, pmap)
    mid, splits = line_pieces(pmap, p0, p1)
    for r in range(len(p0)):
        a, b = p0[r], p1[r]
        check_pieces(pmap, lambda t, a=a, b=b: a[None, :] + t[:, None] * (b - a)[None, :],
                     float(np.linalg.norm(b - a)), segment_pieces(mid, splits, r),
                     ("line", r, a.tolist(), b.tolist()))


# -- arcs --------------------------------------------------------------------------------------------
def arc_row(cx, cy, r, a0_deg, sweep_deg, z0, z1, clockwise, turns):
    row = np.zeros(1, dtype=MOVE_DTYPE)[0]
    a0, a1 = math.radians(a0_deg), math.radians(a0_deg + sweep_deg)
    row["x0"], row["y0"], row["z0"] = cx + r * math.cos(a0), cy + r * math.sin(a0), z0
    row["x1"], row["y1"], row["z1"] = cx + r * math.cos(a1), cy + r * math.sin(a1), z1
    row["cx"], row["cy"] = cx, cy
    row["arc"] = 2 if clockwise else 3
    row["turns"] = turns
    return row


def snapped_arc(data, pmap):
    planes = planes_of(pmap)
    cx, cy = grid(data, 0, 40), grid(data, 0, 40)
    r = grid(data, 1, 16)
    z0 = grid(data, 0, 40)
    how = data.draw(st.sampled_from(["flat_on_plane", "tangent_plane", "through_vertex", "on_wall",
                                     "tangent_wall", "helix", "random"]))
    z_levels = [float(d * n[2]) for n, d in planes if abs(n[2]) == 1.0]
    if how == "flat_on_plane" and z_levels:
        z0 = data.draw(st.sampled_from(z_levels))
    axis_planes = [(int(np.argmax(np.abs(n))), float(d * n[np.argmax(np.abs(n))])) for n, d in planes
                   if np.max(np.abs(n)) == 1.0 and abs(n[2]) != 1.0]
    if how == "tangent_plane" and axis_planes:
        axis, c = data.draw(st.sampled_from(axis_planes))
        side = data.draw(st.sampled_from([-1.0, 1.0]))
        if axis == 0:
            cx = c + side * r
        else:
            cy = c + side * r
    if how == "through_vertex" and len(planes) >= 3:
        vertex, _ = meet(data.draw(st.lists(st.sampled_from(planes), min_size=3, max_size=3)))
        if vertex is not None and math.hypot(vertex[0] - cx, vertex[1] - cy) > 0.1:
            r = math.hypot(vertex[0] - cx, vertex[1] - cy)
            z0 = float(vertex[2])
    walls = z_walls(pmap)
    if how in ("on_wall", "tangent_wall") and walls:
        cyl = data.draw(st.sampled_from(walls))
        if how == "on_wall":
            cx, cy, r = float(cyl.base[0]), float(cyl.base[1]), float(cyl.radius)
        else:
            gap = math.hypot(cx - cyl.base[0], cy - cyl.base[1])
            inner = abs(cyl.radius - gap)
            r = data.draw(st.sampled_from([x for x in (inner, cyl.radius + gap) if x > 0.05] or [r]))
    z1 = z0 + (grid(data, -16, 16) if how in ("helix", "random") else 0.0)
    a0 = data.draw(st.sampled_from([0, 30, 45, 90, 180, 200, 270])) + grid(data, 0, 8)
    sweep = data.draw(st.sampled_from([10, 90, 180, 270, 359, 360])) + grid(data, 0, 8)
    turns = data.draw(st.integers(0, 2))
    clockwise = data.draw(st.booleans())
    return arc_row(cx, cy, r, a0, -sweep if clockwise else sweep, z0, z1, clockwise, turns)


@SETTINGS
@given(st.data(), st.booleans())
def test_arcs_match_the_oracle(data, planar):
    pmap = random_map(data, planar)
    rows = np.array([snapped_arc(data, pmap) for _ in range(data.draw(st.integers(1, 6)))],
                    dtype=MOVE_DTYPE)
    dom, splits = arc_pieces(pmap, rows)
    for j, row in enumerate(rows):
        r, a0, sweep = arc_geometry(row["x0"], row["y0"], row["x1"], row["y1"], row["cx"], row["cy"],
                                    row["arc"] == 2, int(row["turns"]))
        length = math.hypot(abs(sweep) * r, row["z1"] - row["z0"])
        check_pieces(pmap, lambda t, row=row, r=r, a0=a0, sweep=sweep: arc_point(
            row["cx"], row["cy"], r, a0, sweep, row["z0"], row["z1"], t), length,
            splits.get(j) or [(0.0, 1.0, int(dom[j]))], ("arc", j, row.tolist()))


# -- the reported case, through the public API -------------------------------------------------------
REPRO_GCODE = """G21
G90
M83
G1 Z2 F600
G1 X97.232 Y88.412 F1200
G1 X94.057 Y91.588 E1
G1 Z1.9
G1 X97.232 Y88.412
G1 X94.057 Y91.588 E1
"""
REPRO_MAP = """version = 1
[[region]]
name = "bar"
box = { min = [80, 87.5, 0], max = [100, 92.5, 2] }
stripes = { axis = "x", from = 80, to = 100, pattern = "SNNS" }
"""


def test_move_in_the_top_face_is_split_at_the_stripe(tmp_path):
    """Issue 10: at Z 2.0, the box's max z, the move crossing x = 95 was printed S along its whole
    length; it must be cut at x = 95 exactly as the same move at Z 1.9."""
    src = tmp_path / "top.gcode"
    src.write_text(REPRO_GCODE)
    pmap = tmp_path / "bed.toml"
    pmap.write_text(REPRO_MAP)
    out = tmp_path / "top.mag.gcode"
    summary = gcodemag.process(str(src), pole_map=str(pmap), output=str(out))
    lines = out.read_text().splitlines()
    firsts = [ln for ln in lines if "gcodemag-split 1/2 of: G1 X94.057 Y91.588 E1" in ln]
    assert len(firsts) == 2 and all(ln.startswith("G1 X95 Y90.645 ") for ln in firsts), lines
    top = lines.index(firsts[0])
    assert lines[top - 1].startswith("M4 S255") and "stripe 4/4" in lines[top - 1]
    assert lines[top + 1].startswith("M3 S255") and "stripe 3/4" in lines[top + 1]
    assert lines[top + 2].startswith("G1 X94.057 Y91.588 ") and "gcodemag-split 2/2" in lines[top + 2]
    assert summary.split_moves == 2


def test_helix_with_extra_turns_keeps_them_in_its_pieces(tmp_path):
    """A G2 with P3 (two extra turns, as the reader reads P) climbing through a z stripe edge: cut
    once, at the edge, and each piece keeps its own extra turn (P2), so the sweeps add up."""
    src = tmp_path / "helix.gcode"
    src.write_text("G21\nG90\nM83\nG1 X15 Y10 Z0.5 F1200\nG2 X15 Y10 Z1.5 I-5 J0 P3 E9\n")
    pmap = tmp_path / "z.toml"
    pmap.write_text('version = 1\n[[region]]\nname = "z"\neverywhere = true\n'
                    'stripes = { axis = "z", from = 0, to = 2, pattern = "NS" }\n')
    out = tmp_path / "helix.mag.gcode"
    gcodemag.process(str(src), pole_map=str(pmap), output=str(out))
    pieces = [ln for ln in out.read_text().splitlines() if "gcodemag-split" in ln]
    assert len(pieces) == 2, pieces
    words = [dict((w[0], w[1:]) for w in ln.split(";")[0].split()[1:]) for ln in pieces]
    assert [w["P"] for w in words] == ["2", "2"] and float(words[0]["Z"]) == 1.0
    total = 0.0
    x0, y0 = 15.0, 10.0
    for w in words:
        x1, y1 = float(w["X"]), float(w["Y"])
        cx, cy = x0 + float(w["I"]), y0 + float(w["J"])
        total += arc_geometry(x0, y0, x1, y1, cx, cy, True, int(w["P"]) - 1)[2]
        x0, y0 = x1, y1
    assert total == pytest.approx(-3 * 2 * math.pi, abs=1e-3)
    assert [float(w["E"]) for w in words] == pytest.approx([4.5, 4.5], abs=1e-3)


@pytest.mark.parametrize("e_mode", ["M82", "M83"])
def test_every_piece_of_a_split_move_gets_e(tmp_path, e_mode):
    """A move along a box's y = 0 face whose last piece (0.008 mm) got less than the last printed
    digit of E: it came out as a zero-E move (found by test_properties). It gets more decimals."""
    e = "E1.01562" if e_mode == "M82" else "E0.01562"
    src = tmp_path / "e.gcode"
    src.write_text(f"G21\nG90\n{e_mode}\nG92 E0\nG1 X10 Y10 Z0.3 F3000\nG1 X25.0 Y0.0 E1.00000\n"
                   f"G1 X0.0 Y0.0 {e}\n")
    pmap = tmp_path / "m.toml"
    pmap.write_text('version = 1\ndefault = "S"\n[[region]]\nname = "r0"\n'
                    'box = { min = [0.008, 0.0, 0.0], max = [1.008, 1.0, 1.0] }\npolarity = "N"\n')
    out = tmp_path / "e.mag.gcode"
    gcodemag.process(str(src), pole_map=str(pmap), output=str(out))
    pieces = [ln.split(";")[0].split() for ln in out.read_text().splitlines() if "gcodemag-split" in ln]
    assert [p[1] for p in pieces] == ["X1.008", "X0.008", "X0.0"]
    es = [float(p[3][1:]) for p in pieces]
    before = 1.0 if e_mode == "M82" else 0.0
    steps = np.diff([before, *es]) if e_mode == "M82" else np.array(es)
    assert np.all(steps > 0), es
    assert (es[-1] if e_mode == "M82" else sum(es)) == pytest.approx(float(e[1:]), abs=1e-9)
