"""The realised toolpath as small magnetised cuboids: one bead cut into elements of at most 0.5 mm.

The polarity of every stretch is what the simulator (:func:`gcodemag.sim.simulate`) says the coil
really gave it: the polarity in effect when the move starts, cut again where a switch lands inside
the move (inline sync with a minimum interval, immediate sync). So a misplaced or undefined stretch
counts as printed, the way ``check`` sees it, not as the map meant it.

A bead is laid with its top at the nozzle's Z: an element's centre sits half a layer below the move.
Its cross-section is the volume (E times the filament area, or length x bead width x layer height in
a file without E) over its length, with the layer height as its height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ..gcode.features import object_feature_mask
from ..gcode.moves import Kind

__all__ = ["Elements", "element_chunks", "MAX_ELEMENT_MM", "MOVES_PER_CHUNK"]

MAX_ELEMENT_MM = 0.5
MOVES_PER_CHUNK = 50_000
_ARC_NOTE = "arcs (G2/G3) are taken as their chords"
_TOL_S = 1e-9
_MIN_LAYER_MM = 0.04


@dataclass
class Elements:
    """n cuboids in the printer frame (mm). ``axis_l``: unit vector along the bead (travel);
    the cuboid's sides are ``dims_mm`` = (length, width, height) along (axis_l, axis_w, axis_h)."""

    centre_mm: np.ndarray    # (n, 3)
    axis_l: np.ndarray       # (n, 3) direction of travel
    axis_h: np.ndarray       # (n, 3) the bead's "up" (z for a planar bead)
    dims_mm: np.ndarray      # (n, 3)
    volume_mm3: np.ndarray   # (n,)
    sign: np.ndarray         # (n,) int8: +1 N, -1 S, 0 coil off
    domain: np.ndarray       # (n,) int32 map domain (-1: none / no map)
    line: np.ndarray         # (n,) int64 G-code line
    feature: np.ndarray      # (n,) int16 index into ``features`` (-1 none)
    part: np.ndarray         # (n,) bool: an object feature (not skirt, purge, ...)
    layer_z_mm: np.ndarray   # (n,) the move's Z (layer top)
    features: list[str]

    def __len__(self) -> int:
        return len(self.volume_mm3)

    @property
    def axis_w(self) -> np.ndarray:
        return np.cross(self.axis_h, self.axis_l)

    def select(self, mask: np.ndarray) -> "Elements":
        return Elements(*(getattr(self, f)[mask] for f in _ARRAYS), self.features)

    def rotation(self) -> np.ndarray:
        """(n, 3, 3): columns are the element's length, width and height axes."""
        return np.stack([self.axis_l, self.axis_w, self.axis_h], axis=2)


_ARRAYS = ("centre_mm", "axis_l", "axis_h", "dims_mm", "volume_mm3", "sign", "domain", "line",
           "feature", "part", "layer_z_mm")
_SIGN = np.array([0, 1, -1], dtype=np.int8)   # sim polarity code 0 off, 1 N, 2 S


def element_chunks(res, *, filament_diameter_mm: float | None, bead_width_mm: float,
                   bead_height_mm: float | None, max_len_mm: float = MAX_ELEMENT_MM,
                   notes: list[str] | None = None,
                   moves_per_chunk: int = MOVES_PER_CHUNK) -> Iterator[Elements]:
    """Cut the simulated file's printed moves into elements, ``moves_per_chunk`` moves at a time
    (memory stays bounded: callers sum what they need chunk by chunk).

    ``res`` is a :class:`gcodemag.sim.SimResult` (``moves``, ``switches``, ``splits``, ``features``,
    ``filament_diameter_mm``). A file without any extruding move (pneumatic DIW) is taken to lay a
    bead wherever the coil is on while the head moves (the only sign of printing it holds).
    """
    notes = notes if notes is not None else []
    m = res.moves
    disp = (m["length_mm"] > 0)
    printed = (m["kind"] == Kind.EXTRUDE) & disp
    no_e = not printed.any()
    if no_e:
        printed = (m["kind"] == Kind.TRAVEL) & disp
    idx = np.nonzero(printed)[0]
    feats = m["feature"][idx]
    part_rows = (object_feature_mask(res.features, feats) if res.features
                 else np.ones(len(idx), dtype=bool))
    heights = _layer_heights(m["z1"][idx], part_rows, bead_height_mm)
    area = None
    if not no_e:
        d = filament_diameter_mm or float(res.filament_diameter_mm or 1.75)
        area = math.pi * d * d / 4.0
    for a in range(0, len(idx), moves_per_chunk):
        b = a + moves_per_chunk
        yield _chunk(res, idx[a:b], part_rows[a:b], heights[a:b], area, bead_width_mm, max_len_mm, notes)


