"""Poles painted in the slicer: tools (extruders) -> polarity.

A two-extruder slice of a one-nozzle part is a painted pole map: ``--poles-from-tools "T0=N,T1=S"``
gives each tool's extrusions that polarity. This module parses that mapping.
"""

from __future__ import annotations

import re

from .errors import InputError

__all__ = ["parse_tool_poles"]

_ITEM = re.compile(r"\s*[Tt](\d+)\s*=\s*(\S+)\s*\Z")


def parse_tool_poles(text: str) -> tuple[tuple[int, str], ...]:
    """``"T0=N,T1=S[,T2=off]"`` -> ((0, "N"), (1, "S"), (2, "off")).

    >>> parse_tool_poles("T0=N, T1=S")
    ((0, 'N'), (1, 'S'))
    """
    if not text or not text.strip():
        raise InputError("--poles-from-tools needs a mapping such as \"T0=N,T1=S\"")
    out: dict[int, str] = {}
    for item in text.split(","):
        m = _ITEM.match(item)
        if not m:
            raise InputError(f"--poles-from-tools: cannot read {item.strip()!r}; write TOOL=POLARITY "
                             "such as T0=N")
        tool, pol = int(m.group(1)), m.group(2)
        norm = {"n": "N", "s": "S", "off": "off", "-": "off"}.get(pol.lower())
        if norm is None:
            raise InputError(f"--poles-from-tools: T{tool}={pol}: polarity must be N, S or off")
        if tool in out:
            raise InputError(f"--poles-from-tools: T{tool} is given twice")
        out[tool] = norm
    return tuple(sorted(out.items()))
