"""Real slicer files from samples/: byte preservation, E preserved, every piece with its target
polarity (checked by an independent reader, tests/core/oracle.py), coil off at the end."""

from __future__ import annotations

import pathlib
import re

import numpy as np
import pytest

import gcodemag
from gcodemag.polemap import load_pole_map
from gcodemag.gcode.header import MARK
from gcodemag.gcode.marks import is_marked
from gcodemag.profiles import load_profile


from .oracle import CORPUS, SAMPLES, points_along, walk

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


def _split_check(inp: list[str], out: list[str]) -> tuple[int, int]:
    """Every input line comes out identical, except extrusion moves replaced by their pieces: the
    first piece ends in "; gcodemag-split 1/n of: <the original line>", the others follow.

    Returns (split moves, lines added).
    """
    kept = [ln for ln in out if not is_marked(ln)]
    j = 0
    splits = 0
    for k, line in enumerate(inp):
        if kept[j] == line:
            j += 1
            continue
        m = re.search(r" ; gcodemag-split 1/(\d+) of: (.*)$", kept[j].rstrip("\r\n"))
        assert m and m.group(2) == line.rstrip("\r\n"), f"line {k + 1} changed: {line!r}"
        n = int(m.group(1))
        assert n >= 2
        for q in range(2, n + 1):
            assert re.match(r"G[0123] .* ; gcodemag-split %d/%d$" % (q, n), kept[j + q - 1].rstrip())
        j += n
        splits += 1
    assert j == len(kept)
    return splits, len(kept) - len(inp)


@pytest.mark.parametrize("name,map_path", CASES, ids=[c[0] + ":" + c[1].stem for c in CASES])
def test_sample_realises_map(tmp_path, name, map_path):
    src = (CORPUS / name[7:]) if name.startswith("corpus/") else SAMPLES / name
    out = tmp_path / "out.gcode"
    profile = load_profile()
    summary = gcodemag.process(str(src), str(map_path), output=str(out))
    inp_text = src.read_text()
    out_text = out.read_text()
    assert out_text.count(MARK) >= 2

    # 1. byte preservation (lines kept identical, except split moves)
    runs, added = _split_check(inp_text.splitlines(keepends=True), out_text.splitlines(keepends=True))
    assert added == summary.pieces_added
    assert runs == summary.split_moves

    # 2. E and length preserved
    coil = _coil(profile)
    pin = list(walk(inp_text, coil))
    pout = list(walk(out_text, coil))
    e_in = sum(p[2] for p in pin)
    e_out = sum(p[2] for p in pout)
    assert e_out == pytest.approx(e_in, rel=1e-6, abs=1e-3)

    # 3. each piece deposited with its target polarity (independent evaluation of the map)
    pmap = load_pole_map(map_path).translated(np.array(summary.frame_offset_mm))
    good = total = 0.0
    for start, end, de, state, arc, no in pout:
        pts = np.array(points_along(start, end, arc, [0.5]))
        target = pmap.polarity_at(pts)[0]
        total += de
        if target == state:
            good += de
    fidelity = good / total
    assert fidelity >= 0.999, f"{name}: fidelity {fidelity:.5f}"

    # 4. the coil is off after the last extrusion and at the end
    last_ext = max(no for *_, no in pout)
    lines = out_text.splitlines()
    off = coil["off"][-1]
    after = [ln for ln in lines[last_ext:] if is_marked(ln)]
    if pout[-1][3] != "off":  # the coil was on for the last bead: the next coil line is an off
        assert after and after[0].startswith(off), "coil not switched off after the last extrusion"
    assert not any(ln.startswith(tuple(coil["N"] + coil["S"])) for ln in after)
    coil_lines = [ln for ln in lines if is_marked(ln) and not ln.startswith(";")]
    assert coil_lines[-1].startswith(off)


@pytest.mark.parametrize("name,map_path", CASES[:3], ids=[c[0] for c in CASES[:3]])
def test_reprocess_is_stable(tmp_path, name, map_path):
    src = SAMPLES / name
    once = tmp_path / "once.gcode"
    twice = tmp_path / "twice.gcode"
    gcodemag.process(str(src), str(map_path), output=str(once))
    gcodemag.process(str(once), str(map_path), output=str(twice), reprocess=True)
    assert once.read_bytes() == twice.read_bytes()


def test_capsule_domains_along_z(tmp_path):
    """The capsule's lower half is S-N-N-S and the upper half N-S-S-N from bottom to top."""
    out = tmp_path / "c.gcode"
    gcodemag.process(str(SAMPLES / "prusaslicer_capsule.gcode"), str(CAPSULE), output=str(out))
    coil = _coil(load_profile())
    seq = []
    for start, end, de, state, arc, no in walk(out.read_text(), coil):
        if start[2] < 0.1 or state == "off":
            continue
        if not seq or seq[-1] != state:
            seq.append(state)
    assert "".join(s for s in seq) == "SNSNSN"  # S N (N) S | N S (S) N, merged runs
