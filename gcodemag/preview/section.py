"""The side view's geometry, without plotting: beads that cross a thin vertical slab, and the map's
target sampled in the section plane. Drawn by :func:`render.side_view` (PNG/SVG) and by the HTML
report's canvas."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..polemap.model import polarity_codes
from .data import Toolpath

__all__ = ["Section", "side_section", "target_grid", "parse_section", "MARGIN_MM"]

MARGIN_MM = 2.0
#: How far the default section may move off the centre to leave a domain boundary: at most this
#: share of the part's extent across the section, and at most this many bead widths.
MAX_NUDGE_R = 0.25
MAX_NUDGE_BEADS = 10
_SECTION = re.compile(r"^\s*(?:(bed|part)\s*:)?\s*([xy])\s*=\s*([-+]?(?:\d+\.?\d*|\.\d+))\s*$",
                      re.IGNORECASE)


@dataclass
class Section:
    """Beads cut by the slab ``|c - at_mm| <= half_mm`` (c the other horizontal axis).

    left_mm, right_mm : (n,) along the picture's horizontal axis; bottom_mm, top_mm : (n,) Z;
    realised, target : (n,) int8 POL_* codes; view_mm : (h0, h1, z0, z1) of the picture.
    """

    axis: str
    other: str
    at_mm: float
    half_mm: float
    left_mm: np.ndarray
    right_mm: np.ndarray
    bottom_mm: np.ndarray
    top_mm: np.ndarray
    realised: np.ndarray
    target: np.ndarray
    view_mm: tuple[float, float, float, float]
    #: what the picture should say about where the section is (moved off a boundary, on one)
    notes: list[str] = field(default_factory=list)
    #: how far the default section was moved off the part's centre (0: at the centre, or given)
    moved_mm: float = 0.0

    @property
    def mismatch(self) -> np.ndarray:
        return (self.target >= 0) & (self.realised != self.target)


def parse_section(spec: str, tp: Toolpath) -> tuple[str, float]:
    """``--section`` text -> (the side view's horizontal axis, the cut's position in bed mm).

    ``y=100`` cuts at Y = 100 mm on the bed (the picture runs along X); ``x=...`` at constant X (the
    picture runs along Y). A ``part:`` prefix gives the position in a frame = "part" map's frame
    (bed = part + the map's placement offset); ``bed:`` is the default, the pictures' own axes.
    """
    from ..errors import InputError
    m = _SECTION.match(str(spec))
    if not m:
        raise InputError(f"--section {spec!r}: give the cut as AXIS=MM, e.g. y=100 or x=12.5 (bed mm), "
                         "or part:y=2.5 in a part-frame map's coordinates")
    frame, cut, value = (m.group(1) or "bed").lower(), m.group(2).lower(), float(m.group(3))
    if frame == "part":
        if tp.placement is None:
            raise InputError(f"--section {spec!r}: the part frame is a frame = \"part\" map's; give "
                             "such a --pole-map, or the position in bed mm (y=...)")
        value += float(tp.placement.offset_mm[0 if cut == "x" else 1])
    return ("x" if cut == "y" else "y"), value


def side_section(tp: Toolpath, axis: str = "x", at_mm: float | None = None) -> Section:
    """The beads of a section along ``axis`` ("x" or "y") at ``at_mm`` (bed mm), by default at the
    part's centre, moved off a domain boundary of the map if the centre lies on one (the section's
    ``notes`` say so)."""
    from ..errors import InputError
    if axis not in ("x", "y"):
        raise InputError(f"side axis must be x or y, not {axis!r}")
    lo, hi = tp.bounds_mm()
    h_ax, c_ax = ("x", "y") if axis == "x" else ("y", "x")
    hi_i, ci = (0, 1) if axis == "x" else (1, 0)
    widths = tp.ext("width_mm")
    w_typ = float(np.median(widths)) if len(widths) else 0.45
    half = max(0.5 * w_typ, 0.2)
    notes: list[str] = []
    moved = 0.0
    name = c_ax.upper()
    if at_mm is None:
        centre = float((lo[ci] + hi[ci]) / 2.0)
        at = _off_boundary(tp, axis, centre, half, float(hi[ci] - lo[ci]))
        if at is None:
            at = centre
            notes.append(f"the section through the part's centre ({name} = {centre:.2f} mm) lies on a "
                         "domain boundary of the map and no section nearby is clear of one: beads of "
                         "both domains are in it")
        elif at != centre:
            moved = at - centre
            notes.append(f"the part's centre {name} = {centre:.2f} mm lies on a domain boundary of the "
                         f"map (beads of both domains would be mixed in the section): the section is "
                         f"moved by {at - centre:+.2f} mm to {name} = {at:.2f} mm; --section "
                         f"{c_ax}={centre:g} cuts at the centre itself")
    else:
        at = float(at_mm)
        if _on_boundary(tp, axis, at, half):
            notes.append(f"the section at {name} = {at:.2f} mm lies on a domain boundary of the map: "
                         "beads of both domains are in it")
    a0, a1 = tp.ext(c_ax + "0"), tp.ext(c_ax + "1")
    hit = (np.maximum(a0, a1) >= at - half) & (np.minimum(a0, a1) <= at + half)
    e = tp.seg[np.nonzero(tp.ext_mask)[0][hit]]
    a0, a1 = a0[hit], a1[hit]
    b0, b1 = e[h_ax + "0"], e[h_ax + "1"]
    da = a1 - a0
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = np.where(da != 0, (at - half - a0) / da, 0.0)
        tb = np.where(da != 0, (at + half - a0) / da, 1.0)
        length = np.hypot(b1 - b0, da)
        cross = np.where(length > 0, np.abs(da) / length, 1.0)
    t_lo = np.clip(np.minimum(ta, tb), 0, 1)
    t_hi = np.clip(np.maximum(ta, tb), 0, 1)
    p_lo = b0 + t_lo * (b1 - b0)
    p_hi = b0 + t_hi * (b1 - b0)
    # A bead crossing the slab square on shows its width; one running along it, its length.
    pad = 0.5 * e["width_mm"] * cross
    view = (float(lo[hi_i] - MARGIN_MM), float(hi[hi_i] + MARGIN_MM), -0.5, float(hi[2] + 1.0))
    return Section(axis, c_ax, at, half, np.minimum(p_lo, p_hi) - pad, np.maximum(p_lo, p_hi) + pad,
                   e["z1"] - e["height_mm"], e["z1"].astype(float), e["realised"].copy(),
                   e["target"].copy(), view, notes, moved)


def _on_boundary(tp: Toolpath, axis: str, at_mm: float, reach_mm: float) -> bool:
    """Whether the map's target polarity changes across ``|c - at_mm| <= reach_mm`` anywhere over
    the part (sampled: ~200 points along the picture's axis, up to 60 layers, 9 across)."""
    pmap = tp.pole_map
    if pmap is None:
        return False
    lo, hi = tp.bounds_mm()
    hi_i = 0 if axis == "x" else 1
    hs = np.linspace(lo[hi_i], hi[hi_i], 200)
    zs = tp.layers_z_mm - 0.5 * tp.layer_height_mm
    if len(zs) > 60:
        zs = zs[np.linspace(0, len(zs) - 1, 60).round().astype(int)]
    cs = np.linspace(at_mm - reach_mm, at_mm + reach_mm, 9)
    gc, gz, gh = np.meshgrid(cs, zs, hs, indexing="ij")
    pts = np.column_stack([gh.ravel(), gc.ravel(), gz.ravel()]) if axis == "x" else \
        np.column_stack([gc.ravel(), gh.ravel(), gz.ravel()])
    pol = polarity_codes(pmap.polarity_of)[pmap.domain_ids(pts)].reshape(gc.shape)
    return bool(np.any(pol != pol[:1]))


def _off_boundary(tp: Toolpath, axis: str, centre_mm: float, half_mm: float, extent_mm: float
                  ) -> float | None:
    """The centre, or the nearest position (in steps of half a slab, + side first) whose slab and
    half a bead either side of it hold no domain boundary; None if none within MAX_NUDGE_R of the
    extent and MAX_NUDGE_BEADS bead widths."""
    reach = 2.0 * half_mm
    if not _on_boundary(tp, axis, centre_mm, reach):
        return centre_mm
    step = half_mm
    for j in range(1, int(min(MAX_NUDGE_R * extent_mm, MAX_NUDGE_BEADS * 2 * half_mm) / step) + 1):
        for at in (centre_mm + j * step, centre_mm - j * step):
            if not _on_boundary(tp, axis, at, reach):
                return at
    return None


def target_grid(tp: Toolpath, sec: Section, nh: int = 400, nz: int = 240
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The map's domains on an (nz, nh) grid of the section plane (any shape: sampled).

    Returns (h_mm (nh,), z_mm (nz,), domain ids (nz, nh), polarity code per domain) or None without
    a map. Rows go up in Z.
    """
    pmap = tp.pole_map
    if pmap is None:
        return None
    h0, h1, z0, z1 = sec.view_mm
    hs = np.linspace(h0, h1, nh)
    zs = np.linspace(max(z0, 0.0), z1, nz)
    gh, gz = np.meshgrid(hs, zs)
    pts = np.zeros((gh.size, 3))
    if sec.axis == "x":
        pts[:, 0], pts[:, 1] = gh.ravel(), sec.at_mm
    else:
        pts[:, 0], pts[:, 1] = sec.at_mm, gh.ravel()
    pts[:, 2] = gz.ravel()
    dom = pmap.domain_ids(pts).reshape(gh.shape)
    pol = polarity_codes(pmap.polarity_of)
    return hs, zs, dom, pol
