"""check fails loudly: a domain never realised, a small domain's loss hidden in the average, and the
profile the file was processed for (from its header). All on real processed samples."""

import json
import math
import pathlib
import re

import pytest
from click.testing import CliRunner

import gcodemag
from gcodemag.cli import main
from gcodemag.sim import check

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
BAR = SAMPLES / "prusaslicer_bar.gcode"
BAR_MAP = SAMPLES / "bar-snns.toml"
TIP_MAP = BAR_MAP.read_text() + """
[[region]]
name = "tip"
box = { min = [19, 0, 0], max = [20, 5, 2] }
polarity = "N"
"""


def run_check(*args):
    return CliRunner().invoke(main, ["check", *map(str, args)])


def processed(tmp_path, pole_map=BAR_MAP, **kw) -> list[str]:
    out = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(BAR), pole_map, output=str(out), jobs=1, **kw)
    return out.read_text().splitlines(keepends=True)


def write(tmp_path, name, lines) -> pathlib.Path:
    p = tmp_path / name
    p.write_text("".join(lines))
    return p


# -- a domain never realised -------------------------------------------------------------------------
def test_a_deleted_coil_toggle_fails_naming_the_missing_domain(tmp_path):
    lines = processed(tmp_path)
    toggles = [i for i, raw in enumerate(lines) if raw.startswith("M3 S255 ; gcodemag: N")]
    k = toggles[len(toggles) // 2]
    assert 'region "bar", stripe' in lines[k]
    domain = lines[k].split("; gcodemag: ", 1)[1].strip()      # e.g. N, region "bar", stripe 2/4
    cut = write(tmp_path, "cut.gcode", lines[:k] + lines[k + 1:])
    js = tmp_path / "cut.json"
    r = run_check(cut, "--pole-map", BAR_MAP, "--json", js)
    assert r.exit_code == 1, r.output
    # the move after the deleted line now has its line number
    at = rf"{re.escape(domain)} at lines? {k + 1}\b"
    assert re.search(rf"missing domain: {at}", r.output), r.output
    assert re.search(rf"\[FAIL\] 1 domain\(s\) the part reaches never realised: {at}", r.output)
    s = json.loads(js.read_text())["summary"]
    assert s["missing_domains"]["count"] == 1
    assert s["missing_domains"]["listed"][0]["domain"] == domain
    assert s["missing_domains"]["listed"][0]["first_line"] == k + 1
    limits = {x["name"]: x for x in json.loads(js.read_text())["limits"]}
    assert not limits["missing_domains"]["ok"] and limits["missing_domains"]["value"] == 1


def test_the_intact_file_has_every_domain_and_passes(tmp_path):
    p = write(tmp_path, "ok.gcode", processed(tmp_path))
    js = tmp_path / "ok.json"
    r = run_check(p, "--pole-map", BAR_MAP, "--json", js)
    assert r.exit_code == 0, r.output
    assert "[PASS] every domain the part reaches is realised" in r.output
    s = json.loads(js.read_text())["summary"]
    assert s["missing_domains"] == {"count": 0, "listed": []}
    # the default (skirt, purge) and the four stripes, each laid entirely with its polarity
    assert [d["domain"] for d in s["domains"]] == ["off, default"] + [
        f'{p}, region "bar", stripe {i}/4' for i, p in enumerate("SNNS", 1)]
    assert all(d["correct_mm"] == pytest.approx(d["target_mm"], rel=1e-12) for d in s["domains"])


def test_an_unprocessed_file_misses_every_magnetised_domain(tmp_path):
    r = run_check(BAR, "--pole-map", BAR_MAP)
    assert r.exit_code == 1
    assert re.search(r"\[FAIL\] \d+ domain\(s\) the part reaches never realised: [NS], region", r.output)


# -- each domain's own fidelity ----------------------------------------------------------------------
def _late_tip_toggle(lines: list[str]) -> tuple[list[str], int]:
    """Move one "tip" coil command one line later, past a piece of about 1 mm: that piece is laid S
    instead of N, the rest of the domain's run is N (so it is not missing)."""
    pos, cur = [], (0.0, 0.0)
    for raw in lines:
        if raw.startswith(("G1", "G0")):
            x, y = re.search(r"X(-?[\d.]+)", raw), re.search(r"Y(-?[\d.]+)", raw)
            cur = (float(x[1]) if x else cur[0], float(y[1]) if y else cur[1])
        pos.append(cur)
    cands = []
    for i, raw in enumerate(lines):
        if raw.startswith("M3") and 'region "tip"' in raw and " E" in lines[i + 1] \
                and " E" in lines[i + 2]:
            cands.append((abs(math.dist(pos[i - 1], pos[i + 1]) - 1.0), i))
    _, i = min(cands)
    return lines[:i] + [lines[i + 1], lines[i]] + lines[i + 2:], i


def test_a_small_domain_cannot_hide_its_loss_in_the_average(tmp_path):
    tip_map = tmp_path / "tip.toml"
    tip_map.write_text(TIP_MAP)
    late, _ = _late_tip_toggle(processed(tmp_path, tip_map))
    path = write(tmp_path, "late.gcode", late)
    rep = check(str(path), tip_map)
    lim = {x.name: x for x in rep.limits}
    assert lim["min_fidelity_r"].ok, lim["min_fidelity_r"].text          # the average passes
    assert lim["missing_domains"].ok
    assert not lim["min_domain_fidelity_r"].ok and not rep.ok
    assert 'N, region "tip"' in lim["min_domain_fidelity_r"].text
    doms = {d["domain"]: d for d in rep.summary["domains"]}
    assert doms['N, region "tip"']["fidelity_r"] < 0.999
    assert all(d["fidelity_r"] == pytest.approx(1.0, abs=1e-12) for k, d in doms.items()
               if k != 'N, region "tip"')
    r = run_check(path, "--pole-map", tip_map)
    assert r.exit_code == 1
    assert '[FAIL] worst domain fidelity' in r.output and '(N, region "tip")' in r.output
    tip = doms['N, region "tip"']
    assert (f'  domain N, region "tip": fidelity {tip["fidelity_r"]:.5f} '
            f'({tip["target_mm"] - tip["correct_mm"]:.2f} of {tip["target_mm"]:.1f} mm wrong)') in r.output


# -- the profile named in the header -----------------------------------------------------------------
CALIBRATION_PROFILE = """[profile]
name = "my-s180"
extends = "sandraw-s180"
description = "the coil wired the other way round: n and s swapped"

[coil]
n = ["M4 S{duty}"]
s = ["M3 S{duty}"]
"""


def test_check_uses_the_header_profile_and_fails_clearly_when_it_moved(tmp_path):
    prof = tmp_path / "my-s180.toml"
    prof.write_text(CALIBRATION_PROFILE)
    out = tmp_path / "bar.mag.gcode"
    gcodemag.process(str(BAR), SAMPLES / "bar-halves.toml", profile=str(prof), output=str(out), jobs=1)
    assert f"; profile {prof.resolve()};" in out.read_text()
    r = run_check(out, "--pole-map", SAMPLES / "bar-halves.toml")
    assert r.exit_code == 0, r.output
    assert "profile my-s180 (sync stop, from the file's header)" in r.output
    assert "fidelity 1.00000" in r.output
    # Another profile given explicitly wins (and reads every N as S here).
    r = run_check(out, "--pole-map", SAMPLES / "bar-halves.toml", "--profile", "sandraw-s180")
    assert r.exit_code == 1 and "profile sandraw-s180 (sync stop)" in r.output
    prof.rename(tmp_path / "elsewhere.toml")
    r = run_check(out, "--pole-map", SAMPLES / "bar-halves.toml")
    assert r.exit_code == 2
    assert r.output.startswith(f"gcodemag: error: {out}:2: the file's header names profile "
                               f"'{prof.resolve()}', which cannot be loaded")
    assert "pass --profile NAME|PATH" in r.output and "Traceback" not in r.output


def test_a_file_without_a_header_uses_the_default_profile(tmp_path):
    js = tmp_path / "r.json"
    r = run_check(BAR, "--json", js)
    assert r.exit_code == 0, r.output
    assert "profile sandraw-s180 (sync stop, the default)" in r.output
    assert json.loads(js.read_text())["profile"] == {"name": "sandraw-s180", "source": "default"}
