"""``gcodemag field`` as a user runs it: JSON, pictures, two files side by side, bad input -> exit 2."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main

from .conftest import BAR_MAP, CAPSULE_MAP, gcodemag_cli


def test_end_to_end_json_picture_and_summary(processed, tmp_path):
    out_json, out_png = tmp_path / "bar.json", tmp_path / "bar.png"
    run = gcodemag_cli("field", str(processed["bar"]), "--pole-map", str(BAR_MAP), "--json", str(out_json),
                       "-o", str(out_png))
    text = run.stdout
    for want in ("A m2", "kA/m", " g (", "kg m2", "mT", "Hz", "bar 1/4 (S)", "assumed"):
        assert want in text, want
    data = json.loads(out_json.read_text())
    api = gcodemag.field(str(processed["bar"]), str(BAR_MAP))
    assert data["moment"]["sum_abs_a_m2"] == pytest.approx(api.sum_abs_a_m2, rel=1e-12)
    assert data["mass"]["mass_g"] == pytest.approx(api.mass.mass_kg * 1e3, rel=1e-12)
    assert [ln["name"] for ln in data["lines"]] == ["x 4-14 mm", "z 4-14 mm"]
    assert len(data["lines"][0]["b_abs_t"]) == 21 and data["plane"]["axes"] == "xz"
    assert data["material"]["powder_per_binder_by_weight"] == 1.8
    assert "direction model coil-axis" in data["assumed"]
    from PIL import Image
    with Image.open(out_png) as im:
        assert im.format == "PNG" and im.size[0] > 1000
        # the |B| map is not blank: many colours
        import numpy as np
        assert len(np.unique(np.asarray(im.convert("RGB")).reshape(-1, 3), axis=0)) > 500


def test_two_files_side_by_side_and_svg(processed, tmp_path):
    runner = CliRunner()
    res = runner.invoke(main, ["field", str(processed["capsule"]), str(processed["capsule8"]),
                               "--pole-map", str(CAPSULE_MAP), "--pole-map",
                               str(CAPSULE_MAP.with_name("capsule-nssnnssn.toml")),
                               "--plane", "none", "-o", str(tmp_path / "c.svg")])
    assert res.exit_code == 0, res.output
    assert "net / sum" in res.output and "capsule8.mag.gcode" in res.output
    for k in (1, 2):
        assert (tmp_path / f"c-{k}.svg").read_text().lstrip().startswith("<?xml")


@pytest.mark.parametrize("args, message", [
    (["missing.gcode"], "no such file"),
    (["{bar}", "--model", "sideways"], "choose coil-axis, travel or axis"),
    (["{bar}", "--model", "axis=[0,0,0]"], "not all zero"),
    (["{bar}", "--frame", "x,z,y"], "mirror image"),
    (["{bar}", "--line", "1,2:3,4,5"], "not a point"),
    (["{bar}", "--plane", "xx"], "two different axes"),
    (["{bar}", "--point", "1,2"], "not a point"),
    (["{bar}", "-o", "{tmp}/f.jpg"], "must end in .png or .svg"),
    (["{bar}", "{bar}", "--pole-map", "{map}", "--pole-map", "{map}", "--pole-map", "{map}"],
     "once per file"),
    (["{bar}", "--profile", "{tmp}/bad.toml"], "alignment_r = 2: must have maximum of 1"),
    (["{tmp}/empty.gcode"], "lays no material"),
    (["{bar}", "--json", "{bar}"], "would overwrite"),
])
def test_bad_input_is_a_message_and_exit_2(processed, tmp_path, args, message):
    (tmp_path / "bad.toml").write_text('[profile]\nname = "bad"\nextends = "sandraw-s180"\n'
                                       '[material]\nalignment_r = 2\n')
    (tmp_path / "empty.gcode").write_text("G21\nG90\nG0 X1 Y1\n")
    args = [a.format(bar=processed["bar"], tmp=tmp_path, map=BAR_MAP) for a in args]
    run = gcodemag_cli("field", *args, check=False)
    assert run.returncode == 2, (run.stdout, run.stderr)
    assert message in run.stderr, run.stderr
    assert "Traceback" not in run.stderr + run.stdout
