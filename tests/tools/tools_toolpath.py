"""Reading a G-code text back as a toolpath: extrusion moves with the coil state in effect.

Used by the painted-poles tests to compare outputs along the toolpath instead of byte by byte.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gcodemag.coil import CoilMatcher
from gcodemag.gcode.moves import Kind
from gcodemag.gcode.reader import GcodeReader
from gcodemag.gcode.features import NON_OBJECT_FEATURES
from gcodemag.profiles import load_profile

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
TWO_TOOL = ("prusaslicer_bar_2tool", "prusaslicer_capsule_2tool", "cura_bar_2tool",
            "cura_capsule_2tool")


def sample_lines(name: str) -> list[str]:
    with open(SAMPLES / f"{name}.gcode", encoding="utf-8", newline="") as f:
        return f.readlines()


def read_moves(lines: list[str]) -> tuple[np.ndarray, list[str]]:
    """All move records of a text (one chunk) and the feature names."""
    reader = GcodeReader(file="<test>")
    return reader.read_chunk(list(lines)).moves, reader.features


def is_part(moves: np.ndarray, features: list[str]) -> np.ndarray:
    """The object's extrusions: not before the first feature comment, not skirt/brim/tower/purge."""
    bad = [k for k, name in enumerate(features) if any(s in name.lower() for s in NON_OBJECT_FEATURES)]
    return (moves["kind"] == Kind.EXTRUDE) & (moves["feature"] >= 0) & ~np.isin(moves["feature"], bad)


def coil_states(lines: list[str], profile=None) -> list[str]:
    """The coil state in effect at each line (after the line), fed line by line to a CoilMatcher."""
    matcher = CoilMatcher(load_profile(profile))
    state = "off"
    out = []
    for raw in lines:
        code = raw.split(";", 1)[0]
        if code.strip() and matcher.is_candidate(code):
            ev = matcher.feed(code)
            if ev is not None:
                state = ev.polarity
        out.append(state)
    return out


def part_toolpath(lines: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """(e_mm (n,), polarity (n,) object) of the part's extrusion moves in file order."""
    moves, features = read_moves(lines)
    states = coil_states(lines)
    part = moves[is_part(moves, features)]
    pol = np.array([states[int(r["line"]) - 1] for r in part], dtype=object)
    return part["e_mm"].astype(float), pol


def agreement(a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]
              ) -> tuple[float, float]:
    """Fraction of extruded length (by E) on which two toolpaths have the same polarity, and the total E.

    The two are the same path cut into moves differently (a map splits moves at its boundaries), so
    they are compared on the cumulative-E axis.
    """
    (ea, pa), (eb, pb) = a, b
    ca, cb = np.cumsum(ea), np.cumsum(eb)
    total = float(ca[-1])
    assert abs(total - float(cb[-1])) < 1e-3 * max(total, 1.0), (total, float(cb[-1]))
    cuts = np.union1d(ca, cb)
    cuts = cuts[cuts <= total]
    starts = np.concatenate([[0.0], cuts[:-1]])
    mid = (starts + cuts) / 2.0
    ia = np.minimum(np.searchsorted(ca, mid), len(ca) - 1)
    ib = np.minimum(np.searchsorted(cb, mid), len(cb) - 1)
    same = pa[ia] == pb[ib]
    return float(np.sum((cuts - starts)[same]) / total), total
