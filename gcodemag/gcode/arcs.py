"""G2/G3 arc geometry in the XY plane (helical in Z), as Marlin and Klipper read I/J arcs."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["arc_geometry", "arc_point"]


def arc_geometry(x0, y0, x1, y1, cx, cy, clockwise: bool, turns: int = 0) -> tuple[float, float, float]:
    """(radius, start angle, signed sweep) of an XY arc; a zero sweep is a full circle."""
    r = math.hypot(x0 - cx, y0 - cy)
    a0 = math.atan2(y0 - cy, x0 - cx)
    a1 = math.atan2(y1 - cy, x1 - cx)
    sweep = a1 - a0
    if clockwise:
        if sweep >= -1e-12:
            sweep -= 2 * math.pi
        sweep -= 2 * math.pi * turns
    else:
        if sweep <= 1e-12:
            sweep += 2 * math.pi
        sweep += 2 * math.pi * turns
    return r, a0, sweep


def arc_point(cx, cy, r, a0, sweep, z0, z1, t):
    """Point(s) at fraction t of an arc (helical in Z). t may be an array."""
    a = a0 + sweep * np.asarray(t)
    z = z0 + (z1 - z0) * np.asarray(t)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.broadcast_to(z, np.shape(a))], axis=-1)
