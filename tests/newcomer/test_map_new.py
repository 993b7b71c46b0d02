"""`gcodemag map new`: every map it writes is valid, fits the part, and programs the paper's designs."""

from __future__ import annotations

import re

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings, strategies as st

from gcodemag.cli import main
from gcodemag.polemap import parse_pole_map
from gcodemag.polemap.design import Design, map_text, snap_faces_mm
from tests.conftest import SAMPLES


def _run(*args):
    r = CliRunner().invoke(main, [str(a) for a in args])
    return r


def _without_region_names(text):
    return [re.sub(r', region "[^"]*"', "", ln) for ln in text.splitlines() if not ln.startswith("; gcodemag-")]


def test_bar_map_fitted_to_the_file_programs_what_the_shipped_map_does(tmp_path):
    """The shipped bar map was written by hand for the 20 x 5 x 2 bar: the fitted one gives the same
    G-code, line for line, but for the region's name and the header's map name."""
    new = tmp_path / "bar.toml"
    assert _run("map", "new", SAMPLES / "prusaslicer_bar.gcode", "--stripes", "x", "SNNS", "-o", new).exit_code == 0
    for m, out in ((new, "a.gcode"), (SAMPLES / "bar-snns.toml", "b.gcode")):
        r = _run("process", SAMPLES / "prusaslicer_bar.gcode", "--pole-map", m, "-o", tmp_path / out)
        assert r.exit_code == 0, r.output
    a, b = ((tmp_path / n).read_text() for n in ("a.gcode", "b.gcode"))
    assert _without_region_names(a) == _without_region_names(b)


def _layer_polarities(gcode: str) -> dict[float, set[str]]:
    """The coil state each layer's object extrusions are printed with, from the processed file."""
    pol, z, e, out, feature = "off", 0.0, 0.0, {}, None
    for raw in gcode.splitlines():
        if raw.startswith(";TYPE:"):
            feature = raw[6:]
        head = raw.split(";")[0].split()
        if not head:
            continue
        if head[0] in ("M3", "M4", "M5"):
            pol = {"M3": "N", "M4": "S", "M5": "off"}[head[0]]
        if head[0] in ("G0", "G1"):
            w = {t[0]: float(t[1:]) for t in head[1:]}
            z = w.get("Z", z)
            if w.get("E", e) > e and ("X" in w or "Y" in w) and feature not in ("Custom", "Skirt/Brim"):
                out.setdefault(round(z, 3), set()).add(pol)
            e = w.get("E", e)
    return out


@pytest.mark.parametrize("design,expect", [
    (["--halves", "z", "SNNS", "NSSN"], "SNNSNSSN"),
    (["--stripes", "z", "NSSNNSSN"], "NSSNNSSN"),
], ids=["capsule-halves", "nssnnssn"])
def test_capsule_designs_give_each_layer_the_stripe_holding_most_of_it(tmp_path, design, expect):
    m = tmp_path / "cap.toml"
    r = _run("map", "new", SAMPLES / "prusaslicer_capsule.gcode", "--shape", "shell", *design, "-o", m)
    assert r.exit_code == 0, r.output
    r = _run("process", SAMPLES / "prusaslicer_capsule.gcode", "--pole-map", m, "-o", tmp_path / "o.gcode")
    assert r.exit_code == 0, r.output
    layers = _layer_polarities((tmp_path / "o.gcode").read_text())
    top, n = 19.0, len(expect)
    for z, pols in layers.items():
        # layer (z - 0.2, z]: most of it lies in stripe floor((z - 0.1) / (top / n)) of the ideal design
        k = (z - 0.1) / (top / n)
        if abs(k - round(k)) < 1e-6:
            continue  # an ideal face through the layer's middle: half of it either way
        want = expect[min(int(k), n - 1)]
        assert pols == {want}, (z, pols, want)
    assert len(layers) == 95
    r = _run("check", tmp_path / "o.gcode", "--pole-map", m)
    assert r.exit_code == 0 and "fidelity 1.00000" in r.output, r.output


