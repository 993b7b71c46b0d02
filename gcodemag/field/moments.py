"""Moments and mass properties of the elements: net moment, sum |m|, per group; mass, centre of
mass and the inertia tensor about it (every element a uniform cuboid of the composite's density)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MassProperties", "mass_properties", "group_moments", "natural_frequency_hz",
           "in_plane_cancellation"]


@dataclass(frozen=True)
class MassProperties:
    volume_mm3: float
    mass_kg: float
    centre_of_mass_mm: tuple[float, float, float]
    inertia_kg_m2: np.ndarray        # (3, 3) about the centre of mass, in the part frame

    def to_dict(self) -> dict:
        return {"volume_mm3": self.volume_mm3, "mass_g": self.mass_kg * 1e3,
                "centre_of_mass_mm": list(self.centre_of_mass_mm),
                "inertia_kg_m2": self.inertia_kg_m2.tolist()}


def mass_properties(centre_mm: np.ndarray, rotation: np.ndarray, dims_mm: np.ndarray,
                    volume_mm3: np.ndarray, density_kg_m3: float) -> MassProperties:
    """Sum of point masses (parallel axes) plus each cuboid's own inertia, rotated to the frame."""
    v = volume_mm3.astype(np.float64)
    vol = float(v.sum())
    mass = v * 1e-9 * density_kg_m3
    total = float(mass.sum())
    if total <= 0:
        return MassProperties(vol, 0.0, (math.nan,) * 3, np.full((3, 3), math.nan))
    com = (centre_mm * mass[:, None]).sum(axis=0) / total
    d = (centre_mm - com) * 1e-3
    d2 = np.einsum("ij,ij->i", d, d)
    inertia = np.eye(3) * float((mass * d2).sum()) - np.einsum("i,ij,ik->jk", mass, d, d)
    s = (dims_mm * 1e-3) ** 2
    own = np.column_stack([s[:, 1] + s[:, 2], s[:, 0] + s[:, 2], s[:, 0] + s[:, 1]]) * (mass / 12.0)[:, None]
    inertia += np.einsum("nab,nb,ncb->ac", rotation, own, rotation)
    return MassProperties(vol, total, tuple(float(x) for x in com), inertia)


def group_moments(moment_a_m2: np.ndarray, keys: np.ndarray) -> dict[int, dict]:
    """Per key: net moment vector, sum |m| and the element count."""
    out: dict[int, dict] = {}
    if not len(keys):
        return out
    uniq, inv = np.unique(keys, return_inverse=True)
    mag = np.linalg.norm(moment_a_m2, axis=1)
    net = np.column_stack([np.bincount(inv, weights=moment_a_m2[:, a], minlength=len(uniq))
                           for a in range(3)])
    tot = np.bincount(inv, weights=mag, minlength=len(uniq))
    cnt = np.bincount(inv, minlength=len(uniq))
    for k, key in enumerate(uniq.tolist()):
        out[key] = {"net_a_m2": net[k].tolist(), "sum_abs_a_m2": float(tot[k]), "elements": int(cnt[k])}
    return out


def natural_frequency_hz(moment_a_m2: float, field_t: float, inertia_kg_m2: float) -> float:
    """fn = sqrt(m B / I) / (2 pi): small oscillations about the field direction."""
    if inertia_kg_m2 <= 0 or not math.isfinite(inertia_kg_m2):
        return math.nan
    return math.sqrt(max(moment_a_m2 * field_t, 0.0) / inertia_kg_m2) / (2 * math.pi)


def in_plane_cancellation(moment_a_m2: np.ndarray) -> tuple[float, float]:
    """(|sum m_xy|, sum |m_xy|) of moments in the printer's layer plane."""
    xy = moment_a_m2[:, :2]
    return float(np.linalg.norm(xy.sum(axis=0))), float(np.linalg.norm(xy, axis=1).sum())
