"""The simulator classifies extrusions with its own placement (gcodemag.sim.targets), chunk by chunk:
the same answers as one call over the whole file, and the domains a dense sampling of the map's
membership finds along every move."""

import numpy as np
import pytest

from gcodemag.gcode.moves import Kind
from gcodemag.polemap import load_pole_map, parse_pole_map
from gcodemag.sim.rows import SIM_DTYPE
from gcodemag.sim.placement import classify
from gcodemag.sim.targets import TargetPlacer

from .conftest import SAMPLES

CHECKER = "\n".join(['version = 1', 'frame = "bed"', 'default = "off"'] + [
    line for i in range(6) for j in range(6) for line in (
        "[[region]]", f'name = "c{i}_{j}"',
        f"box = {{ min = [{40 + 10 * i}, {40 + 10 * j}, 0], max = [{50 + 10 * i}, {50 + 10 * j}, 31] }}",
        f'polarity = "{"N" if (i + j) % 2 else "S"}"')] + [
    "[[region]]", 'name = "bands"', "box = { min = [40, 40, 10.1], max = [100, 100, 20.1] }",
    'stripes = { axis = "z", from = 10.1, to = 20.1, pattern = "NSNSNSNSNS" }']) + "\n"


OTHER = """version = 1
frame = "bed"
default = "off"
[[region]]
name = "half"
halfspace = { point = [70, 70, 5], normal = [0.3, 1, 0.2] }
polarity = "N"
[[region]]
name = "ell"
polygon = { points = [[50, 50], [90, 50], [90, 60], [60, 60], [60, 90], [50, 90]], z = [0, 12] }
stripes = { axis = "x", from = 50, to = 90, pattern = "SNS" }
"""


def _maps():
    cap = load_pole_map(SAMPLES / "capsule-nssn-snns.toml").translated([70, 70, 0])
    return [parse_pole_map(CHECKER), cap, parse_pole_map(OTHER)]


@pytest.mark.parametrize("k", [0, 1, 2])
def test_chunked_classification_is_one_placement_and_the_sampled_map(k):
    pmap = _maps()[k]
    rng = np.random.default_rng(7 + k)
    n = 20000
    p0 = rng.uniform([30, 30, 0], [110, 110, 25], (n, 3))
    p0[:2000, 0] = 50.0                       # on boundary planes
    p0[2000:3000, 2] = 11.1
    p1 = p0 + rng.normal(0.0, 3.0, p0.shape)
    p1[3000:4000] = p0[3000:4000] + rng.normal(0.0, 30.0, (1000, 3))   # long moves
    p1[4000:4500] = p0[4000:4500]                                       # zero-length
    p0[5001:8000] = p1[5000:7999]                                       # continuing paths
    p1[8000:9000, 2] = p0[8000:9000, 2] = 10.1                          # in the bands' bottom face
    pol_code = np.array([{"off": 0, "N": 1, "S": 2}[p] for p in pmap.polarity_of], dtype=np.int8)
    rows = np.zeros(n, dtype=SIM_DTYPE)
    rows["kind"] = Kind.EXTRUDE
    rows["kind"][::17] = Kind.TRAVEL
    for a, name in enumerate("xyz"):
        rows[name + "0"] = p0[:, a]
        rows[name + "1"] = p1[:, a]
    rows["domain"] = rows["target"] = -1
    splits = {}
    placer = TargetPlacer(pmap)
    for a in range(0, n, 3001):                 # chunks as the reader gives them
        part = rows[a:a + 3001]
        splits.update(classify(part, np.zeros(0, np.int64), None, pmap, pol_code, a, placer))
    ext = rows["kind"] == Kind.EXTRUDE
    idx = np.nonzero(ext)[0]
    d_ext, s_ext = TargetPlacer(pmap).lines(p0[ext], p1[ext])   # one call, fresh placer
    want = d_ext.copy()
    for r, pieces in s_ext.items():
        want[r] = max(pieces, key=lambda p: p[1] - p[0])[2]
    assert (rows["domain"][ext] == want).all()
    assert (rows["target"][ext] == pol_code[want]).all()
    assert (rows["domain"][~ext] == -1).all()
    assert splits == {int(idx[r]): pieces for r, pieces in s_ext.items()}
    assert len(splits) > 500
    # every 25th extrusion against the map sampled every 0.02 mm (away from the pieces' ends)
    for j in idx[::25].tolist():
        L = float(np.linalg.norm(p1[j] - p0[j]))
        if L == 0:
            continue
        s = np.arange(0.01, L, 0.02)
        got = pmap.domain_ids(p0[j] + (s / L)[:, None] * (p1[j] - p0[j]))
        plist = splits.get(j, [(0.0, 1.0, int(rows["domain"][j]))])
        for a0, a1, d in plist:
            inner = (s > a0 * L + 1e-4) & (s < a1 * L - 1e-4)
            assert (got[inner] == d).all(), (j, plist)
