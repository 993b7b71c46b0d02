"""``field`` on real slicer output processed by ``gcodemag process``: the paper's figures, the
dipole/cuboid switch-over, the frame change, and agreement with what ``check`` says was printed."""

from __future__ import annotations

import math

import numpy as np
import pytest

import gcodemag

from .conftest import BAR_MAP, CAPSULE_MAP


@pytest.fixture(scope="module")
def capsule(processed):
    return gcodemag.field(str(processed["capsule"]), str(CAPSULE_MAP))


def test_capsule_mass_and_roll_inertia_within_5_percent_of_magnetics_md(capsule):
    # MAGNETICS.md: 4.5-4.9 g and 1.85-1.98e-7 kg m2 about the tube's axis (printer z; the paper
    # gives I_alpha = 2.06e-7)
    mass_g = capsule.mass.mass_kg * 1e3
    assert 4.5 * 0.95 <= mass_g <= 4.9 * 1.05
    i_roll = capsule.mass.inertia_kg_m2[2, 2]
    assert 1.85e-7 * 0.95 <= i_roll <= 1.98e-7 * 1.05
    # an independent oracle: a thick-walled tube R 7.5 / r 5 of the same mass, m (R^2 + r^2) / 2
    assert i_roll == pytest.approx(capsule.mass.mass_kg * (7.5e-3 ** 2 + 5e-3 ** 2) / 2, rel=0.05)
    # and the density is the 1.8:1 ink's: phi = (1.8 / 7.5) / (1.8 / 7.5 + 1 / 1.1)
    phi = (1.8 / 7.5) / (1.8 / 7.5 + 1 / 1.1)
    assert capsule.material.volume_fraction_r == pytest.approx(phi)
    assert capsule.mass.mass_kg == pytest.approx(capsule.mass.volume_mm3 * 1e-9 * (
        phi * 7500 + (1 - phi) * 1100))
    # the centre of mass is the tube's centre
    assert np.allclose(capsule.mass.centre_of_mass_mm, 0, atol=0.1)


def test_capsule_domains_carry_the_maps_signs_under_coil_axis(capsule):
    doms = capsule.by_domain
    named = {k: v for k, v in doms.items() if "/" in k}
    assert len(named) == 8
    for name, v in named.items():
        mz = v["net_a_m2"][2]
        assert (mz > 0) == ("(N)" in name), (name, mz)
        assert abs(v["net_a_m2"][0]) < 1e-12 and abs(v["net_a_m2"][1]) < 1e-12
    # the NSSN / SNNS pattern nearly cancels; sum |m| = M0 x the magnetised volume
    assert capsule.net_r < 0.05
    magnetised = sum(v["sum_abs_a_m2"] for v in capsule.by_polarity.values())
    assert capsule.sum_abs_a_m2 == pytest.approx(magnetised)
    assert any("net moment is" in a for a in capsule.advice)


def test_the_dipole_far_field_is_within_half_a_percent_of_all_cuboids(processed):
    # the switch-over (6 mm) on real beads: points inside the part, at its faces and far away
    lines = ["4,0,0:14,0,0:11", "0,0,4:0,0,14:11", "0,0,0:30,20,10:7"]
    for name, pmap in (("bar", BAR_MAP), ("capsule", CAPSULE_MAP)):
        kw = dict(lines=lines, plane="xz:40:5")
        fast = gcodemag.field(str(processed[name]), str(pmap), **kw)
        exact = gcodemag.field(str(processed[name]), str(pmap), switch_mm=math.inf, **kw)
        assert exact.pairs["dipole_pairs"] == 0 and fast.pairs["dipole_pairs"] > 0
        b_fast = np.concatenate([ln.b_t for ln in fast.lines] + [fast.plane.b_t.reshape(-1, 3)])
        b_exact = np.concatenate([ln.b_t for ln in exact.lines] + [exact.plane.b_t.reshape(-1, 3)])
        err = np.linalg.norm(b_fast - b_exact, axis=1) / np.linalg.norm(b_exact, axis=1)
        assert err.max() < 0.005, (name, err.max())


def test_paper_bar_with_the_y_model_gives_the_field_ratio_of_magnetics_md(processed):
    # MAGNETICS.md: |B| 4-14 mm above the top face over |B| 4-14 mm beyond the end face is
    # 2.2 falling to 1.3 for +-y (the paper's set-up), 4.1-5.1 for +-z. The printed bar is 20 x 5
    # x 2 mm about its centre: top face at z = 1, end face at x = 10.
    lines = ["0,0,5:0,0,15:6", "14,0,0:24,0,0:6"]
    r_y = gcodemag.field(str(processed["bar"]), str(BAR_MAP), model="axis=[0,1,0]", lines=lines,
                         plane="none")
    ratio = np.linalg.norm(r_y.lines[0].b_t, axis=1) / np.linalg.norm(r_y.lines[1].b_t, axis=1)
    assert ratio[0] == pytest.approx(2.2, rel=0.12) and ratio[-1] == pytest.approx(1.3, rel=0.12)
    assert np.all(np.diff(ratio) < 0)
    r_z = gcodemag.field(str(processed["bar"]), str(BAR_MAP), lines=lines, plane="none")
    ratio_z = np.linalg.norm(r_z.lines[0].b_t, axis=1) / np.linalg.norm(r_z.lines[1].b_t, axis=1)
    assert 4.1 * 0.85 < ratio_z.min() and ratio_z.max() < 5.1 * 1.15


