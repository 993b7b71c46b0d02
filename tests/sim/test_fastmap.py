"""The whole-file lookups give exactly the answers of PoleMap.domain_ids and split.line_pieces."""

import numpy as np
import pytest

from gcodemag.polemap import load_pole_map, parse_pole_map
from gcodemag.sim import fastmap
from gcodemag.split import line_pieces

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
def test_same_as_the_exact_lookups(k):
    pmap = _maps()[k]
    rng = np.random.default_rng(7 + k)
    p0 = rng.uniform([30, 30, 0], [110, 110, 25], (20000, 3))
    p0[:2000, 0] = 50.0                       # on boundary planes
    p0[2000:3000, 2] = 11.1
    p1 = p0 + rng.normal(0.0, 3.0, p0.shape)
    p1[3000:4000] = p0[3000:4000] + rng.normal(0.0, 30.0, (1000, 3))   # long moves
    p1[4000:4500] = p0[4000:4500]                                       # zero-length
    assert (fastmap.domain_ids(pmap, p0) == pmap.domain_ids(p0)).all()
    d_ref, s_ref = line_pieces(pmap, p0, p1)
    d, s = fastmap.classify(pmap, p0, p1)
    assert (d == d_ref).all()
    assert s.keys() == s_ref.keys() and all(s[r] == s_ref[r] for r in s_ref)