def _chunk(res, idx, part_rows, heights, area, bead_width_mm, max_len_mm, notes) -> Elements:
    rows = res.moves[idx]
    pieces = _realised_pieces(rows, idx, res.switches)   # (row, fa, fb, pol)
    if area is None:
        keep = pieces[3] != 0
        pieces = tuple(p[keep] for p in pieces)
        note = ("the file has no E: beads are the moves made with the coil on, volume = "
                f"length x {bead_width_mm:g} mm bead width x layer height")
        if len(pieces[0]) and note not in notes:
            notes.append(note)
    r, fa, fb, pol = pieces
    p0 = np.column_stack([rows["x0"], rows["y0"], rows["z0"]])
    p1 = np.column_stack([rows["x1"], rows["y1"], rows["z1"]])
    L = rows["length_mm"]
    chord = np.linalg.norm(p1 - p0, axis=1)
    if len(L) and np.any(L > chord * 1.001 + 1e-6) and _ARC_NOTE not in notes:
        notes.append(_ARC_NOTE)
    if area is None:
        vol_per_mm = bead_width_mm * heights
    else:
        vol_per_mm = np.where(L > 0, rows["e_mm"] * area / np.maximum(L, 1e-12), 0.0)
    # each piece into n equal elements of at most max_len_mm
    plen = (fb - fa) * L[r]
    n = np.maximum(np.ceil(plen / max_len_mm - 1e-9), 1).astype(np.int64)
    er = np.repeat(r, n)
    k = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    step = np.repeat((fb - fa) / n, n)
    um = np.repeat(fa, n) + (k + 0.5) * step
    seg = p1[er] - p0[er]
    t = seg / np.maximum(chord[er], 1e-300)[:, None]
    up = _up_axis(t)
    h = heights[er]
    centre = p0[er] + um[:, None] * seg - 0.5 * h[:, None] * up
    length = step * L[er]
    volume = vol_per_mm[er] * length
    width = np.where(h > 0, volume / np.maximum(length * h, 1e-300), 0.0)
    dims = np.column_stack([length, width, h])
    domain = _domains(rows, idx, res.splits, er, um)
    return Elements(centre, t, up, dims, volume, _SIGN[np.repeat(pol, n)], domain, rows["line"][er],
                    rows["feature"][er].astype(np.int16), part_rows[er], rows["z1"][er],
                    list(res.features))


def _up_axis(t: np.ndarray) -> np.ndarray:
    """The bead's height axis: Z made perpendicular to the travel (X for a vertical move)."""
    z = np.zeros_like(t)
    z[:, 2] = 1.0
    up = z - t[:, 2:3] * t
    nrm = np.linalg.norm(up, axis=1)
    steep = nrm < 1e-6
    if steep.any():
        x = np.zeros((int(steep.sum()), 3))
        x[:, 0] = 1.0
        tt = t[steep]
        up[steep] = x - tt[:, 0:1] * tt
        nrm[steep] = np.linalg.norm(up[steep], axis=1)
    return up / nrm[:, None]


