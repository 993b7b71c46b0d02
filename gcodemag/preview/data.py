"""What the pictures show: every bead and travel of a G-code file with its polarity, width and layer.

:func:`collect` reads a (processed) file once and returns a :class:`Toolpath`: straight segments in bed
millimetres (arcs are sampled), each with the polarity the coil really has while it is laid
(*realised*), the polarity the pole map asks for there (*target*), the bead's width and height, and its
layer. :func:`collect` takes the realised polarity from the coil commands in the file with ideal
switching (the state in effect for each move); the preview itself draws the simulator's
(:mod:`gcodemag.preview.load`), and uses :func:`collect` for the geometry of arcs.

A bead is placed where the DOMAIN notes put it: at its own G-code coordinates, Z being the nozzle tip,
i.e. the top of the bead. Its width is ``w = E * A_filament / (L * h)`` with ``h`` the layer height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from ..gcode.features import NO_EXTRUSION_WHY, object_feature_mask
from ..gcode.moves import Kind
from ..gcode.reader import GcodeReader
from ..polemap.model import POLARITY_CODE, PoleMap, polarity_codes
from ..profiles import Profile

__all__ = ["SEG_DTYPE", "Toolpath", "collect", "POL_OFF", "POL_NONE"]

#: ``realised``/``target`` hold the pole map's polarity codes (:data:`gcodemag.polemap.model.POLARITIES`);
#: POL_NONE: no target (a travel, or no map).
POL_OFF = POLARITY_CODE["off"]
POL_NONE = -1

#: One row per drawn segment. kind: 1 extrusion, 0 travel. realised/target: POL_* codes.
SEG_DTYPE = np.dtype([
    ("line", np.int64),
    ("kind", np.int8),
    ("realised", np.int8),
    ("target", np.int8),
    ("layer", np.int32),
    ("part", np.bool_),        # False for skirt, brim, purge, wipe tower (slicer feature comments)
    ("x0", np.float64), ("y0", np.float64), ("z0", np.float64),
    ("x1", np.float64), ("y1", np.float64), ("z1", np.float64),
    ("e_mm", np.float64),
    ("f0", np.float32), ("f1", np.float32),  # where the segment starts and ends along its G-code move
    ("width_mm", np.float32),
    ("height_mm", np.float32),
])

DEFAULT_FILAMENT_MM = 1.75
_ARC_STEP_MM = 0.5
_ARC_STEP_RAD = math.radians(10.0)
_CHUNK_LINES = 16384
_SPIRAL_GAP_MM = 0.04  # Z levels closer than this are a spiral's climb, not layers
_FILAMENT_KEYS = ("; filament_diameter =", ";Filament Diameter", "; filament_diameter=")


@dataclass
class Toolpath:
    """The file as drawn.

    seg : (n,) SEG_DTYPE, extrusions and travels in file order (bed mm)
    layers_z_mm : (k,) float, the Z of each layer's bead tops, increasing
        (``seg["layer"]`` indexes it from 0; the pictures and the CLI call index i layer i + 1)
    layer_height_mm : (k,) float
    """

    file: str
    seg: np.ndarray
    layers_z_mm: np.ndarray
    layer_height_mm: np.ndarray
    filament_diameter_mm: float
    pole_map: PoleMap | None
    source: str                      # "simulator" or "coil commands (ideal switching)"
    time_s: float | None = None
    toggles: int = 0
    fidelity_r: float | None = None
    coil_t_s: np.ndarray | None = None
    coil_temp_c: np.ndarray | None = None
    summary: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    #: where a frame = "part" map was placed (gcodemag.frame.Placement), None for a bed map
    placement: object | None = None
    #: the check's limits on the simulated file (gcodemag.sim.LimitResult, as ``check`` prints them)
    limits: list = field(default_factory=list)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def extrusions(self) -> np.ndarray:
        """The extrusion rows of ``seg`` (cached; ``seg`` is not changed after loading).

        A copy of most of ``seg``: the pictures read single fields with :meth:`ext` instead, so
        that a big file is not held twice.
        """
        cached = self._cache.get("ext")
        if cached is None or cached[0] is not self.seg:
            cached = self._cache["ext"] = (self.seg, self.seg[self.ext_mask])
        return cached[1]

    @property
    def ext_mask(self) -> np.ndarray:
        """(n,) bool: which rows of ``seg`` are extrusions (cached)."""
        cached = self._cache.get("mask")
        if cached is None or cached[0] is not self.seg:
            cached = self._cache["mask"] = (self.seg, self.seg["kind"] == 1)
        return cached[1]

    def ext(self, name: str) -> np.ndarray:
        """One field of the extrusion rows (``extrusions[name]`` without copying every field)."""
        return self.seg[name][self.ext_mask]

    def rows(self, mask: np.ndarray, fields: tuple[str, ...]) -> np.ndarray:
        """The rows of ``seg`` where ``mask`` (bool or indices), with only ``fields``, packed."""
        out = np.empty(int(np.count_nonzero(mask)) if mask.dtype == bool else len(mask),
                       dtype=[(f, SEG_DTYPE[f]) for f in fields])
        for f in fields:
            out[f] = self.seg[f][mask]
        return out

    def lengths_mm(self, seg: np.ndarray | None = None) -> np.ndarray:
        s = self.seg if seg is None else seg
        return np.sqrt((s["x1"] - s["x0"]) ** 2 + (s["y1"] - s["y0"]) ** 2 + (s["z1"] - s["z0"]) ** 2)

    def layer_index(self, layer: int | None = None, z_mm: float | None = None) -> int:
        """0-based index into ``layers_z_mm`` of a layer number (1-based, bottom up, as the slicers'
        layer sliders count; negative from the top) or of a Z (nearest layer top); the first by
        default."""
        from ..errors import InputError
        k = len(self.layers_z_mm)
        if k == 0:
            raise InputError(f"nothing to draw: {NO_EXTRUSION_WHY}", file=self.file)
        if z_mm is not None:
            return int(np.argmin(np.abs(self.layers_z_mm - z_mm)))
        if layer is None:
            return 0
        if layer == 0 or not -k <= layer <= k:
            raise InputError(f"--layer {layer}: the file has layers 1..{k} (numbered from 1 as in the "
                             "slicer's layer slider; -1 is the top)", file=self.file)
        return layer - 1 if layer > 0 else k + layer

    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """(min (3,), max (3,)) of the part's extrusions (all extrusions if none is marked part)."""
        cached = self._cache.get("bounds")
        if cached is not None and cached[0] is self.seg:
            return cached[1]
        b = self._bounds()
        self._cache["bounds"] = (self.seg, b)
        return b

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        part = self.ext("part")
        sel = self.ext_mask & self.seg["part"] if part.any() else self.ext_mask
        e = self.rows(sel, ("x0", "y0", "z0", "x1", "y1", "z1"))
        if not len(e):
            return np.zeros(3), np.ones(3)
        lo = np.array([min(e["x0"].min(), e["x1"].min()), min(e["y0"].min(), e["y1"].min()),
                       min(e["z0"].min(), e["z1"].min())])
        hi = np.array([max(e["x0"].max(), e["x1"].max()), max(e["y0"].max(), e["y1"].max()),
                       max(e["z0"].max(), e["z1"].max())])
        return lo, hi


