"""B at observer points from magnetised cuboid elements: exact cuboids near, point dipoles far.

Near an element (centre closer than ``switch_mm``) its field is magpylib's closed form for a
uniformly magnetised cuboid (``magpylib.core.magnet_cuboid_Bfield``, surface-charge formula, SI and
unit-free in length); farther away a point dipole of the same moment, summed with numpy. The switch is at
6 mm: there a 0.5 x 0.45 x 0.2 mm element's dipole field is within 0.3 % of its cuboid field in any
direction (0.6 % at 4 mm; MAGNETICS.md has 0.23 % at 4 mm for a 0.4 mm bead on one direction), and
whole sums on the shipped samples are within 0.5 % of all-cuboid sums (at 5 mm the capsule's bore
had a point at 0.62 %, where the field of its domains nearly cancels). Observers and elements are taken in blocks of at most ``PAIRS_PER_BLOCK`` pairs, so
memory stays bounded whatever the file's size.
"""

from __future__ import annotations

import numpy as np

from .material import MU0

__all__ = ["Sources", "b_field", "SWITCH_MM", "PAIRS_PER_BLOCK"]

#: Element centre to observer distance below which the cuboid formula is used, mm.
SWITCH_MM = 6.0
PAIRS_PER_BLOCK = 1_000_000
_ELEMENTS_PER_BLOCK = 250_000
_NUDGES_MM = (np.array([1.3e-6, 0.7e-6, 1.1e-6]), np.array([-0.9e-6, 1.7e-6, -1.4e-6]))
_K_DIPOLE = MU0 / (4 * np.pi) * 1e9   # lengths in mm: 1/r^3 in mm^-3 is 1e9 m^-3


class Sources:
    """Elements as field sources in one frame (mm): centres, moments (A m2), the rotation whose
    columns are each cuboid's axes, its sides (mm) and its polarisation J (T)."""

    def __init__(self, centre_mm, moment_a_m2, rotation, dims_mm, polarisation_t):
        keep = np.linalg.norm(moment_a_m2, axis=1) > 0
        self.c = np.ascontiguousarray(centre_mm[keep], dtype=np.float64)
        self.m = np.ascontiguousarray(moment_a_m2[keep], dtype=np.float64)
        self.rot = np.ascontiguousarray(rotation[keep], dtype=np.float64)
        self.dims = np.ascontiguousarray(dims_mm[keep], dtype=np.float64)
        self.j = np.ascontiguousarray(polarisation_t[keep], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.m)


def b_field(src: Sources, observers_mm: np.ndarray, *, switch_mm: float = SWITCH_MM,
            stats: dict | None = None) -> np.ndarray:
    """B (k, 3) in tesla at the observers (k, 3), in the sources' frame.

    ``switch_mm=inf`` gives all-cuboid sums, ``0`` all-dipole sums (the tests' references).
    ``stats`` (optional) receives the number of cuboid and dipole pairs."""
    obs = np.ascontiguousarray(np.asarray(observers_mm, dtype=np.float64).reshape(-1, 3))
    out = np.zeros_like(obs)
    n_near = n_far = 0
    for a in range(0, len(src), _ELEMENTS_PER_BLOCK):
        b = min(a + _ELEMENTS_PER_BLOCK, len(src))
        c, m = src.c[a:b], src.m[a:b]
        cT, mT = np.ascontiguousarray(c.T), np.ascontiguousarray(m.T)
        c2 = np.einsum("ij,ij->i", c, c)
        mc = np.einsum("ij,ij->i", m, c)
        per = max(1, PAIRS_PER_BLOCK // (b - a))
        for i in range(0, len(obs), per):
            o = obs[i:i + per]
            # |o - c|^2 and m.(o - c) by matrix products: O(k n) scalars, no (k, n, 3) arrays
            r2 = o @ (-2.0 * cT)
            r2 += c2
            r2 += np.einsum("ij,ij->i", o, o)[:, None]
            near = r2 < switch_mm * switch_mm
            r2[near] = 1.0
            inv3 = np.sqrt(r2)
            inv3 *= r2
            np.reciprocal(inv3, out=inv3)
            inv3[near] = 0.0
            w = o @ mT
            w -= mc
            w *= inv3
            w /= r2
            far = 3.0 * (o * w.sum(axis=1)[:, None] - w @ c) - inv3 @ m
            out[i:i + per] += _K_DIPOLE * far
            ii, jj = np.nonzero(near)
            if len(ii):
                out[i:i + per] += _cuboids(src, o, ii, jj + a, len(o))
            n_near += len(ii)
            n_far += near.size - len(ii)
    if stats is not None:
        stats["cuboid_pairs"] = stats.get("cuboid_pairs", 0) + n_near
        stats["dipole_pairs"] = stats.get("dipole_pairs", 0) + n_far
    return out


def _cuboids(src: Sources, o, ii, jj, k) -> np.ndarray:
    """Sum over the (observer ii, element jj) pairs of the cuboid's exact field."""
    from magpylib.core import magnet_cuboid_Bfield
    out = np.zeros((k, 3))
    step = 200_000
    for s in range(0, len(ii), step):
        i, j = ii[s:s + step], jj[s:s + step]
        rot = src.rot[j]
        rt = rot.transpose(0, 2, 1)
        local = (rt @ (o[i] - src.c[j])[:, :, None])[:, :, 0]     # R^T (o - c)
        jl = (rt @ src.j[j][:, :, None])[:, :, 0]
        with np.errstate(all="ignore"):
            bl = magnet_cuboid_Bfield(local, src.dims[j], jl)
            # An observer on an element's edge (where tiled elements meet) is on the formula's log
            # singularity; every element sharing that edge has it, so all of them are taken at one
            # nudged observer, where their singular parts cancel as they do in the solid they tile.
            for nudge in _NUDGES_MM:
                bad = ~np.all(np.isfinite(bl), axis=1)
                if not bad.any():
                    break
                moved = (rt[bad] @ (o[i[bad]] + nudge - src.c[j[bad]])[:, :, None])[:, :, 0]
                bl[bad] = magnet_cuboid_Bfield(moved, src.dims[j[bad]], jl[bad])
            bl[~np.all(np.isfinite(bl), axis=1)] = 0.0
        bg = (rot @ bl[:, :, None])[:, :, 0]
        for ax in range(3):
            out[:, ax] += np.bincount(i, weights=bg[:, ax], minlength=k)
    return out