def _layer_heights(z1, part_rows, given: float | None) -> np.ndarray:
    """Each move's bead height: its Z minus the layer below (the object's layers; a first layer
    from the bed). Spacings below 0.04 mm (vase spirals, z-hops) take the file's usual spacing."""
    if given is not None:
        return np.full(len(z1), float(given))
    z = np.round(z1, 4)
    zs = np.unique(z[part_rows]) if part_rows.any() else np.unique(z)
    if not len(zs):
        return np.zeros(0)
    gaps = np.diff(np.concatenate([[0.0], zs]))
    usual = float(np.median(gaps[gaps >= _MIN_LAYER_MM])) if np.any(gaps >= _MIN_LAYER_MM) else 0.2
    gaps = np.where(gaps >= _MIN_LAYER_MM, gaps, usual)
    k = np.clip(np.searchsorted(zs, z), 0, len(zs) - 1)
    below = np.searchsorted(zs, z) >= len(zs)   # a skirt above the part's top (not in zs)
    return np.where((zs[k] == z) & ~below, gaps[k], usual)


def _realised_pieces(rows, idx, switches):
    """(row, fa, fb, polarity) for every stretch of one realised polarity of the given moves."""
    ts, pol = np.asarray(switches.t_s), np.asarray(switches.pol)
    n = len(rows)
    if not len(ts):
        z = np.zeros(n)
        return np.arange(n), z, z + 1.0, np.zeros(n, dtype=np.int64)
    t0, t1 = rows["t0_s"], rows["t1_s"]
    j = np.searchsorted(ts, t0 + _TOL_S, side="right") - 1
    start = np.where(j >= 0, pol[np.maximum(j, 0)], 0).astype(np.int64)
    # switches strictly inside a move of these (rows are in time order)
    mi = np.searchsorted(t0, ts, side="right") - 1
    mm = np.maximum(mi, 0)
    inside = np.nonzero((mi >= 0) & (ts > t0[mm] + _TOL_S) & (ts < t1[mm] - _TOL_S))[0]
    if not len(inside):
        z = np.zeros(n)
        return np.arange(n), z, z + 1.0, start
    from ..sim.trapezoid import distance_at   # the planner's trapezoid: where in the move it lands
    cuts: dict[int, list[tuple[float, int]]] = {}
    for s in inside.tolist():
        k = int(mi[s])
        row = rows[k]
        length = float(row["length_mm"])
        d = distance_at(float(ts[s] - row["t0_s"]), length, float(row["accel_mm_s2"]),
                        float(row["v_in_mm_s"]), float(row["v_out_mm_s"]), float(row["v_nom_mm_s"]))
        cuts.setdefault(k, []).append((min(max(d / length, 0.0), 1.0), int(pol[s])))
    out_r, out_a, out_b, out_p = [], [], [], []
    plain = np.ones(n, dtype=bool)
    plain[list(cuts)] = False
    for k, lst in cuts.items():
        u, cur = 0.0, int(start[k])
        for v, p in lst:
            if v > u:
                out_r.append(k), out_a.append(u), out_b.append(v), out_p.append(cur)
            u, cur = max(u, v), p
        if u < 1.0:
            out_r.append(k), out_a.append(u), out_b.append(1.0), out_p.append(cur)
    pr = np.nonzero(plain)[0]
    r = np.concatenate([pr, np.array(out_r, dtype=np.int64)])
    order = np.argsort(r, kind="stable")
    fa = np.concatenate([np.zeros(len(pr)), np.array(out_a)])[order]
    fb = np.concatenate([np.ones(len(pr)), np.array(out_b)])[order]
    p = np.concatenate([start[pr], np.array(out_p, dtype=np.int64)])[order]
    return r[order], fa, fb, p


def _domains(rows, idx, splits, er, um) -> np.ndarray:
    """The map domain at each element's middle (the simulator's pieces where a move crosses one)."""
    dom = rows["domain"][er].astype(np.int32)
    if not splits:
        return dom
    pos = {int(g): i for i, g in enumerate(idx.tolist())}
    for g, plist in splits.items():
        i = pos.get(int(g))
        if i is None:
            continue
        sel = np.arange(np.searchsorted(er, i, "left"), np.searchsorted(er, i, "right"))
        for a, b, d in plist:
            hit = sel[(um[sel] >= a) & (um[sel] <= b)]
            dom[hit] = d
    return dom