def test_preview_shows_a_new_map_at_once(tmp_path):
    m = tmp_path / "bar.toml"
    assert _run("map", "new", SAMPLES / "prusaslicer_bar.gcode", "--stripes", "x", "SNNS", "-o", m).exit_code == 0
    r = _run("preview", SAMPLES / "prusaslicer_bar.gcode", "--pole-map", m, "-o", tmp_path / "p.png")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_existing_map_is_kept_unless_forced(tmp_path):
    m = tmp_path / "mine.toml"
    m.write_text("# my edits\n")
    r = _run("map", "new", "--extent", "20,5,2", "--stripes", "x", "SN", "-o", m)
    assert r.exit_code == 2 and "--force" in r.output and m.read_text() == "# my edits\n"
    r = _run("map", "new", "--extent", "20,5,2", "--stripes", "x", "SN", "-o", m, "--force")
    assert r.exit_code == 0 and parse_pole_map(m.read_text()).frame == "part"


@pytest.mark.parametrize("args,words", [
    (["--extent", "20,5,2"], "exactly one of"),
    (["--extent", "20,5,2", "--stripes", "x", "SNXS"], "N, S and -"),
    (["--extent", "20,5,2", "--polarity", "north"], 'did you mean "N"'),
    (["--extent", "20,5,2", "--stripes", "w", "SN"], "x, y or z"),
    (["--extent", "20,5,2", "--frame", "bed", "--polarity", "N"], "six numbers"),
    (["--extent", "20,-5,2", "--polarity", "N"], "must have a size"),
    (["--extent", "20,5,2", "--shape", "shell", "--polarity", "N"], "inner radius"),
    ([str(SAMPLES / "prusaslicer_bar.gcode"), "--extent", "1,1,1", "--polarity", "N"], "not both"),
    (["missing.gcode", "--polarity", "N"], "missing.gcode"),
])
def test_mistakes_are_one_line_and_exit_2(args, words):
    r = _run("map", "new", *args)
    assert r.exit_code == 2 and words in r.output and "Traceback" not in r.output, r.output


AXIS = st.sampled_from("xyz")
PATTERN = st.text("NS-", min_size=1, max_size=9)


@st.composite
def designs(draw):
    kind = draw(st.sampled_from(["stripes", "halves", "polarity"]))
    shape = draw(st.sampled_from(["box", "cylinder", "shell"]))
    kw = {"shape": shape, "frame": draw(st.sampled_from(["part", "bed"]))}
    if kind == "stripes":
        kw["stripes"] = (draw(AXIS), draw(PATTERN))
    elif kind == "halves":
        kw["halves"] = (draw(AXIS), draw(PATTERN), draw(PATTERN))
        kw["stripe_axis"] = draw(st.one_of(st.none(), AXIS))
    else:
        kw["polarity"] = draw(st.sampled_from(["N", "S", "off"]))
    if shape == "shell":
        kw["inner_radius_mm"] = draw(st.floats(0.1, 3.0))
    return Design(**kw)


def _expected(design, lo, hi, p):
    """The polarity the design means at point p, from the design alone (ideal equal stripes)."""
    ax = "xyz"
    inside = all(lo[k] <= p[k] <= hi[k] for k in range(3))
    if design.shape != "box":
        c = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2)
        inside = inside and np.hypot(p[0] - c[0], p[1] - c[1]) <= max(hi[0] - lo[0], hi[1] - lo[1]) / 2
        if design.shape == "shell" and np.hypot(p[0] - c[0], p[1] - c[1]) <= design.inner_radius_mm:
            return "off"
    if not inside:
        return None  # not asked (a box half of a cylinder may reach its corners)
    if design.polarity:
        return design.polarity
    if design.stripes:
        a, pattern = design.stripes
        k = ax.index(a)
        f = (p[k] - lo[k]) / (hi[k] - lo[k])
    else:
        split, low, high = design.halves
        k = ax.index(split)
        upper = p[k] >= (lo[k] + hi[k]) / 2
        pattern = high if upper else low
        s = ax.index(design.stripe_axis or split)
        a0, a1 = lo[s], hi[s]
        if s == k:
            a0, a1 = ((lo[k] + hi[k]) / 2, hi[k]) if upper else (lo[k], (lo[k] + hi[k]) / 2)
        f = (p[s] - a0) / (a1 - a0)
    letter = pattern[min(int(f * len(pattern)), len(pattern) - 1)]
    return {"N": "N", "S": "S", "-": "off"}[letter]


