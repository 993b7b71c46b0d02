"""Which way a bead is magnetised (the direction models) and the printer -> part frame change.

None of the models is settled (MAGNETICS.md "Models of a bead's magnetisation direction"):

- ``coil-axis`` (default): M = s z in the printer frame, s = +1 N, -1 S (the coil's field at the nozzle);
- ``travel``: M = s t, t the bead's direction of travel (Kim et al., Nature 558, 2018);
- ``axis=[x,y,z]``: M = s a for a fixed axis a, given in the part frame (e.g. the paper's +-y).

A calibration print tells the first two apart: two parallel lines, same polarity, opposite travel.

``tilt_deg`` tilts ``coil-axis`` towards the travel direction: a bead trailing the nozzle sits off the
coil's axis, where the field below the coil leans back in towards the axis (2-9 degrees within about
5 mm of it, MAGNETICS.md "Coil footprint"), i.e. forward along the travel.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["DirectionModel", "parse_model", "parse_frame", "MODELS"]

MODELS = ("coil-axis", "travel", "axis=[x,y,z]")
_AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class DirectionModel:
    kind: str                                 # "coil-axis", "travel" or "axis"
    axis: tuple[float, float, float] | None = None   # unit vector in the part frame (kind "axis")
    tilt_deg: float = 0.0                     # coil-axis only: towards the direction of travel

    @property
    def name(self) -> str:
        if self.kind == "axis":
            return "axis=[" + ",".join(f"{v:g}" for v in self.axis) + "]"
        if self.tilt_deg:
            return f"{self.kind}, tilted {self.tilt_deg:g} deg towards the travel"
        return self.kind

    def directions(self, axis_l: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """Unit magnetisation directions (n, 3) in the printer frame, before the polarity sign.

        ``frame``: the 3x3 printer -> part rotation (a part-frame axis goes back through its
        transpose)."""
        n = len(axis_l)
        if self.kind == "travel":
            return axis_l
        if self.kind == "coil-axis":
            v = np.array([0.0, 0.0, 1.0])
            if self.tilt_deg:
                a = np.radians(self.tilt_deg)
                d = np.cos(a) * v + np.sin(a) * axis_l
                return d / np.linalg.norm(d, axis=1)[:, None]
        else:
            v = frame.T @ np.asarray(self.axis, dtype=float)
        return np.broadcast_to(v, (n, 3))


def parse_model(spec: "str | DirectionModel | None", tilt_deg: float = 0.0) -> DirectionModel:
    """``coil-axis``, ``travel``, or ``axis=[x,y,z]`` (brackets optional; also ``axis=y``, ``axis=-z``)."""
    if isinstance(spec, DirectionModel):
        return spec
    text = (spec or "coil-axis").strip().lower().replace(" ", "")
    if tilt_deg and text not in ("coil-axis", "coil", "z"):
        raise InputError("--tilt-deg applies to the coil-axis model only")
    if not (np.isfinite(tilt_deg) and -90 <= tilt_deg <= 90):
        raise InputError(f"--tilt-deg must be between -90 and 90, not {tilt_deg!r}")
    if text in ("coil-axis", "coil", "z"):
        return DirectionModel("coil-axis", tilt_deg=float(tilt_deg))
    if text == "travel":
        return DirectionModel("travel")
    m = re.fullmatch(r"axis=\[?([^\]]*)\]?", text)
    if m:
        body = m.group(1)
        named = re.fullmatch(r"([+-]?)([xyz])", body)
        if named:
            v = [0.0, 0.0, 0.0]
            v[_AXES[named.group(2)]] = -1.0 if named.group(1) == "-" else 1.0
        else:
            try:
                v = [float(p) for p in body.split(",")]
            except ValueError:
                v = []
        a = np.asarray(v, dtype=float)
        if len(a) == 3 and np.all(np.isfinite(a)) and np.linalg.norm(a) > 0:
            a = a / np.linalg.norm(a)
            return DirectionModel("axis", tuple(float(x) for x in a))
        raise InputError(f"--model {spec!r}: the axis must be three numbers, not all zero, "
                         "e.g. axis=[0,1,0] or axis=y")
    raise InputError(f"--model {spec!r}: choose coil-axis, travel or axis=[x,y,z]")


def parse_frame(spec: "str | None") -> np.ndarray:
    """The printer -> part rotation from ``"x,y,z"``-style text: each part axis as a signed
    printer axis, e.g. ``"x,-z,y"`` (part y = printer -z, part z = printer y). Must be a rotation."""
    text = (spec or "x,y,z").strip().lower().replace(" ", "")
    parts = text.split(",")
    rot = np.zeros((3, 3))
    if len(parts) != 3:
        raise InputError(f"--frame {spec!r}: give three signed printer axes, e.g. x,-z,y")
    for i, p in enumerate(parts):
        m = re.fullmatch(r"([+-]?)([xyz])", p)
        if not m:
            raise InputError(f"--frame {spec!r}: {p!r} is not a signed axis (x, -y, +z, ...)")
        rot[i, _AXES[m.group(2)]] = -1.0 if m.group(1) == "-" else 1.0
    det = np.linalg.det(rot)
    if abs(det) < 0.5:
        raise InputError(f"--frame {spec!r}: an axis is used twice")
    if det < 0:
        raise InputError(f"--frame {spec!r} is a mirror image, not a rotation (flip one sign)")
    return rot