def collect(lines: Iterable[str], profile: Profile, pole_map: PoleMap | None = None, *,
            file: str = "<input>") -> Toolpath:
    """Read G-code lines into a :class:`Toolpath` (ideal switching from the file's coil commands).

    Parameters
    ----------
    lines : iterable of str
        The G-code, usually a processed file.
    profile : Profile
        Gives the coil commands to recognise and the firmware's E-mode rules.
    pole_map : PoleMap, optional
        In bed coordinates (translate a frame="part" map first). Gives each extrusion its target;
        moves are split exactly at the map's boundaries, so unprocessed files are shown right too.

    ``time_s`` is left None: the print time is the simulator's (its planner), which
    :func:`gcodemag.preview.load.toolpath_from_sim` fills in; a second, cruder timing model
    here would only be a number to disagree with ``check``.
    """
    from ..coil import CoilMatcher
    reader = GcodeReader(file=file, firmware=profile.firmware)
    matcher = CoilMatcher(profile)
    first_words = matcher.first_words
    parts: list[np.ndarray] = []
    coil_lines: list[int] = []
    coil_pols: list[int] = []
    filament = None
    chunk: list[str] = []
    part_lines: list[np.ndarray] = []

    def take(ch: list[str]) -> None:
        c = reader.read_chunk(ch)
        for i, code, _ in c.events:
            if code in first_words:
                ev = matcher.feed(ch[i])
                if ev is not None:
                    coil_lines.append(c.first_line + i)
                    coil_pols.append(POLARITY_CODE[ev.polarity])
        m = c.moves
        keep = m[(m["kind"] == Kind.EXTRUDE) | (m["kind"] == Kind.TRAVEL) | (m["kind"] == Kind.WIPE)]
        if len(keep):
            parts.append(keep)
            if reader.features:
                part_lines.append(object_feature_mask(reader.features, keep["feature"]))
            else:
                part_lines.append(np.ones(len(keep), dtype=bool))

    for raw in lines:
        chunk.append(raw)
        if raw[:2] == "; " or raw[:2] == ";F":
            if filament is None and raw.startswith(_FILAMENT_KEYS):
                filament = _parse_filament(raw)
        if len(chunk) >= _CHUNK_LINES:
            take(chunk)
            chunk = []
    take(chunk)
    moves = np.concatenate(parts) if parts else np.zeros(0, dtype=reader.read_chunk([]).moves.dtype)
    filament_mm = filament or DEFAULT_FILAMENT_MM
    is_part = np.concatenate(part_lines) if part_lines else np.zeros(0, dtype=bool)
    seg = _segments(moves, is_part)
    # Coil state in effect for each move: the last complete coil command before its line.
    if coil_lines:
        cl = np.asarray(coil_lines)
        k = np.searchsorted(cl, seg["line"], side="left") - 1
        pol = np.asarray(coil_pols, dtype=np.int8)
        seg["realised"] = np.where(k >= 0, pol[np.maximum(k, 0)], POL_OFF)
    else:
        seg["realised"] = POL_OFF
    notes: list[str] = []
    if pole_map is not None:
        seg = _split_at_map(seg, pole_map)
    tp = _finish(seg, file, filament_mm, pole_map, "coil commands (ideal switching)", notes)
    tp.toggles = int(np.count_nonzero(np.diff(np.asarray(coil_pols))) + (1 if coil_pols and
                                                                          coil_pols[0] else 0))
    return tp