@settings(max_examples=150, deadline=None)
@given(designs(), st.lists(st.floats(5, 40), min_size=3, max_size=3), st.integers(0, 2**32 - 1))
def test_every_design_is_a_valid_map_meaning_what_it_says(design, size, seed):
    lo = [0.0, 0.0, 0.0] if design.frame == "part" else [80.0, 70.0, 0.0]
    hi = [a + s for a, s in zip(lo, size)]
    pm = parse_pole_map(map_text(design, lo, hi))
    rng = np.random.default_rng(seed)
    pts = rng.uniform(lo, hi, size=(200, 3))
    got = pm.polarity_at(pts) if hasattr(pm, "polarity_at") else [pm.polarity(p) for p in pts]
    if design.frame == "part":
        pass  # a part-frame map is evaluated in its own coordinates before placement
    for p, g in zip(pts, got):
        want = _expected(design, lo, hi, p)
        # points within 1e-6 of a face may go either way (the printed faces are rounded to 1e-6)
        if want is not None and not _near_face(design, lo, hi, p):
            assert g == want, (p.tolist(), g, want)


def _near_face(design, lo, hi, p, eps=1e-5):
    for k in range(3):
        n = max(len(design.stripes[1]) if design.stripes else 1,
                *(len(x) for x in (design.halves[1:] if design.halves else ())), 2)
        for j in range(2 * n + 1):
            if abs(p[k] - (lo[k] + (hi[k] - lo[k]) * j / (2 * n))) < eps:
                return True
    return False


@given(st.lists(st.floats(0.05, 0.4), min_size=1, max_size=40), st.lists(st.floats(0, 1), max_size=6))
def test_snapped_faces_give_each_layer_the_stripe_holding_most_of_it(heights, fractions):
    tops = np.cumsum(heights).tolist()
    faces = [f * tops[-1] for f in fractions]
    snapped = snap_faces_mm(faces, tops)
    bottoms = [0.0] + tops[:-1]
    for f, s in zip(faces, snapped):
        if f <= 0 or f >= tops[-1]:
            assert s == f
            continue
        assert not any(abs(s - t) < 1e-9 for t in tops)  # never on a layer top
        for b, t in zip(bottoms, tops):
            below = min(max(f - b, 0.0), t - b) / (t - b)   # the share of the layer below the face
            if abs(below - 0.5) > 1e-9:
                # the bead at z = t is below the snapped face iff most of its layer is below the face
                assert (t < s) == (below > 0.5), (f, s, b, t)


def test_preview_of_an_unprocessed_file_shows_the_target(tmp_path):
    """Before process there is no coil to realise: the picture shows what process would program
    (it showed every bead 'coil off' and 'not the map's polarity')."""
    from gcodemag.preview.load import load_toolpath
    tp = load_toolpath(str(SAMPLES / "prusaslicer_bar.gcode"), SAMPLES / "bar-snns.toml")
    ext = tp.seg[tp.seg["kind"] == 1]
    part = ext[ext["part"]]
    assert (part["realised"] == part["target"]).all() and tp.fidelity_r is None
    assert set(np.unique(part["realised"]).tolist()) >= {1, 2} and "target" in tp.source
    processed = tmp_path / "bar.mag.gcode"
    assert _run("process", SAMPLES / "prusaslicer_bar.gcode", "--pole-map", SAMPLES / "bar-snns.toml",
                "-o", processed).exit_code == 0
    done = load_toolpath(str(processed), SAMPLES / "bar-snns.toml")
    assert "simulator" in done.source and done.fidelity_r is not None  # a processed file: realised
