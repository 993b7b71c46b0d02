"""Write a pole map from a few design choices (``gcodemag map new``): commented TOML a person edits.

A :class:`Design` says which shape covers the part (a box, a cylinder or a cylinder shell), how it is
cut into domains (stripes along an axis with a pattern, or two halves split by a plane, each with its
own pattern, or one polarity) and in which frame; :func:`map_text` turns it and an extent (mm) into
the TOML of the README's pole-map reference, with comments that say where every number came from.

Stripe faces along z can be snapped between layer tops (``layer_tops_mm``): a bead is classified at
the Z of its layer's top, so a face lying exactly on a layer top would give that whole layer to the
stripe above. Each face moves halfway between two layer tops, on the side that gives the layer it
cuts to the stripe holding most of that layer's thickness.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Sequence

from ..errors import MapError

__all__ = ["Design", "map_text", "snap_faces_mm"]

AXES = ("x", "y", "z")
SHAPES = ("box", "cylinder", "shell")
_LETTERS = set("NS-")


@dataclass(frozen=True)
class Design:
    """What the map should be. Patterns are strings of N, S and ``-`` (off), first letter at the
    low end of the axis."""

    shape: str = "box"
    stripes: tuple[str, str] | None = None           # (axis, pattern)
    halves: tuple[str, str, str] | None = None       # (split axis, pattern below, pattern above)
    stripe_axis: str | None = None                   # halves: the stripes' axis (default: the split's)
    polarity: str | None = None                      # one polarity for the whole shape
    frame: str = "part"
    inner_radius_mm: float | None = None             # shell only
    name: str = "part"
    comments: tuple[str, ...] = field(default=())    # put at the top of the file

    def validate(self, *, bore_to_measure: bool = False) -> None:
        """Raise :class:`MapError` on a mistake; ``bore_to_measure``: a shell's inner radius is still
        to be measured from a file."""
        if self.shape not in SHAPES:
            raise MapError(f"shape must be one of {', '.join(SHAPES)}, got {self.shape!r}")
        if self.frame not in ("part", "bed"):
            raise MapError(f"frame must be \"part\" or \"bed\", got {self.frame!r}")
        given = [k for k in ("stripes", "halves", "polarity") if getattr(self, k) is not None]
        if len(given) != 1:
            raise MapError("give exactly one of stripes, halves or polarity"
                           + (f" (got {' and '.join(given)})" if given else ""))
        axes = [self.stripes[0]] if self.stripes else []
        patterns = [self.stripes[1]] if self.stripes else []
        if self.halves:
            axes.append(self.halves[0])
            patterns += list(self.halves[1:])
        if self.stripe_axis is not None:
            axes.append(self.stripe_axis)
        for a in axes:
            if a not in AXES:
                raise MapError(f"axis must be x, y or z, got {a!r}")
        for p in patterns:
            if not p or set(p) - _LETTERS:
                raise MapError(f"pattern {p!r}: use the letters N, S and - (off), e.g. SNNS")
        if self.polarity is not None and self.polarity not in ("N", "S", "off"):
            hint = {"n": "N", "s": "S", "north": "N", "south": "S"}.get(self.polarity.lower())
            raise MapError(f"polarity must be \"N\", \"S\" or \"off\", got {self.polarity!r}"
                           + (f" (did you mean \"{hint}\"?)" if hint else ""))
        if self.shape == "shell":
            if not (self.inner_radius_mm is None and bore_to_measure) and not (self.inner_radius_mm or 0) > 0:
                raise MapError("a shell needs an inner radius > 0 mm")
        elif self.inner_radius_mm is not None:
            raise MapError("an inner radius goes with shape = shell only")


def snap_faces_mm(faces_mm: Sequence[float], layer_tops_mm: Sequence[float]) -> list[float]:
    """Move z faces between layer tops so that each layer goes to the stripe that holds most of its
    thickness (a layer cut exactly in half goes up). A face within the layers lands halfway between
    two layer tops (or half a layer above the last); faces below the bed or above the top are kept."""
    tops = sorted(layer_tops_mm)
    if not tops:
        return list(faces_mm)
    bottoms = [0.0] + tops[:-1]
    out = []
    for f in faces_mm:
        if f <= 0.0 or f >= tops[-1]:
            out.append(f)
            continue
        k = bisect.bisect_left(tops, f)            # the layer (bottoms[k], tops[k]] holding f
        b, t = bottoms[k], tops[k]
        if (f - b) > (t - f):                      # most of it lies below the face: it goes down
            nxt = tops[k + 1] if k + 1 < len(tops) else t + (t - b)
            out.append((t + nxt) / 2.0)
        else:
            out.append((b + t) / 2.0)
    return out


def _num(v: float) -> str:
    if abs(v) < 5e-7:
        return "0"
    text = f"{v:.6f}".rstrip("0").rstrip(".")
    return text


def _vec(v: Sequence[float]) -> str:
    return "[" + ", ".join(_num(x) for x in v) + "]"


def _faces(lo: float, hi: float, n: int, axis: str, layer_tops_mm, inner_ends=(False, False)) -> list[float]:
    """The n + 1 faces of n equal stripes from lo to hi; along z snapped between layer tops, the
    interior faces and those ends that lie inside the part (``inner_ends``: a half's middle)."""
    faces = [lo + (hi - lo) * k / n for k in range(n + 1)]
    if axis == "z" and layer_tops_mm:
        first = 0 if inner_ends[0] else 1
        last = n + 1 if inner_ends[1] else n
        faces[first:last] = snap_faces_mm(faces[first:last], layer_tops_mm)
    return faces


def _stripes(axis: str, pattern: str, lo: float, hi: float, layer_tops_mm,
             inner_ends=(False, False)) -> tuple[str, list[float]]:
    faces = _faces(lo, hi, len(pattern), axis, layer_tops_mm, inner_ends)
    text = f'{{ axis = "{axis}", from = {_num(faces[0])}, to = {_num(faces[-1])}, pattern = "{pattern}"'
    widths = [b - a for a, b in zip(faces, faces[1:])]
    if max(widths) - min(widths) > 1e-6:
        text += ", widths = " + _vec(widths)
    return text + " }", faces


def _shape(shape: str, lo, hi, z_range=None) -> str:
    """The shape key of a region covering [lo, hi] (box) or the cylinder inscribed in its XY box."""
    zlo, zhi = z_range if z_range is not None else (lo[2], hi[2])
    if shape == "box":
        return f"box = {{ min = {_vec([lo[0], lo[1], zlo])}, max = {_vec([hi[0], hi[1], zhi])} }}"
    cx, cy = (lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0
    r = max(hi[0] - lo[0], hi[1] - lo[1]) / 2.0
    return (f"cylinder = {{ base = {_vec([cx, cy, zlo])}, axis = [0, 0, 1], radius = {_num(r)}, "
            f"length = {_num(zhi - zlo)} }}")


def map_text(design: Design, lo_mm: Sequence[float], hi_mm: Sequence[float], *,
             layer_tops_mm: Sequence[float] = ()) -> str:
    """The TOML of ``design`` over the extent ``lo_mm``..``hi_mm`` (map coordinates, mm)."""
    design.validate()
    lo, hi = [float(v) for v in lo_mm], [float(v) for v in hi_mm]
    if len(lo) != 3 or len(hi) != 3 or not all(math.isfinite(v) for v in lo + hi):
        raise MapError("the extent needs three finite numbers at each corner")
    if not all(b > a for a, b in zip(lo, hi)):
        raise MapError(f"the extent must have a size in x, y and z, got min {_vec(lo)} max {_vec(hi)}")
    out = [f"# {c}" if c else "#" for c in design.comments]
    out += ["version = 1", f'frame = "{design.frame}"', 'default = "off"']
    if design.frame == "part":
        out.append(f"extent = {{ min = {_vec(lo)}, max = {_vec(hi)} }}")
    shape_key = "box" if design.shape == "box" else "cylinder"
    ax = {"x": 0, "y": 1, "z": 2}
    regions: list[tuple[str, str, str, str]] = []   # (comment, name, shape, polarity line)
    if design.polarity is not None:
        regions.append(("", design.name, _shape(shape_key, lo, hi), f'polarity = "{design.polarity}"'))
    elif design.stripes is not None:
        axis, pattern = design.stripes
        text, faces = _stripes(axis, pattern, lo[ax[axis]], hi[ax[axis]], layer_tops_mm)
        regions.append((_faces_comment(axis, pattern, faces), design.name, _shape(shape_key, lo, hi),
                        f"stripes = {text}"))
    else:
        split, low, high = design.halves
        s_axis = design.stripe_axis or split
        mid = (lo[ax[split]] + hi[ax[split]]) / 2.0
        cut = snap_faces_mm([mid], layer_tops_mm)[0] if split == "z" and layer_tops_mm else mid
        halves = (("lower", low, (lo[ax[split]], mid), (lo[ax[split]], cut), (False, True)),
                  ("upper", high, (mid, hi[ax[split]]), (cut, hi[ax[split]]), (True, False)))
        for half, pattern, (a, b), (ca, cb), inner in halves:
            h_lo, h_hi = list(lo), list(hi)
            h_lo[ax[split]], h_hi[ax[split]] = ca, cb
            if s_axis == split:
                # Same axis: the stripes' own range bounds the half, so the shape can stay whole.
                # Faces are those of the ideal halves (cut at the true middle), then snapped.
                text, faces = _stripes(s_axis, pattern, a, b, layer_tops_mm, inner)
                shape = (_shape(shape_key, h_lo, h_hi) if split == "z" or shape_key == "box"
                         else _shape(shape_key, lo, hi))
            else:
                text, faces = _stripes(s_axis, pattern, lo[ax[s_axis]], hi[ax[s_axis]], layer_tops_mm)
                shape = (_shape(shape_key, h_lo, h_hi) if split == "z" or shape_key == "box"
                         else _shape("box", h_lo, h_hi))
            note = "" if split == "z" or shape_key == "box" or s_axis == split else \
                " (a box: a cylinder is not cut across x or y)"
            comment = f"{half} half ({split} {_num(ca)}..{_num(cb)}){note}: " + _faces_comment(s_axis, pattern, faces)
            regions.append((comment, f"{design.name}-{half}", shape, f"stripes = {text}"))
    if design.shape == "shell":
        cx, cy = (lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0
        r = design.inner_radius_mm
        regions.append((f"the bore (radius {_num(r)} mm) is left unmagnetised: a later region wins",
                        "bore", f"cylinder = {{ base = {_vec([cx, cy, lo[2]])}, axis = [0, 0, 1], "
                        f"radius = {_num(r)}, length = {_num(hi[2] - lo[2])} }}", 'polarity = "off"'))
    for comment, name, shape, pol in regions:
        out.append("")
        if comment:
            out.append(f"# {comment}")
        out += ["[[region]]", f'name = "{name}"', shape, pol]
    return "\n".join(out) + "\n"


def _faces_comment(axis: str, pattern: str, faces: Sequence[float]) -> str:
    cells = ", ".join(f"{p if p != '-' else 'off'} {_num(a)}..{_num(b)}"
                      for p, a, b in zip(pattern, faces, faces[1:]))
    return f"{pattern} along {axis}: {cells} mm"
