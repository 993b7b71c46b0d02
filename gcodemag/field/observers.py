"""Where B is evaluated: lines, planes and points in the part frame (mm, origin at the part's centre).

Defaults are the paper's (§III-B): two lines 4-14 mm from the centre along x and along z, and the
xz plane through the centre (50 x 50 mm for the bar; at least 2.5 times the part's size).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["Line", "Plane", "default_lines", "default_plane", "parse_line", "parse_plane", "parse_point"]

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_AX = {"x": 0, "y": 1, "z": 2}
MAX_POINTS = 2_000_000


@dataclass(frozen=True)
class Line:
    name: str
    start_mm: tuple[float, float, float]
    end_mm: tuple[float, float, float]
    n: int = 21

    def points(self) -> np.ndarray:
        t = np.linspace(0.0, 1.0, self.n)[:, None]
        a, b = np.asarray(self.start_mm), np.asarray(self.end_mm)
        return a + t * (b - a)

    def distance_mm(self) -> np.ndarray:
        """Distance of each point from the part's centre (the profiles' horizontal axis)."""
        return np.linalg.norm(self.points(), axis=1)


@dataclass(frozen=True)
class Plane:
    axes: str            # two of x, y, z: the plane's horizontal and vertical axes
    side_mm: float
    n: int = 25
    offset_mm: float = 0.0   # along the third axis

    @property
    def name(self) -> str:
        return f"{self.axes} plane {self.side_mm:g} x {self.side_mm:g} mm"

    def grid(self) -> tuple[np.ndarray, np.ndarray]:
        u = np.linspace(-self.side_mm / 2, self.side_mm / 2, self.n)
        return u, u

    def points(self) -> np.ndarray:
        u, v = self.grid()
        uu, vv = np.meshgrid(u, v, indexing="xy")    # rows: v, columns: u
        p = np.zeros((uu.size, 3))
        p[:, _AX[self.axes[0]]] = uu.ravel()
        p[:, _AX[self.axes[1]]] = vv.ravel()
        third = ({0, 1, 2} - {_AX[self.axes[0]], _AX[self.axes[1]]}).pop()
        p[:, third] = self.offset_mm
        return p


def default_lines() -> list[Line]:
    return [Line("x 4-14 mm", (4.0, 0.0, 0.0), (14.0, 0.0, 0.0)),
            Line("z 4-14 mm", (0.0, 0.0, 4.0), (0.0, 0.0, 14.0))]


def default_plane(size_mm: float) -> Plane:
    side = max(50.0, math.ceil(2.5 * size_mm / 10.0) * 10.0)
    return Plane("xz", side, 25)


def _vec(text: str, what: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3 or not all(re.fullmatch(_NUM, p.strip()) for p in parts):
        raise InputError(f"{what}: {text!r} is not a point X,Y,Z (mm)")
    return tuple(float(p) for p in parts)


def parse_line(spec: "str | Line") -> Line:
    """``X0,Y0,Z0:X1,Y1,Z1[:N]`` (mm from the part's centre; N points, default 21)."""
    if isinstance(spec, Line):
        return spec
    parts = str(spec).strip().split(":")
    if len(parts) not in (2, 3):
        raise InputError(f"--line {spec!r}: give X0,Y0,Z0:X1,Y1,Z1 or X0,Y0,Z0:X1,Y1,Z1:N")
    a, b = _vec(parts[0], "--line"), _vec(parts[1], "--line")
    n = _count(parts[2], "--line", 2) if len(parts) == 3 else 21
    return Line(str(spec).strip(), a, b, n)


def parse_plane(spec: "str | Plane") -> Plane:
    """``AXES[:SIDE[:N[:OFFSET]]]``, e.g. ``xz``, ``xy:30:41`` (side in mm, N x N points)."""
    if isinstance(spec, Plane):
        return spec
    parts = str(spec).strip().lower().split(":")
    axes = parts[0]
    if len(axes) != 2 or axes[0] == axes[1] or not set(axes) <= set("xyz"):
        raise InputError(f"--plane {spec!r}: start with two different axes (xy, xz or yz)")
    side = 50.0
    if len(parts) > 1:
        if not re.fullmatch(_NUM, parts[1]) or not 0 < float(parts[1]) < 1e5:
            raise InputError(f"--plane {spec!r}: the side must be a positive number of mm")
        side = float(parts[1])
    n = _count(parts[2], "--plane", 2) if len(parts) > 2 else 25
    off = 0.0
    if len(parts) > 3:
        if not re.fullmatch(_NUM, parts[3]):
            raise InputError(f"--plane {spec!r}: the offset must be a number of mm")
        off = float(parts[3])
    if len(parts) > 4:
        raise InputError(f"--plane {spec!r}: give AXES[:SIDE[:N[:OFFSET]]]")
    if n * n > MAX_POINTS:
        raise InputError(f"--plane {spec!r}: {n} x {n} points is more than {MAX_POINTS}")
    return Plane(axes, side, n, off)


def parse_point(spec) -> tuple[float, float, float]:
    if isinstance(spec, (tuple, list)) and len(spec) == 3:
        return tuple(float(v) for v in spec)
    return _vec(str(spec), "--point")


def _count(text: str, what: str, least: int) -> int:
    if not re.fullmatch(r"\d+", text.strip()) or not least <= int(text) <= MAX_POINTS:
        raise InputError(f"{what}: the number of points must be a whole number >= {least}")
    return int(text)
