"""Done-when figure of issue 10: every shipped sample with its map, and every corpus file with the
bed-stripe map, processed by `process`, realises its map with fidelity >= 0.99999 as `check`'s own
placement sees it (top and bottom layers included)."""

from __future__ import annotations

import pathlib

import pytest

from gcodemag.sim import check

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
CORPUS = ROOT / "tests" / "corpus"
BED = ROOT / "tests" / "core" / "golden" / "bed_stripes.toml"
BAR = SAMPLES / "bar-snns.toml"
CAPSULE = SAMPLES / "capsule-nssn-snns.toml"
CAPSULE8 = SAMPLES / "capsule-nssnnssn.toml"

# which map goes with which file: as in tests/core/test_samples.py
CASES = [(p, BAR if "bar" in p.name else CAPSULE) for p in sorted(SAMPLES.glob("*.gcode"))
         if "2tool" not in p.name]
CASES.append((SAMPLES / "prusaslicer_capsule_vase.gcode", CAPSULE8))
CASES += [(p, BED) for p in sorted(CORPUS.glob("*.gcode"))]

#: The bars' top layer lies in the box's max-z face and the corpus layers at z = 3 and 5 in the band
#: cylinder's cap planes: the cases where the splitter once left moves crossing a stripe edge whole
#: (issue 10), and this check, which shares no code with it, caught them.
MIN_FIDELITY = 0.99999


def _param(src, pmap):
    return pytest.param(src, pmap, id=f"{src.name}:{pmap.stem}")


@pytest.mark.parametrize("src,pmap", [_param(s, m) for s, m in CASES])
def test_processed_file_realises_its_map(processed, src, pmap):
    out = processed(src, pmap).path   # the run tests/core/test_samples.py reads too
    report = check(str(out), str(pmap), min_fidelity=MIN_FIDELITY)
    s = report.summary
    assert s["fidelity_r"] >= MIN_FIDELITY, (s["fidelity_r"], s["worst_moves"][:3])
