"""Mesh regions end to end: real STL files through ``gcodemag process`` on a real sample, every
printed piece checked against a point-sampling oracle that knows the same solids analytically
(a box, a convex polytope by its face planes, a sphere's inner and outer radii), never through the
mesh code under test. The 300k-face case also runs in a child process that reports its peak memory.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import trimesh

import gcodemag
from gcodemag.polemap import load_pole_map
from gcodemag.polemap.model import PoleMap, Region
from gcodemag.polemap.shapes import Shape

from .oracle import SAMPLES, walk

BAR = SAMPLES / "prusaslicer_bar.gcode"
COIL = {"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]}   # the default profile's lines
STEP_MM = 0.005
#: Output coordinates have 3 decimals: a cut may move by up to 0.0007 mm; pieces shorter than the
#: splitter's TOL_MM (0.0005 mm) are not made. A disagreement longer than this is a defect.
SLACK_MM = 0.002
CENTRE = np.array([10.0, 2.5, 1.0])     # the bar's middle, part frame (0..20, 0..5, 0..2)
MAP = """version = 1
frame = "part"
extent = {{ min = [0, 0, 0], max = [20, 5, 2] }}
[[region]]
name = "bar"
{bar}
stripes = {{ axis = "x", from = 0.0, to = 20.0, pattern = "SNNS" }}
{ball}"""
BALL = '[[region]]\nname = "ball"\nmesh = {{ file = "{file}" }}\npolarity = "N"\n'


def write_map(tmp_path, bar_shape: str, ball_file: str | None):
    path = tmp_path / "map.toml"
    path.write_text(MAP.format(bar=bar_shape, ball=BALL.format(file=ball_file) if ball_file else ""))
    return path


def sphere(tmp_path, subdivisions: int, name: str):
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=4.0)
    mesh.apply_translation(CENTRE)
    mesh.export(tmp_path / name)
    return mesh


class _Convex(Shape):
    """Oracle solid: a convex polytope by its face planes (closed, 1e-9 mm slack as the shapes).

    Only points in the shell between the faces' inner radius and the vertices' outer radius (about
    the centroid) need the planes: nearer is inside every face plane, and farther than the outer
    radius grown by the slack is outside one. That shell is thin for a sphere's mesh."""

    SLACK_MM = 1e-9

    def __init__(self, mesh, offset):
        self.n = mesh.face_normals
        self.d = np.einsum("ij,ij->i", self.n, mesh.triangles[:, 0]) + self.n @ offset
        self.c = mesh.vertices.mean(axis=0) + offset
        r_in = float(np.min(self.d - self.n @ self.c))   # > 0: the centroid is inside
        r_out = float(np.max(np.linalg.norm(mesh.vertices + offset - self.c, axis=1)))
        # {n.x <= d + slack} is the polytope scaled about c by at most 1 + slack / r_in
        self.r_in = r_in * (1 - 1e-12)
        self.r_out = r_out * (1 + self.SLACK_MM / r_in) * (1 + 1e-12)

    def contains(self, pts):
        r = np.linalg.norm(pts - self.c, axis=1)
        out = r <= self.r_in
        shell = np.flatnonzero(~out & (r <= self.r_out))
        for a in range(0, len(shell), 2000):
            k = shell[a:a + 2000]
            out[k] = np.max(pts[k] @ self.n.T - self.d, axis=1) <= self.SLACK_MM
        return out


def oracle_map(pmap: PoleMap, solids: dict) -> PoleMap:
    """The placed map with each mesh region's shape replaced by its analytic twin."""
    regions = [Region(r.name, r.index, solids.get(r.name, r.shape), r.polarity, r.stripes)
               for r in pmap.regions]
    return PoleMap(regions, pmap.default, pmap.frame, pmap.extent, pmap.source, pmap.offset_mm)


def disagreements(out_text: str, polarity_at) -> list[tuple]:
    """Every printed straight piece sampled every STEP_MM; runs of samples whose target polarity
    differs from the coil state, longer than SLACK_MM. polarity_at: (n, 3) -> (n,) str or None
    (None: the oracle cannot tell there)."""
    bad = []
    for start, end, _, state, arc, no in walk(out_text, COIL):
        assert arc is None  # the bar sample has no arcs
        a, b = np.array(start), np.array(end)
        length = float(np.linalg.norm(b - a))
        t = np.linspace(0.0, 1.0, max(2, math.ceil(length / STEP_MM)) + 1)[1:-1]
        target = polarity_at(a + t[:, None] * (b - a))
        wrong = np.array([p is not None and p != state for p in target])
        if not wrong.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], wrong.astype(np.int8), [0]])))
        for s, e in zip(edges[::2], edges[1::2]):
            run_mm = (t[e - 1] - t[s]) * length
            if run_mm > SLACK_MM:
                bad.append((no, state, set(target[s:e].tolist()), run_mm))
    return bad


