"""One placement of part-frame maps (gcodemag.frame): process computes the offset and writes it into
its header; check, preview and stream use that offset and print it; arcs count over their sweep."""

import math
import pathlib

import numpy as np
import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main
from gcodemag.emulate import EmulatorConfig, VirtualPrinter
from gcodemag.frame import arc_bounds, part_offset, place_map
from gcodemag.gcode.arcs import arc_geometry, arc_point
from gcodemag.gcode.header import HEADER_PREFIX, find_header
from gcodemag.gcode.reader import GcodeReader
from gcodemag.files.inputs import open_gcode_lines
from gcodemag.polemap import load_pole_map
from gcodemag.preview.load import load_toolpath
from gcodemag.sim import check

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
CORPUS = ROOT / "tests" / "corpus"
BAR_MAP = SAMPLES / "bar-snns.toml"
CAPSULE_MAP = SAMPLES / "capsule-nssn-snns.toml"
ARC_FILES = ["orcaslicer2.3.0b2_arcs_thumbnails.gcode", "bambustudio1.10_k1max_arcs.gcode"]


def map_for(sample: str) -> pathlib.Path:
    return BAR_MAP if "bar" in sample else CAPSULE_MAP


def d_shape(layers: int = 4) -> str:
    """A D-shaped part of arcs with no feature comments, like an ArcWelder file: the straight side
    at x = 100 (y 90..110), the arc round the right through (110, 100), which no end point reaches."""
    out = ["G21", "G90", "M83", "G28", "G1 Z0.2 F600"]
    for k in range(layers):
        out += [f"G1 Z{0.2 * (k + 1):.1f} F600", "G1 X100 Y90 F6000",
                "G3 X100 Y110 I0 J10 E1.5 F1200", "G1 X100 Y90 E0.5"]
    return "\n".join(out) + "\n"


def moves_of(text: str) -> np.ndarray:
    return GcodeReader().read_chunk(text.splitlines(keepends=True)).moves


# -- the arcs' true extent ---------------------------------------------------------------------------
def test_arc_bounds_match_a_dense_sampling_of_each_arc():
    rng = np.random.default_rng(7)
    lines = ["G90", "G1 X0 Y0"]
    for _ in range(300):
        cx, cy = rng.uniform(-50, 50, 2)
        r = rng.uniform(0.1, 30)
        a0, a1 = rng.uniform(-math.pi, math.pi, 2)
        x0, y0 = cx + r * math.cos(a0), cy + r * math.sin(a0)
        x1, y1 = cx + r * math.cos(a1), cy + r * math.sin(a1)
        g = "G2" if rng.random() < 0.5 else "G3"
        lines += [f"G0 X{x0:.9f} Y{y0:.9f}", f"{g} X{x1:.9f} Y{y1:.9f} I{cx - x0:.9f} J{cy - y0:.9f}"]
    m = moves_of("\n".join(lines) + "\n")
    m = m[m["arc"] != 0]
    lo, hi = arc_bounds(m)
    t = np.linspace(0.0, 1.0, 20001)
    for row, l, h in zip(m, lo, hi):
        r, a0, sweep = arc_geometry(row["x0"], row["y0"], row["x1"], row["y1"], row["cx"], row["cy"],
                                    row["arc"] == 2)
        pts = arc_point(row["cx"], row["cy"], r, a0, sweep, 0.0, 0.0, t)[:, :2]
        # Sampling never overshoots; it falls short of an extreme by at most r (1 - cos(step / 2)).
        # (1e-6: the sampled end point is on the start's circle, the written one 1e-8 off it)
        slack = r * (1 - math.cos(abs(sweep) / 20000 / 2)) + 1e-6
        assert np.all(pts.min(axis=0) >= l - 1e-6) and np.all(pts.max(axis=0) <= h + 1e-6)
        assert np.all(pts.min(axis=0) - l <= slack) and np.all(h - pts.max(axis=0) <= slack)


def test_full_circles_and_extra_turns_reach_all_four_extremes():
    m = moves_of("G90\nG1 X10 Y0\nG2 X10 Y0 I-10 J0\nG3 X0 Y10 I-10 J0 P2\n")
    lo, hi = arc_bounds(m[m["arc"] != 0])
    assert np.allclose(lo, [[-10, -10], [-10, -10]]) and np.allclose(hi, [[10, 10], [10, 10]])


def test_the_part_extent_follows_the_arc_not_its_end_points():
    # End points only would give x 100..100 and offset X+90; the arc reaches x = 110.
    offset, warnings = part_offset(d_shape().splitlines(keepends=True), load_pole_map(BAR_MAP))
    assert offset.tolist() == [95.0, 97.5, 0.0]
    assert "no feature comments" in warnings[0]


