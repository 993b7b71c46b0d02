"""Colours shared by every picture (PNG, SVG, GLB, HTML), so they all read the same way."""

from __future__ import annotations

from ..errors import InputError

__all__ = ["PALETTES", "palette", "hex_to_rgb"]

#: polarity -> colour, plus the mismatch highlight and the map's boundary lines.
#: "colorblind" is Okabe-Ito (orange / blue / grey), safe for the common colour-vision deficiencies.
PALETTES: dict[str, dict[str, str]] = {
    "default": {"N": "#d62728", "S": "#1f5fd6", "off": "#9a9a9a", "mismatch": "#ffd400",
                "boundary": "#1a1a1a", "travel": "#6a6a6a"},
    "colorblind": {"N": "#e69f00", "S": "#0072b2", "off": "#999999", "mismatch": "#cc79a7",
                   "boundary": "#1a1a1a", "travel": "#6a6a6a"},
}


def palette(name: str | None) -> dict[str, str]:
    """The palette called ``name`` (``None``: default)."""
    key = name or "default"
    if key not in PALETTES:
        raise InputError(f"unknown palette {name!r}; choose one of {', '.join(PALETTES)}")
    return PALETTES[key]


def hex_to_rgb(colour: str) -> tuple[int, int, int]:
    """'#rrggbb' -> (r, g, b) in 0..255."""
    c = colour.lstrip("#")
    return int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16)
