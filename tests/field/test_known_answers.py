"""The field evaluator against closed forms and magpylib's own object API (issue 14's known answers).

Oracles are written here from the formulas in MAGNETICS.md, not from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcodemag.field.evaluate import SWITCH_MM, Sources, b_field

from .conftest import M0_A_M

MU0 = 4e-7 * math.pi
J_T = MU0 * M0_A_M      # 0.12566 T


def tiled_block(size_mm, cell_mm, direction, *, turn=False):
    """Elements tiling a block centred at 0; ``turn``: every element's own axes turned 90 degrees
    about z (its length along y), so the element rotation is exercised."""
    a, b, c = size_mm
    da, db, dc = cell_mm
    xs = np.arange(-a / 2 + da / 2, a / 2, da)
    ys = np.arange(-b / 2 + db / 2, b / 2, db)
    zs = np.arange(-c / 2 + dc / 2, c / 2, dc)
    centres = np.array(np.meshgrid(xs, ys, zs, indexing="ij")).reshape(3, -1).T
    n = len(centres)
    v = np.asarray(direction, float) / np.linalg.norm(direction)
    vol_m3 = da * db * dc * 1e-9
    if turn:   # columns: length along y, width along -x, height along z
        rot = np.tile(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), (n, 1, 1))
        dims = np.tile([db, da, dc], (n, 1))
    else:
        rot = np.tile(np.eye(3), (n, 1, 1))
        dims = np.tile([da, db, dc], (n, 1))
    return Sources(centres, np.tile(v * M0_A_M * vol_m3, (n, 1)), rot, dims, np.tile(v * J_T, (n, 1)))


def cuboid_axis_b(a, b, c, d):
    """B on the axis of an a x b x c cuboid magnetised along c, d from its centre (outside):
    (J/pi) [atan(ab / (4 z sqrt(a^2/4 + b^2/4 + z^2)))] between the near and the far face."""
    def face(z):
        return math.atan(a * b / (4 * z * math.sqrt(a * a / 4 + b * b / 4 + z * z)))
    return J_T / math.pi * (face(d - c / 2) - face(d + c / 2))


def dipole_b(m, r):
    r = np.asarray(r, float) * 1e-3
    rn = np.linalg.norm(r)
    rh = r / rn
    return MU0 / (4 * math.pi) * (3 * np.dot(m, rh) * rh - m) / rn ** 3


def test_cuboid_on_its_axis_matches_the_closed_form():
    # MAGNETICS.md: 20 x 5 x 2 mm along z at M0 = 100 kA/m: 9.943, 3.155, 0.963 mT at 4, 8, 14 mm
    for d, paper in ((4.0, 9.943), (8.0, 3.155), (14.0, 0.963)):
        assert cuboid_axis_b(20, 5, 2, d) * 1e3 == pytest.approx(paper, abs=0.0015)
    src = tiled_block((20, 5, 2), (0.5, 0.5, 0.2), (0, 0, 1))
    obs = np.array([[0, 0, 4.0], [0, 0, 8.0], [0, 0, 14.0], [0, 0, -6.0]])
    b = b_field(src, obs)
    for (x, y, z), bb in zip(obs, b):
        want = cuboid_axis_b(20, 5, 2, abs(z))
        assert bb[2] == pytest.approx(want, rel=0.005)
        assert abs(bb[0]) < 1e-3 * want and abs(bb[1]) < 1e-3 * want


def test_far_field_is_the_dipole_of_the_part():
    # MAGNETICS.md: the bar as one block (m = M0 V = 0.020 A m2), cuboid / dipole on its axis is
    # 0.796 at 20 mm, 0.960 at 50 mm and 0.990 at 100 mm (along z)
    m = np.array([0.0, 0.0, M0_A_M * 20 * 5 * 2e-9])
    assert m[2] == pytest.approx(0.020)
    src = tiled_block((20, 5, 2), (0.5, 0.5, 0.2), (0, 0, 1))
    for d, ratio in ((20, 0.796), (50, 0.960), (100, 0.990)):
        bz = b_field(src, [[0, 0, d]])[0, 2]
        assert bz / dipole_b(m, [0, 0, d])[2] == pytest.approx(ratio, abs=0.002)
    # off axis at 100 mm, in any direction: within 4 % of the point dipole (the block's octupole
    # is of order 3 (10 mm / 100 mm)^2 of its dipole along its 20 mm length)
    rng = np.random.default_rng(14)
    for _ in range(5):
        r = rng.normal(size=3)
        r *= 100 / np.linalg.norm(r)
        b = b_field(src, [r])[0]
        want = dipole_b(m, r)
        assert np.linalg.norm(b - want) < 0.04 * np.linalg.norm(want)


def test_elements_tiling_a_block_reproduce_the_block():
    import magpylib as magpy
    block = magpy.magnet.Cuboid(dimension=(0.020, 0.005, 0.002), polarization=(0, J_T * 0.6, J_T * 0.8))
    obs_mm = np.array([[0, 0, 2.0], [3, 1, 1.5], [12, 0, 0], [0, 6, 0], [-15, -3, 4], [40, 10, -5],
                       [1.0, 0.5, 0.5]])      # the last one is inside the block
    want = block.getB(obs_mm * 1e-3)
    for turn in (False, True):
        src = tiled_block((20, 5, 2), (0.5, 0.25, 0.2), (0, 0.6, 0.8), turn=turn)
        exact = b_field(src, obs_mm, switch_mm=math.inf)
        np.testing.assert_allclose(exact, want, rtol=1e-7, atol=1e-9)
        hybrid = b_field(src, obs_mm)
        err = np.linalg.norm(hybrid - want, axis=1) / np.linalg.norm(want, axis=1)
        assert err.max() < 0.005, err


def test_one_element_dipole_within_half_a_percent_beyond_the_switch():
    from magpylib.core import magnet_cuboid_Bfield
    dims = np.array([0.5, 0.45, 0.2])
    j = np.array([0.0, 0.0, J_T])
    rng = np.random.default_rng(1)
    dirs = rng.normal(size=(200, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    obs = dirs * SWITCH_MM
    cub = magnet_cuboid_Bfield(obs, np.tile(dims, (len(obs), 1)), np.tile(j, (len(obs), 1)))
    m = j / MU0 * dims.prod() * 1e-9
    dip = np.array([dipole_b(m, o) for o in obs])
    err = np.linalg.norm(dip - cub, axis=1) / np.linalg.norm(cub, axis=1)
    assert err.max() < 0.005


def test_blocks_keep_memory_bounded_and_give_the_same_sum(monkeypatch):
    from gcodemag.field import evaluate as ev
    src = tiled_block((4, 2, 1), (0.5, 0.5, 0.2), (1, 0, 0))
    obs = np.random.default_rng(3).uniform(-8, 8, size=(50, 3))
    whole = b_field(src, obs)
    monkeypatch.setattr(ev, "PAIRS_PER_BLOCK", 100)
    monkeypatch.setattr(ev, "_ELEMENTS_PER_BLOCK", 37)
    np.testing.assert_allclose(b_field(src, obs), whole, rtol=1e-12, atol=1e-15)