def _parse_filament(raw: str) -> float | None:
    text = raw.split("=", 1)[1] if "=" in raw else raw.split(":", 1)[-1]
    try:
        v = float(text.strip().split(",")[0].split(";")[0])
    except ValueError:
        return None
    return v if 0.1 < v < 10.0 else None


def _segments(moves: np.ndarray, is_part: np.ndarray) -> np.ndarray:
    """Move records -> segment rows; arcs are sampled into chords."""
    from ..gcode.arcs import arc_geometry, arc_point
    is_arc = moves["arc"] != 0
    straight = moves[~is_arc]
    seg = np.zeros(len(straight), dtype=SEG_DTYPE)
    _fill(seg, straight)
    seg["part"] = is_part[~is_arc]
    if not is_arc.any():
        return seg
    extra = []
    for row, part in zip(moves[is_arc], is_part[is_arc]):
        r, a0, sweep = arc_geometry(row["x0"], row["y0"], row["x1"], row["y1"], row["cx"], row["cy"],
                                    row["arc"] == 2, int(row["turns"]))
        k = max(2, math.ceil(abs(sweep) * r / _ARC_STEP_MM), math.ceil(abs(sweep) / _ARC_STEP_RAD))
        pts = arc_point(row["cx"], row["cy"], r, a0, sweep, row["z0"], row["z1"], np.linspace(0, 1, k + 1))
        s = np.zeros(k, dtype=SEG_DTYPE)
        s["line"] = row["line"]
        s["part"] = part
        s["kind"] = 1 if row["kind"] == Kind.EXTRUDE else 0
        s["x0"], s["y0"], s["z0"] = pts[:-1, 0], pts[:-1, 1], pts[:-1, 2]
        s["x1"], s["y1"], s["z1"] = pts[1:, 0], pts[1:, 1], pts[1:, 2]
        s["e_mm"] = row["e_mm"] / k
        f = np.linspace(0.0, 1.0, k + 1)
        s["f0"], s["f1"] = f[:-1], f[1:]
        extra.append(s)
    out = np.concatenate([seg, *extra])
    return out[np.argsort(out["line"], kind="stable")]


def _fill(seg: np.ndarray, m: np.ndarray) -> None:
    seg["line"] = m["line"]
    seg["kind"] = np.where(m["kind"] == Kind.EXTRUDE, 1, 0)
    for k in ("x0", "y0", "z0", "x1", "y1", "z1", "e_mm"):
        seg[k] = m[k]
    seg["f0"], seg["f1"] = 0.0, 1.0


def _split_at_map(seg: np.ndarray, pmap: PoleMap) -> np.ndarray:
    """Give every extrusion its target, splitting segments exactly where the map's domains meet."""
    from ..split import line_pieces
    seg["target"] = POL_NONE
    ext = np.nonzero(seg["kind"] == 1)[0]
    if not len(ext):
        return seg
    e = seg[ext]
    p0 = np.column_stack([e["x0"], e["y0"], e["z0"]])
    p1 = np.column_stack([e["x1"], e["y1"], e["z1"]])
    dom, splits = line_pieces(pmap, p0, p1)
    tcode = polarity_codes(pmap.polarity_of)
    seg["target"][ext] = tcode[dom]
    if not splits:
        return seg
    pieces = []
    drop = np.zeros(len(seg), dtype=bool)
    for r, plist in splits.items():
        i = ext[r]
        drop[i] = True
        row = seg[i]
        for t0, t1, d in plist:
            p = row.copy()
            a, b = p0[r] + t0 * (p1[r] - p0[r]), p0[r] + t1 * (p1[r] - p0[r])
            p["x0"], p["y0"], p["z0"] = a
            p["x1"], p["y1"], p["z1"] = b
            p["e_mm"] = row["e_mm"] * (t1 - t0)
            f0, df = float(row["f0"]), float(row["f1"] - row["f0"])
            p["f0"], p["f1"] = f0 + t0 * df, f0 + t1 * df
            p["target"] = tcode[d]
            pieces.append(p)
    out = np.concatenate([seg[~drop], np.array(pieces, dtype=SEG_DTYPE)])
    return out[np.argsort(out["line"], kind="stable")]