def test_frame_change_rotates_moments_inertia_and_field(processed):
    path = str(processed["bar"])
    pts = [(3.0, 1.0, 4.0), (-12.0, 2.0, 1.0)]
    a = gcodemag.field(path, str(BAR_MAP), model="axis=[0,1,0]", plane="none", lines=[], points=pts)
    # part x = printer y, part y = printer z, part z = printer x; the axis model's y follows the frame
    rot = np.array([[0.0, 1, 0], [0, 0, 1], [1, 0, 0]])
    pts_b = [tuple(rot @ np.array(p)) for p in pts]
    b = gcodemag.field(path, str(BAR_MAP), model=f"axis=[{','.join(map(str, rot @ [0, 1, 0]))}]",
                       frame="y,z,x", plane="none", lines=[], points=pts_b)
    np.testing.assert_allclose(b.moment_a_m2, rot @ a.moment_a_m2, atol=1e-15)
    np.testing.assert_allclose(b.mass.inertia_kg_m2, rot @ a.mass.inertia_kg_m2 @ rot.T, rtol=1e-9,
                               atol=1e-18)
    for (_, ba), (_, bb) in zip(a.points, b.points):
        np.testing.assert_allclose(bb, rot @ ba, rtol=1e-9, atol=1e-15)
    # a mirror is refused
    with pytest.raises(gcodemag.InputError, match="mirror"):
        gcodemag.field(path, frame="y,x,z")


def test_moment_follows_the_simulators_realised_polarity(processed, tmp_path):
    # An "immediate" firmware (M42 without M400) switches the coil moves early: material lands in
    # the wrong domain. field must count what check says was laid, by E.
    prof = tmp_path / "immediate.toml"
    prof.write_text('[profile]\nname = "immediate"\nextends = "sandraw-s180"\n[coil]\nsync = "immediate"\n')
    path = str(processed["bar"])
    res = gcodemag.field(path, str(BAR_MAP), str(prof), skirt=True, plane="none", lines=[])
    rep = gcodemag.check(path, str(BAR_MAP), str(prof))
    area = math.pi * 1.75 ** 2 / 4
    m_per_mm3 = res.material.magnetisation_a_m * 1e-9
    for pol in ("N", "S"):
        assert res.by_polarity[pol]["sum_abs_a_m2"] / m_per_mm3 == pytest.approx(
            rep.summary["realised_e_mm"][pol] * area, rel=1e-6)
    assert rep.summary["misplaced_mm"] > 1.0
    # the misplaced beads show as domains holding the other polarity
    s1 = res.by_domain["bar 1/4 (S)"]
    assert abs(s1["net_a_m2"][2]) < s1["sum_abs_a_m2"] * (1 - 1e-6)
    exact = gcodemag.field(path, str(BAR_MAP), skirt=True, plane="none", lines=[])
    e1 = exact.by_domain["bar 1/4 (S)"]
    assert abs(e1["net_a_m2"][2]) == pytest.approx(e1["sum_abs_a_m2"], rel=1e-9)


def test_the_suggested_capsule_pattern_compared_side_by_side(processed, capsule):
    from gcodemag.field import compare_text
    from .conftest import CAPSULE8_MAP
    eight = gcodemag.field(str(processed["capsule8"]), str(CAPSULE8_MAP))
    text = compare_text([capsule, eight])
    assert "capsule.mag.gcode" in text and "capsule8.mag.gcode" in text
    assert f"{capsule.net_a_m2:.4g}" in text and f"{eight.net_a_m2:.4g}" in text
    # the same beads: the same mass, whatever the pattern
    assert eight.mass.mass_kg == pytest.approx(capsule.mass.mass_kg, rel=1e-9)
    assert len([k for k in eight.by_domain if "/" in k]) == 8


def test_chunks_of_moves_give_the_same_sums(processed, monkeypatch):
    # memory is bounded by summing chunk by chunk; the chunking must not change any figure
    from gcodemag.field import elements
    path = str(processed["bar"])
    whole = gcodemag.field(path, str(BAR_MAP), plane="xz:30:5", model="travel")
    monkeypatch.setattr(elements, "MOVES_PER_CHUNK", 37)
    monkeypatch.setattr(elements.element_chunks, "__kwdefaults__",
                        {**elements.element_chunks.__kwdefaults__, "moves_per_chunk": 37})
    parts = gcodemag.field(path, str(BAR_MAP), plane="xz:30:5", model="travel")
    assert parts.elements == whole.elements
    np.testing.assert_allclose(parts.moment_a_m2, whole.moment_a_m2, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(parts.mass.inertia_kg_m2, whole.mass.inertia_kg_m2, rtol=1e-9)
    np.testing.assert_allclose(parts.plane.b_t, whole.plane.b_t, rtol=1e-9, atol=1e-15)
    assert parts.by_domain.keys() == whole.by_domain.keys()
    assert parts.advice == whole.advice