def run(tmp_path, map_path):
    out = tmp_path / "out.gcode"
    summary = gcodemag.process(str(BAR), pole_map=str(map_path), output=str(out))
    placed = load_pole_map(map_path).translated(np.array(summary.frame_offset_mm))
    return out.read_text(), placed, summary


def test_closed_box_mesh_equals_the_box(tmp_path):
    """The bar as a closed box STL: every perimeter lies in a side face and the top layer in the
    top face, the degenerate cases of a mesh; the result is the box region's, byte for byte."""
    box = trimesh.creation.box(extents=[20, 5, 2])
    box.apply_translation(CENTRE)
    box.export(tmp_path / "bar.stl")
    text, placed, summary = run(tmp_path, write_map(tmp_path, 'mesh = { file = "bar.stl" }', None))
    analytic = load_pole_map(write_map(tmp_path, "box = { min = [0, 0, 0], max = [20, 5, 2] }",
                                                None))
    truth = analytic.translated(np.array(summary.frame_offset_mm))
    assert disagreements(text, truth.polarity_at) == []
    assert summary.split_moves > 0
    box_out = tmp_path / "box.gcode"
    gcodemag.process(str(BAR), pole_map=str(tmp_path / "map.toml"), output=str(box_out))
    assert box_out.read_text() == text
    _check_passes(tmp_path, tmp_path / "map.toml")


def _check_passes(tmp_path, map_path):
    """check, with its own placement (mesh distance bounds), agrees with process on a mesh map."""
    from gcodemag.sim import check
    out = tmp_path / "checked.gcode"
    gcodemag.process(str(BAR), pole_map=str(map_path), output=str(out))
    s = check(str(out), str(map_path), min_fidelity=0.99999).summary
    assert s["fidelity_r"] >= 0.99999, (s["fidelity_r"], s["worst_moves"][:3])


def test_sphere_mesh_over_stripes(tmp_path):
    mesh = sphere(tmp_path, 3, "ball.stl")
    text, placed, summary = run(tmp_path, write_map(
        tmp_path, "box = { min = [0, 0, 0], max = [20, 5, 2] }", "ball.stl"))
    truth = oracle_map(placed, {"ball": _Convex(mesh, placed.offset_mm)})
    assert summary.length_mm["N"] > 0
    assert disagreements(text, truth.polarity_at) == []
    _check_passes(tmp_path, tmp_path / "map.toml")


BIG = """
import json, resource, sys
import gcodemag
s = gcodemag.process(sys.argv[1], pole_map=sys.argv[2], output=sys.argv[3], jobs=1)
print(json.dumps({"rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "offset": list(s.frame_offset_mm)}))
"""

BIG_CHECK = """
import json, resource, sys
from gcodemag.sim import check
c = check(sys.argv[1], sys.argv[2]).summary
print(json.dumps({"rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "fidelity_r": c["fidelity_r"]}))
"""


def test_300k_face_sphere_in_bounded_memory(tmp_path):
    """327,680 faces (an icosphere subdivided 7 times) used to raise MemoryError; it must stay
    within a bound set by the mesh, not by faces x moves (measured: about 410 MB)."""
    mesh = sphere(tmp_path, 7, "big.stl")
    assert len(mesh.faces) >= 300_000
    map_path = write_map(tmp_path, "box = { min = [0, 0, 0], max = [20, 5, 2] }", "big.stl")
    out = tmp_path / "out.gcode"
    child = subprocess.run([sys.executable, "-c", BIG, str(BAR), str(map_path), str(out)],
                           capture_output=True, text=True, check=True)
    report = json.loads(child.stdout.splitlines()[-1])
    assert report["rss_mb"] < 700, report
    # check places the targets with its own distance bounds: trimesh's nearest-surface query, whose
    # r-tree and caches over 328k faces (and the mesh placed on the part, a second copy) take most
    # of this figure, measured at 2.1 GB. It grows with the faces, not with the G-code; bringing it
    # down to process's figure is open work.
    checked = subprocess.run([sys.executable, "-c", BIG_CHECK, str(out), str(map_path)],
                             capture_output=True, text=True, check=True)
    creport = json.loads(checked.stdout.splitlines()[-1])
    assert creport["fidelity_r"] >= 0.99999, creport
    assert creport["rss_mb"] < 2600, creport
    # Oracle: inside the faces' inner radius is in, beyond the vertices' radius is out; the shell
    # between (under 0.0003 mm thick) is left undecided.
    placed = load_pole_map(map_path)
    centre = CENTRE + np.array(report["offset"])
    r_in = float(np.min(np.abs(np.einsum("ij,ij->i", mesh.face_normals,
                                         mesh.triangles[:, 0] - CENTRE))))
    assert 4.0 - r_in < 3e-4
    stripes = placed.translated(np.array(report["offset"]))

    def polarity_at(pts):
        r = np.linalg.norm(pts - centre, axis=1)
        pol = stripes.regions[0].stripes
        bar = stripes.regions[0].shape.contains(pts)
        base = np.where(bar, np.array(["S", "N", "N", "S"], dtype=object)[
            np.clip(pol.index(pol.coordinate(pts)), 0, 3)], "off")
        out = np.where(r <= r_in, "N", base).astype(object)
        out[(r > r_in) & (r <= 4.0)] = None
        return out

    assert disagreements(out.read_text(), polarity_at) == []


