"""Merge segments into polylines and thin them for big files (the 3D view and the HTML report).

Consecutive extrusions that join end to start, in the same layer, with the same realised polarity and
the same agreement with the map, form one polyline; polylines are simplified (Douglas-Peucker, shapely)
with a tolerance that grows until the point budget is met, and as a last resort only every k-th layer
is kept. Every such step is reported in the returned notes, and the pictures say so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .data import Toolpath

__all__ = ["Polylines", "merged_polylines", "TOLERANCES_MM"]

TOLERANCES_MM = (0.0, 0.01, 0.03, 0.06, 0.12, 0.25, 0.5)
#: the fields of the toolpath's rows that polylines are made of (copied packed, not whole rows)
_FIELDS = ("x0", "y0", "x1", "y1", "z1", "layer", "realised", "target", "width_mm", "height_mm")
_JOIN_MM = 1e-4


@dataclass
class Polylines:
    """offsets : (p + 1,) int into xy; xy : (m, 2) float bed mm; per polyline: layer, z_mm, width_mm,
    height_mm, realised (POL_*), mismatch (bool), length_mm (before simplification)."""

    offsets: np.ndarray
    xy: np.ndarray
    layer: np.ndarray
    z_mm: np.ndarray
    width_mm: np.ndarray
    height_mm: np.ndarray
    realised: np.ndarray
    mismatch: np.ndarray
    length_mm: np.ndarray
    tolerance_mm: float = 0.0
    layer_stride: int = 1
    segments_in: int = 0

    def __len__(self) -> int:
        return len(self.layer)

    @property
    def n_segments(self) -> int:
        return int(len(self.xy) - len(self.layer))


def _build(seg: np.ndarray) -> Polylines:
    n = len(seg)
    if n == 0:
        z = np.zeros(0)
        return Polylines(np.zeros(1, dtype=np.int64), np.zeros((0, 2)), z.astype(np.int32), z, z, z,
                         z.astype(np.int8), z.astype(bool), z)
    mism = (seg["target"] >= 0) & (seg["realised"] != seg["target"])
    joined = np.zeros(n, dtype=bool)
    joined[1:] = ((np.abs(seg["x0"][1:] - seg["x1"][:-1]) < _JOIN_MM)
                  & (np.abs(seg["y0"][1:] - seg["y1"][:-1]) < _JOIN_MM)
                  & (seg["layer"][1:] == seg["layer"][:-1])
                  & (seg["realised"][1:] == seg["realised"][:-1])
                  & (mism[1:] == mism[:-1]))
    start = ~joined
    pid = np.cumsum(start) - 1
    p = int(pid[-1]) + 1
    first = np.nonzero(start)[0]
    # Points: the start of each polyline's first segment, then every segment's end.
    npts = np.bincount(pid, minlength=p) + 1
    offsets = np.zeros(p + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(npts)
    xy = np.empty((int(offsets[-1]), 2))
    end_pos = np.arange(n) + pid + 1          # each segment's end lands after its polyline's start
    xy[end_pos, 0], xy[end_pos, 1] = seg["x1"], seg["y1"]
    xy[offsets[:-1], 0], xy[offsets[:-1], 1] = seg["x0"][first], seg["y0"][first]
    length = np.hypot(seg["x1"] - seg["x0"], seg["y1"] - seg["y0"])
    plen = np.bincount(pid, weights=length, minlength=p)
    wsum = np.bincount(pid, weights=length * seg["width_mm"], minlength=p)
    with np.errstate(divide="ignore", invalid="ignore"):
        width = np.where(plen > 0, wsum / plen, seg["width_mm"][first])
    return Polylines(offsets, xy, seg["layer"][first].astype(np.int32), seg["z1"][first].astype(float),
                     width.astype(float), seg["height_mm"][first].astype(float),
                     seg["realised"][first].astype(np.int8), mism[first], plen, segments_in=n)


def _simplify(pl: Polylines, tol_mm: float) -> Polylines:
    if tol_mm <= 0 or len(pl) == 0:
        return pl
    import shapely
    counts = np.diff(pl.offsets)
    idx = np.repeat(np.arange(len(pl)), counts)
    lines = shapely.linestrings(pl.xy, indices=idx)
    simple = shapely.simplify(lines, tol_mm, preserve_topology=False)
    coords, which = shapely.get_coordinates(simple, return_index=True)
    new_counts = np.bincount(which, minlength=len(pl))
    offsets = np.zeros(len(pl) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(new_counts)
    out = Polylines(offsets, coords, pl.layer, pl.z_mm, pl.width_mm, pl.height_mm, pl.realised,
                    pl.mismatch, pl.length_mm, tol_mm, pl.layer_stride, pl.segments_in)
    keep = new_counts >= 2
    return out if keep.all() else _subset(out, keep)


def _subset(pl: Polylines, keep: np.ndarray) -> Polylines:
    counts = np.diff(pl.offsets)
    pt_keep = np.repeat(keep, counts)
    offsets = np.zeros(int(keep.sum()) + 1, dtype=np.int64)
    offsets[1:] = np.cumsum(counts[keep])
    return Polylines(offsets, pl.xy[pt_keep], pl.layer[keep], pl.z_mm[keep], pl.width_mm[keep],
                     pl.height_mm[keep], pl.realised[keep], pl.mismatch[keep], pl.length_mm[keep],
                     pl.tolerance_mm, pl.layer_stride, pl.segments_in)


def merged_polylines(tp: Toolpath, max_segments: int, *, kind: int = 1,
                     layers: np.ndarray | None = None) -> tuple[Polylines, list[str]]:
    """The toolpath's extrusions (``kind`` 1) or travels (0) as polylines within ``max_segments``.

    ``layers`` keeps only those layer indices. Returns (polylines, notes on what was thinned).
    """
    mask = tp.ext_mask if kind == 1 else tp.seg["kind"] == kind
    if layers is not None:
        mask = mask & np.isin(tp.seg["layer"], layers)
    seg = tp.rows(mask, _FIELDS)
    base = _build(seg)
    notes: list[str] = []
    pl = base
    for tol in TOLERANCES_MM:
        pl = _simplify(base, tol)
        if pl.n_segments <= max_segments:
            break
    stride = 1
    n_layers = max(len(tp.layers_z_mm), 1)
    while pl.n_segments > max_segments and stride < n_layers:
        stride *= 2
        keep = (pl.layer % stride) == 0
        pl = _subset(pl, keep)
    pl.layer_stride = stride
    what = "extrusion" if kind == 1 else "travel"
    if pl.tolerance_mm > 0:
        notes.append(f"{len(seg)} {what} segments merged into {len(pl)} polylines of {pl.n_segments} "
                     f"segments (joined where they meet; simplified within {pl.tolerance_mm:g} mm)")
    if stride > 1:
        notes.append(f"{what}: only one layer in {stride} is shown, to stay within {max_segments} "
                     "segments")
    return pl, notes