# -- process writes it, reprocess keeps it ------------------------------------------------------------
def arc_inputs(tmp_path):
    d = tmp_path / "d_shape.gcode"
    d.write_text(d_shape())
    return [d] + [CORPUS / name for name in ARC_FILES]


def test_reprocess_gives_the_same_offset_and_bytes(part_frame_runs):
    names = {run[0].name for run in part_frame_runs}
    assert set(ARC_FILES) | {"d_shape.gcode"} <= names
    for src, _, [(first, s1), (again, s2)] in part_frame_runs:
        assert s1.frame_offset_mm == s2.frame_offset_mm, src.name
        assert first.read_bytes() == again.read_bytes(), src.name


def test_the_header_holds_the_offset_process_used(tmp_path):
    out = tmp_path / "d.mag.gcode"
    src = tmp_path / "d.gcode"
    src.write_text(d_shape())
    s = gcodemag.process(str(src), BAR_MAP, output=str(out), jobs=1)
    with open_gcode_lines(str(out)) as lines:
        h = find_header(lines)
    assert h.offset_mm == tuple(s.frame_offset_mm) == (95.0, 97.5, 0.0)
    assert h.map_name == "bar-snns.toml" and h.profile == "sandraw-s180"


def test_a_bed_map_header_has_no_offset(tmp_path):
    out = tmp_path / "bed.mag.gcode"
    from .golden_case import load_case
    gcodemag.process(str(load_case("bar_abs").write_input(tmp_path)), ROOT / "tests/core/golden/bar_abs.toml",
                     output=str(out), jobs=1)
    assert " offset " not in out.read_text().splitlines()[0] + out.read_text().splitlines()[1]


# -- check agrees with process, for every part-frame case ---------------------------------------------
@pytest.fixture(scope="module")
def part_frame_runs(tmp_path_factory, processed):
    """Every part-frame case (each sample with its map, the corpus arc files and the D shape with the
    bar map) processed, and processed again with --reprocess: [(source, map, [(file, summary), ...])].
    The first pass is the session's run of that file and map (the sample tests read it too)."""
    tmp = tmp_path_factory.mktemp("part_frame")
    cases = [(p, map_for(p.name)) for p in sorted(SAMPLES.glob("*.gcode"))]
    cases += [(p, BAR_MAP) for p in arc_inputs(tmp)]
    runs = []
    for src, pmap in cases:
        out, s, _ = processed(src, pmap, jobs=1)
        again = tmp / (src.stem + ".re.gcode")
        s_re = gcodemag.process(str(out), pmap, output=str(again), reprocess=True, jobs=1)
        runs.append((src, pmap, [(out, s), (again, s_re)]))
    return runs


def test_check_uses_the_offset_process_wrote_with_and_without_reprocess(part_frame_runs):
    for src, pmap, outputs in part_frame_runs:
        for path, summary in outputs:
            rep = check(str(path), pmap)
            assert rep.summary["frame_offset_mm"] == list(summary.frame_offset_mm), path.name
            assert rep.summary["frame_offset_source"] == "header"
            assert rep.summary["fidelity_r"] >= 0.99999, path.name
            assert rep.ok, (path.name, [x.text for x in rep.limits if not x.ok])


def test_without_the_header_check_computes_the_same_offset(part_frame_runs, tmp_path):
    """The processed file's own extrusions give process's offset: exactly for straight moves (split
    points lie between the end points), to the written precision for arcs (sub-arcs' centres are
    rounded)."""
    for src, pmap, [(out, s), _] in part_frame_runs:
        bare = tmp_path / (src.stem + ".bare.gcode")
        bare.write_text("".join(raw for raw in out.read_text().splitlines(keepends=True)
                                if not raw.startswith(HEADER_PREFIX)))
        rep = check(str(bare), pmap)
        assert rep.summary["frame_offset_source"] == "computed"
        got, want = np.array(rep.summary["frame_offset_mm"]), np.array(s.frame_offset_mm)
        has_arcs = src.name in ARC_FILES or src.name.startswith("d_shape")
        if has_arcs:
            assert np.abs(got - want).max() <= 1e-3, src.name
        else:
            assert got.tolist() == want.tolist(), src.name
        assert rep.ok, (src.name, [x.text for x in rep.limits if not x.ok])


def test_a_header_for_another_map_is_not_used(tmp_path):
    out = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), BAR_MAP, output=str(out), jobs=1)
    other = tmp_path / "other.toml"
    # Same regions, extent shifted by 2 mm in x: the part's centre puts it 1 mm further left.
    other.write_text(BAR_MAP.read_text().replace("extent = { min = [0, 0, 0], max = [20, 5, 2] }",
                                                  "extent = { min = [0, 0, 0], max = [22, 5, 2] }"))
    rep = check(str(out), other)
    assert rep.summary["frame_offset_source"] == "computed"
    assert rep.summary["frame_offset_mm"] == [89.0, 97.5, 0.0]
    assert any("processed for map 'bar-snns.toml', not 'other.toml'" in w for w in rep.warnings)