@pytest.mark.parametrize("where", ["inside", "surface", "outside"])
def test_mesh_contains_is_closed(where, tmp_path):
    """On the surface (faces, edges, vertices) counts as inside; just off it does not."""
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    mesh.export(tmp_path / "s.stl")
    pmap = load_pole_map(write_map(tmp_path, "box = { min = [0, 0, 0], max = [1, 1, 1] }",
                                            "s.stl"))
    shape = pmap.regions[1].shape
    rng = np.random.default_rng(3)
    stored = shape.mesh                    # STL holds float32: points on the faces as read back
    tri = stored.triangles[rng.integers(0, len(stored.faces), 500)]
    w = rng.dirichlet([1, 1, 1], 500)
    w[:100] = np.eye(3)[rng.integers(0, 3, 100)]          # vertices
    w[100:200, 2] = 0.0                                     # edges
    w[100:200, :2] /= w[100:200, :2].sum(axis=1, keepdims=True)
    pts = np.einsum("ij,ijk->ik", w, tri)
    scale = {"inside": 1 - 1e-6, "surface": 1.0, "outside": 1 + 1e-6}[where]
    got = shape.contains(pts * scale)
    assert got.all() if where != "outside" else not got.any()


CLI = "import sys; from gcodemag.cli import main; sys.argv[0] = 'gcodemag'; main()"


def test_3mf_mesh_reads_or_names_the_extra(tmp_path):
    """3MF needs lxml and networkx (the "3mf" extra). With them the box region works like the
    STL one; without them the map is refused with exit 2 and the install line, no traceback."""
    import importlib.util
    have = bool(importlib.util.find_spec("networkx") and importlib.util.find_spec("lxml"))
    box = trimesh.creation.box(extents=[20, 5, 2])
    box.apply_translation(CENTRE)
    if have:
        box.export(tmp_path / "bar.3mf")
    else:  # trimesh cannot write 3MF either then; the reader fails on its import, not the bytes
        import zipfile
        with zipfile.ZipFile(tmp_path / "bar.3mf", "w") as z:
            z.writestr("3D/3dmodel.model", "")
    map_path = write_map(tmp_path, 'mesh = { file = "bar.3mf" }', None)
    child = subprocess.run([sys.executable, "-c", CLI, "process", str(BAR), "--pole-map",
                            str(map_path), "-o", str(tmp_path / "out.gcode")],
                           capture_output=True, text=True)
    if have:
        assert child.returncode == 0, child.stderr
        assert "split" in child.stdout
    else:
        assert child.returncode == 2
        assert "Traceback" not in child.stderr
        assert "pip install 'gcodemag[3mf]'" in child.stderr and "bar.3mf" in child.stderr


def test_vertical_rays_through_vertices_and_edges():
    """Membership is a vertical ray's parity: a ray through a vertex or along a shared edge must
    count that crossing once. Points straight below and above every vertex and edge midpoint of an
    octahedron and of an icosphere, against their face planes."""
    from gcodemag.polemap.shapes import MeshShape
    a = 2.0
    octa = trimesh.Trimesh([[a, 0, 0], [-a, 0, 0], [0, a, 0], [0, -a, 0], [0, 0, a], [0, 0, -a]],
                           [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5],
                            [3, 1, 5], [0, 3, 5]])
    ico = trimesh.creation.icosphere(subdivisions=2, radius=3.0)
    for mesh in (octa, ico):
        assert mesh.is_watertight
        edges = mesh.vertices[mesh.edges_unique].mean(axis=1)
        columns = np.concatenate([mesh.vertices, edges])[:, :2]
        z = np.linspace(-4.0, 4.0, 161)                 # includes the vertices' own heights
        pts = np.column_stack([np.repeat(columns, len(z), axis=0), np.tile(z, len(columns))])
        truth = _Convex(mesh, np.zeros(3)).contains(pts)
        got = MeshShape(mesh).contains(pts)
        assert np.array_equal(got, truth), np.flatnonzero(got != truth)[:10]
