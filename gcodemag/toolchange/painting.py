"""Painted poles: ``--poles-from-tools "T0=N,T1=S"`` gives each tool's extrusions a polarity.

A two-extruder slice of a one-nozzle part is a pole map painted in the slicer. Each tool becomes a
domain of its own, after the map's; where no map region applies, a move takes its tool's domain
(the map, if given, overrides the tools in its regions). Skirt, brim, purge and the start G-code stay
at the map's default. :func:`parse_tool_poles` reads the mapping; :class:`ToolPainter` paints.
"""

from __future__ import annotations

import re
from typing import Iterator

import numpy as np

from ..errors import InputError
from ..gcode.features import NON_OBJECT_FEATURES
from ..gcode.reader import marks_features
from ..split import joined

__all__ = ["parse_tool_poles", "ToolPainter"]

_ITEM = re.compile(r"\s*[Tt](\d+)\s*=\s*(\S*)\s*\Z")
_POLARITY = {"n": "N", "s": "S", "off": "off", "-": "off"}


def parse_tool_poles(text: str) -> tuple[tuple[int, str], ...]:
    """``"T0=N,T1=S[,T2=off]"`` -> ((0, "N"), (1, "S"), (2, "off")).

    Raises :class:`InputError` quoting the item for an empty mapping, an item that is not
    ``T<number>=<polarity>``, a tool with no polarity, a polarity other than N, S or off (``-`` is off),
    and a tool given twice.

    >>> parse_tool_poles("T0=N, T1=S")
    ((0, 'N'), (1, 'S'))
    """
    if text is None or not text.strip():
        raise InputError("--poles-from-tools needs a mapping such as \"T0=N,T1=S\"")
    out: dict[int, str] = {}
    for k, item in enumerate(text.split(",")):
        if not item.strip():
            raise InputError(f"--poles-from-tools {text!r}: item {k + 1} is empty; write "
                             "TOOL=POLARITY items separated by commas, such as \"T0=N,T1=S\"")
        m = _ITEM.match(item)
        if not m:
            raise InputError(f"--poles-from-tools: cannot read {item.strip()!r}; write TOOL=POLARITY "
                             "such as T0=N (tools are T0, T1, ...)")
        tool, pol = int(m.group(1)), m.group(2)
        if not pol:
            raise InputError(f"--poles-from-tools: T{tool} has no polarity; give N, S or off "
                             f"(T{tool}=N)")
        norm = _POLARITY.get(pol.lower())
        if norm is None:
            raise InputError(f"--poles-from-tools: T{tool}={pol}: polarity must be N, S or off")
        if tool in out:
            raise InputError(f"--poles-from-tools: T{tool} is given twice")
        out[tool] = norm
    return tuple(sorted(out.items()))


class ToolPainter:
    """The tools' domains, numbered from ``first_domain``, and the painting of a chunk's moves.

    ``features_marked``: whether the file marks its features (``;TYPE:`` comments); None holds the
    first chunks back until that is known (:meth:`decide_features`).
    """

    def __init__(self, tool_polarity: tuple[tuple[int, str], ...], first_domain: int, *,
                 features_marked: bool | None, file: str) -> None:
        self.file = file
        self.features_marked = features_marked
        self.tool_dom: dict[int, int] = {}
        #: (polarity, label, tool) of each tool's domain, in domain order
        self.domains: list[tuple[str, str, int]] = []
        for tool, pol in tool_polarity:
            self.tool_dom[tool] = first_domain + len(self.domains)
            self.domains.append((pol, f"{pol}, painted with tool T{tool}", tool))

    def decide_features(self, chunks: Iterator[tuple[list[str], bool]]
                         ) -> Iterator[tuple[list[str], bool]]:
        """Painted poles must know whether the file marks features before painting its first
        moves: hold chunks back until the first feature comment (or the end of the file)."""
        if self.features_marked is not None:
            yield from chunks
            return
        held = []
        for item in chunks:
            held.append(item)
            if marks_features(item[0]):
                self.features_marked = True
                break
        else:
            self.features_marked = False
        yield from held
        yield from chunks

    def paint(self, ext: np.ndarray, doms: np.ndarray, splits: dict[int, list],
              features: list[str]) -> None:
        """Where no map region applies (domain 0), take the polarity of the move's tool."""
        tools = np.where(ext["tool"] < 0, 0, ext["tool"])  # firmware starts on T0
        # Skirt, brim, purge and the start G-code are printed with some tool but are not the part:
        # they stay at the map's default (the coil need not heat for them).
        marked = self.features_marked
        if marked:
            skip = [k for k, name in enumerate(features)
                    if any(w in name.lower() for w in NON_OBJECT_FEATURES)]
            not_part = np.isin(ext["feature"], skip) | (ext["feature"] < 0)
        else:
            not_part = np.zeros(len(ext), dtype=bool)
        known = np.isin(tools, list(self.tool_dom))
        need = ((doms == 0) & ~not_part) | np.isin(np.arange(len(ext)), list(splits))
        bad = np.nonzero(need & ~known)[0]
        if len(bad):
            r = ext[bad[0]]
            raise InputError(f"extrusion printed with tool T{int(tools[bad[0]])}, which "
                             "--poles-from-tools gives no polarity (add e.g. "
                             f"T{int(tools[bad[0]])}=off)", file=self.file, line=int(r["line"]))
        lut = np.zeros(max(self.tool_dom) + 1, dtype=np.int32)
        for tool, dom in self.tool_dom.items():
            lut[tool] = dom
        zero = np.nonzero((doms == 0) & ~not_part)[0]
        doms[zero] = lut[tools[zero]]
        for r, pieces in list(splits.items()):
            if not_part[r]:
                continue
            painted = [(t0, t1, dom if dom else int(lut[tools[r]])) for t0, t1, dom in pieces]
            merged = joined(painted, lambda d0, d1: d0 == d1)
            if len(merged) == 1:
                del splits[r]
                doms[r] = merged[0][2]
            else:
                splits[r] = merged