def test_place_map_reads_only_the_head_when_the_header_has_the_offset():
    pmap = load_pole_map(BAR_MAP)
    head = [HEADER_PREFIX + "by gcodemag 0.1.0; map bar-snns.toml; profile p; "
            "offset X+1.000000 Y+2.000000 Z+0.000000\n"]

    def lines():
        yield from head
        yield from ["G1 X1\n"] * 100
        raise AssertionError("read past the head")

    p = place_map(lines(), pmap)
    assert (p.offset_mm, p.source) == ((1.0, 2.0, 0.0), "header")


# -- every command prints it ------------------------------------------------------------------------
@pytest.fixture
def processed_bar(tmp_path):
    out = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_bar.gcode"), BAR_MAP, output=str(out), jobs=1)
    return out


HEADER_LINE = "frame part: map offset X+90.000000 Y+97.500000 Z+0.000000 mm (from the file's header)"


def test_process_and_check_print_the_offset_and_its_source(tmp_path, processed_bar):
    r = CliRunner().invoke(main, ["process", str(SAMPLES / "prusaslicer_bar.gcode"), "--pole-map",
                                  str(BAR_MAP), "-o", str(tmp_path / "x.gcode")])
    assert r.exit_code == 0, r.output
    assert ("frame part: map offset X+90.000000 Y+97.500000 Z+0.000000 mm (computed from the part's "
            "extrusions)") in r.output
    js = tmp_path / "r.json"
    r = CliRunner().invoke(main, ["check", str(processed_bar), "--pole-map", str(BAR_MAP), "--json", str(js)])
    assert r.exit_code == 0, r.output
    assert HEADER_LINE in r.output
    import json
    s = json.loads(js.read_text())["summary"]
    assert (s["frame_offset_mm"], s["frame_offset_source"]) == ([90.0, 97.5, 0.0], "header")


def test_preview_prints_the_offset_and_uses_it(tmp_path, processed_bar):
    r = CliRunner().invoke(main, ["preview", str(processed_bar), "--pole-map", str(BAR_MAP), "-o",
                                  str(tmp_path / "p.html")])
    assert r.exit_code == 0, r.output
    assert HEADER_LINE in r.output
    tp = load_toolpath(str(processed_bar), BAR_MAP)
    assert tp.placement.offset_mm == (90.0, 97.5, 0.0) and tp.placement.source == "header"
    assert tp.pole_map.offset_mm.tolist() == [90.0, 97.5, 0.0]


def test_stream_prints_the_offset_of_the_file_or_of_the_map(tmp_path, processed_bar):
    cfg = dict(time_scale=0, home_s=0.01, boot_delay_s=0.01)
    with VirtualPrinter(EmulatorConfig(**cfg)) as printer:
        r = CliRunner().invoke(main, ["stream", str(processed_bar), "--port", printer.port,
                                      "--startup-wait", "1", "--no-keys"])
    assert r.exit_code == 0, r.output
    assert "frame part: map bar-snns.toml offset X+90.000000 Y+97.500000 Z+0.000000 mm (from the " \
           "file's header)" in r.output
    with VirtualPrinter(EmulatorConfig(**cfg)) as printer:
        r = CliRunner().invoke(main, ["stream", str(SAMPLES / "prusaslicer_bar.gcode"), "--pole-map",
                                      str(BAR_MAP), "--port", printer.port, "--startup-wait", "1",
                                      "--no-keys"])
    assert r.exit_code == 0, r.output
    assert "frame part: map bar-snns.toml offset X+90.000000 Y+97.500000 Z+0.000000 mm (computed " \
           "from the part's extrusions)" in r.output


def test_a_map_process_already_placed_is_not_moved_twice(processed_bar):
    """The thermal guard simulates process's output with the map process placed: the header's
    offset is the total one, not one more step."""
    from gcodemag.profiles import load_profile
    from gcodemag.sim import simulate
    lines = processed_bar.read_text().splitlines(keepends=True)
    bare = [raw for raw in lines if not raw.startswith(HEADER_PREFIX)]
    placed = load_pole_map(BAR_MAP).translated([90.0, 97.5, 0.0])
    for text in (lines, bare):
        res = simulate(text, load_profile(None), placed)
        assert res.pole_map.offset_mm.tolist() == [90.0, 97.5, 0.0]
        assert res.summary["frame_offset_mm"] == [90.0, 97.5, 0.0]
        assert res.summary["fidelity_r"] == 1.0
