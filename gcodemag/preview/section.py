"""The side view's geometry, without plotting: beads that cross a thin vertical slab, and the map's
target sampled in the section plane. Drawn by :func:`render.side_view` (PNG/SVG) and by the HTML
report's canvas."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..polemap.model import polarity_codes
from .data import Toolpath

__all__ = ["Section", "side_section", "target_grid", "MARGIN_MM"]

MARGIN_MM = 2.0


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

    @property
    def mismatch(self) -> np.ndarray:
        return (self.target >= 0) & (self.realised != self.target)


def side_section(tp: Toolpath, axis: str = "x", at_mm: float | None = None) -> Section:
    """The beads of a section along ``axis`` ("x" or "y") at the part's centre (or ``at_mm``)."""
    from ..errors import InputError
    if axis not in ("x", "y"):
        raise InputError(f"side axis must be x or y, not {axis!r}")
    lo, hi = tp.bounds_mm()
    h_ax, c_ax = ("x", "y") if axis == "x" else ("y", "x")
    hi_i, ci = (0, 1) if axis == "x" else (1, 0)
    at = float((lo[ci] + hi[ci]) / 2.0) if at_mm is None else float(at_mm)
    ext = tp.extrusions
    w_typ = float(np.median(ext["width_mm"])) if len(ext) else 0.45
    half = max(0.5 * w_typ, 0.2)
    a0, a1 = ext[c_ax + "0"], ext[c_ax + "1"]
    hit = (np.maximum(a0, a1) >= at - half) & (np.minimum(a0, a1) <= at + half)
    e = ext[hit]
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
                   e["target"].copy(), view)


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