def _spiral_layer_starts(z_levels: np.ndarray) -> np.ndarray:
    """Lower edges of the layers of a spiral: greedy spans of one nominal layer height."""
    gaps = np.diff(z_levels)
    big = gaps[gaps >= _SPIRAL_GAP_MM]
    h = float(np.median(big)) if len(big) else 0.2
    starts = [float(z_levels[0])]
    for z in z_levels[1:].tolist():
        if z >= starts[-1] + h - 1e-6:
            starts.append(z)
    return np.asarray(starts)


def _finish(seg: np.ndarray, file: str, filament_mm: float, pmap: PoleMap | None, source: str,
            notes: list[str]) -> Toolpath:
    """Layers, bead widths and heights, fidelity."""
    ext = seg["kind"] == 1
    if pmap is None:
        seg["target"] = POL_NONE
    zq = np.round(seg["z1"], 3)
    defining = ext & seg["part"] if np.any(ext & seg["part"]) else ext
    layers = np.unique(zq[defining]) if defining.any() else np.zeros(0)
    spiral = len(layers) > 1 and np.count_nonzero(np.diff(layers) < _SPIRAL_GAP_MM) > len(layers) // 4
    if spiral:
        # Spiral vase: Z rises along the path. A layer is one nominal layer height of the climb;
        # its Z is the top of that span.
        starts = _spiral_layer_starts(layers)
        k = np.clip(np.searchsorted(starts, zq, side="right") - 1, 0, len(starts) - 1)
        seg["layer"] = k
        tops = np.array([layers[(layers >= a) & (layers < b)].max() for a, b in
                         zip(starts, np.append(starts[1:], np.inf))])
        layers = tops
        spiral_h = np.append(np.diff(starts), np.median(np.diff(starts)) if len(starts) > 1 else 0.2)
        notes.append(f"spiral (vase) Z: {len(tops)} layers of one nominal layer height each")
    elif len(layers):
        # Nearest layer top (a purge line or a z-hop is not a layer of its own).
        k = np.clip(np.searchsorted(layers, zq), 1, max(len(layers) - 1, 1))
        below = layers[np.maximum(k - 1, 0)]
        above = layers[np.minimum(k, len(layers) - 1)]
        seg["layer"] = np.where(np.abs(zq - below) <= np.abs(above - zq), k - 1, k).clip(
            0, len(layers) - 1)
    if ext.any() and not ext.all():
        # A travel (z-hop, layer change) belongs to the layer of the extrusion before it.
        last = np.maximum.accumulate(np.where(ext, np.arange(len(seg)), -1))
        first_ext = int(np.argmax(ext))
        owner = np.where(last >= 0, last, first_ext)
        seg["layer"] = np.where(ext, seg["layer"], seg["layer"][owner])
    if spiral:
        h = np.clip(spiral_h, 0.05, 1.0)
    elif len(layers):
        h = np.diff(np.concatenate([[0.0], layers]))
        h = np.clip(h, 0.05, 1.0)
    else:
        h = np.zeros(0)
    if len(layers):
        seg["height_mm"] = h[seg["layer"]]
        length = np.sqrt((seg["x1"] - seg["x0"]) ** 2 + (seg["y1"] - seg["y0"]) ** 2)
        area = math.pi * filament_mm ** 2 / 4.0
        with np.errstate(divide="ignore", invalid="ignore"):
            w = seg["e_mm"] * area / (length * seg["height_mm"])
        typical = float(np.median(w[ext & (length > 0.5)])) if np.any(ext & (length > 0.5)) else 0.45
        # Very short or odd moves give nonsense; clamp to a believable bead.
        w = np.where(np.isfinite(w) & (length > 1e-3), w, typical)
        seg["width_mm"] = np.where(ext, np.clip(w, 0.1, 3.0), 0.0)
    tp = Toolpath(file, seg, layers.astype(float), h.astype(float), filament_mm, pmap, source, notes=notes)
    tp.fidelity_r = _fidelity(tp)
    return tp


def _fidelity(tp: Toolpath) -> float | None:
    """Share of extruded length whose realised polarity is the map's target."""
    if tp.pole_map is None:
        return None
    length = tp.lengths_mm()[tp.ext_mask]
    if not len(length):
        return None
    total = float(length.sum())
    right = tp.ext("realised") == tp.ext("target")
    return float(length[right].sum() / total) if total > 0 else None
