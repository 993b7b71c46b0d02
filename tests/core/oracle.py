"""An independent reading of processed G-code for the tests.

Deliberately written apart from gcodemag's reader and splitter (regular expressions, plain floats): it
walks the output, tracks position, E and the coil state from the profile's command lines, and gives
every extruded piece with the coil state in effect. Tests then evaluate the pole map at points inside
each piece and compare.
"""

from __future__ import annotations

import math
import re

WORD = re.compile(r"([A-Z])([-+]?(?:\d+\.?\d*|\.\d+))")


def walk(text: str, coil_lines: dict[str, list[str]]):
    """Yield (start (x,y,z), end (x,y,z), e_mm, coil_state, arc or None, line_no) for extrusion pieces.

    coil_lines: polarity -> list of the exact command lines (the state changes on the last one).
    """
    last = {pol: cmds[-1].upper() for pol, cmds in coil_lines.items()}
    state = "off"
    x = y = z = e = 0.0
    rel = rel_e = False
    e_forced = None
    for no, raw in enumerate(text.splitlines(), 1):
        code = raw.split(";", 1)[0].strip().upper()
        if not code:
            continue
        for pol, cmd in last.items():
            if code == cmd:
                state = pol
        head = code.split()[0]
        if head in ("G90", "G91"):
            rel = head == "G91"
            if e_forced is None:
                rel_e = rel
        elif head == "M82":
            rel_e, e_forced = False, False
        elif head == "M83":
            rel_e, e_forced = True, True
        elif head == "G92":
            w = dict(WORD.findall(code[3:]))
            if "E" in w:
                e = float(w["E"])
        if head not in ("G0", "G1", "G2", "G3"):
            continue
        w = dict(WORD.findall(code[len(head):]))
        nx = (x + float(w["X"]) if rel else float(w["X"])) if "X" in w else x
        ny = (y + float(w["Y"]) if rel else float(w["Y"])) if "Y" in w else y
        nz = (z + float(w["Z"]) if rel else float(w["Z"])) if "Z" in w else z
        ne = (e + float(w["E"]) if rel_e else float(w["E"])) if "E" in w else e
        de = ne - e
        arc = None
        if head in ("G2", "G3"):
            arc = (x + float(w.get("I", 0)), y + float(w.get("J", 0)), head == "G2")
        if de > 0 and (nx, ny, nz) != (x, y, z):
            yield (x, y, z), (nx, ny, nz), de, state, arc, no
        x, y, z, e = nx, ny, nz, ne


def points_along(start, end, arc, fractions):
    """Points at the given fractions of a piece (straight or arc)."""
    out = []
    if arc is None:
        for f in fractions:
            out.append(tuple(s + (t - s) * f for s, t in zip(start, end)))
        return out
    cx, cy, cw = arc
    a0 = math.atan2(start[1] - cy, start[0] - cx)
    a1 = math.atan2(end[1] - cy, end[0] - cx)
    r = math.hypot(start[0] - cx, start[1] - cy)
    sweep = a1 - a0
    if cw and sweep >= 0:
        sweep -= 2 * math.pi
    if not cw and sweep <= 0:
        sweep += 2 * math.pi
    for f in fractions:
        a = a0 + sweep * f
        out.append((cx + r * math.cos(a), cy + r * math.sin(a), start[2] + (end[2] - start[2]) * f))
    return out


import pathlib  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
CORPUS = ROOT / "tests" / "corpus"  # copied from the shared corpus, with its README (licences)
