"""Real slicer files from samples/: byte preservation, E preserved, every piece with its target
polarity (checked by an independent reader, tests/core/oracle.py), coil off at the end."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

import gcodemag

from .oracle import CORPUS, SAMPLES, is_inserted, points_at, read_moves, split_check

BAR = SAMPLES / "bar-snns.toml"
CAPSULE = SAMPLES / "capsule-nssn-snns.toml"
CAPSULE8 = SAMPLES / "capsule-nssnnssn.toml"

CASES = [(p.name, BAR if "bar" in p.name else CAPSULE) for p in sorted(SAMPLES.glob("*.gcode"))
         if "2tool" not in p.name]
CASES.append(("prusaslicer_capsule_vase.gcode", CAPSULE8))
# Real files from slicers Debian lacks (OrcaSlicer and BambuStudio arcs, Cura 5, ideaMaker,
# FullControl), against stripes across the bed: arcs are split into sub-arcs.
BED = pathlib.Path(__file__).parent / "golden" / "bed_stripes.toml"
CASES += [("corpus/" + p.name, BED) for p in sorted(CORPUS.glob("*.gcode"))]


def _coil(profile):
    return {p: list(profile.coil_commands(p)) for p in ("N", "S", "off")}


@pytest.mark.parametrize("name,map_path", CASES, ids=[c[0] + ":" + c[1].stem for c in CASES])
def test_sample_realises_map(processed, name, map_path):
    src = (CORPUS / name[7:]) if name.startswith("corpus/") else SAMPLES / name
    profile = gcodemag.load_profile()
    out, summary, _ = processed(src, map_path)
    inp_text = src.read_text()
    out_text = out.read_text()
    assert out_text.count("; gcodemag") >= 2

    # 1. byte preservation (lines kept identical, except split moves)
    runs, added = split_check(inp_text.splitlines(keepends=True),
                              out_text.splitlines(keepends=True))
    assert added == summary.pieces_added
    assert runs == summary.split_moves

    # 2. E and length preserved
    coil = _coil(profile)
    pin = read_moves(inp_text, coil)
    pout = read_moves(out_text, coil)
    pin, pout = pin.take(pin.extruding), pout.take(pout.extruding)
    assert pout.de.sum() == pytest.approx(pin.de.sum(), rel=1e-6, abs=1e-3)

    # 3. each piece deposited with its target polarity (independent evaluation of the map), the
    # map evaluated once for all piece midpoints
    pmap = gcodemag.load_pole_map(map_path).translated(np.array(summary.frame_offset_mm))
    target = pmap.polarity_at(points_at(pout, 0.5))
    fidelity = pout.de[target == pout.state].sum() / pout.de.sum()
    assert fidelity >= 0.999, f"{name}: fidelity {fidelity:.5f}"

    # 4. the coil is off after the last extrusion and at the end
    last_ext = int(pout.line_no.max())
    lines = out_text.splitlines()
    off = coil["off"][-1]
    after = [ln for ln in lines[last_ext:] if is_inserted(ln)]
    if pout.state[-1] != "off":  # the coil was on for the last bead: the next coil line is an off
        assert after and after[0].startswith(off), "coil not switched off after the last extrusion"
    assert not any(ln.startswith(tuple(coil["N"] + coil["S"])) for ln in after)
    coil_lines = [ln for ln in lines if is_inserted(ln) and not ln.startswith(";")]
    assert coil_lines[-1].startswith(off)


@pytest.mark.parametrize("name,map_path", CASES[:3], ids=[c[0] for c in CASES[:3]])
def test_reprocess_is_stable(tmp_path, processed, name, map_path):
    src = SAMPLES / name
    once = processed(src, map_path).path
    twice = tmp_path / "twice.gcode"
    gcodemag.process(str(once), str(map_path), output=str(twice), reprocess=True)
    assert once.read_bytes() == twice.read_bytes()


def test_capsule_domains_along_z(processed):
    """The capsule's lower half is S-N-N-S and the upper half N-S-S-N from bottom to top."""
    out = processed(SAMPLES / "prusaslicer_capsule.gcode", CAPSULE).path
    mv = read_moves(out.read_text(), _coil(gcodemag.load_profile()))
    mv = mv.take(mv.extruding & (mv.start[:, 2] >= 0.1) & (mv.state != "off"))
    seq = [s for k, s in enumerate(mv.state) if k == 0 or mv.state[k - 1] != s]
    assert "".join(s for s in seq) == "SNSNSN"  # S N (N) S | N S (S) N, merged runs
