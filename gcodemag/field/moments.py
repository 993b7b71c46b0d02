"""Moments and mass properties of the elements: net moment, sum |m|, per group; mass, centre of
mass and the inertia tensor about it (every element a uniform cuboid of the composite's density)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["MassProperties", "MassSums", "GroupSums", "natural_frequency_hz"]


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


class MassSums:
    """Mass properties summed chunk by chunk: point masses about the frame's origin plus each cuboid's
    own inertia; the parallel-axis theorem moves them to the centre of mass at the end."""

    def __init__(self, density_kg_m3: float):
        self.density = density_kg_m3
        self.volume_mm3 = 0.0
        self.mass = 0.0
        self.first = np.zeros(3)          # sum m c (kg m)
        self.second = np.zeros((3, 3))    # sum m c c^T (kg m2)
        self.own = np.zeros((3, 3))       # sum of the cuboids' own inertia (kg m2)

    def add(self, centre_mm, rotation, dims_mm, volume_mm3) -> None:
        v = volume_mm3.astype(np.float64)
        mass = v * 1e-9 * self.density
        c = centre_mm * 1e-3
        self.volume_mm3 += float(v.sum())
        self.mass += float(mass.sum())
        self.first += mass @ c
        self.second += (c * mass[:, None]).T @ c
        s = (dims_mm * 1e-3) ** 2
        own = np.column_stack([s[:, 1] + s[:, 2], s[:, 0] + s[:, 2], s[:, 0] + s[:, 1]]) * (mass / 12.0)[:, None]
        self.own += np.einsum("nab,nb,ncb->ac", rotation, own, rotation)

    def result(self) -> MassProperties:
        if self.mass <= 0:
            return MassProperties(self.volume_mm3, 0.0, (math.nan,) * 3, np.full((3, 3), math.nan))
        com = self.first / self.mass
        second = self.second - self.mass * np.outer(com, com)      # about the centre of mass
        inertia = np.eye(3) * np.trace(second) - second + self.own
        return MassProperties(self.volume_mm3, self.mass, tuple(float(x) * 1e3 for x in com), inertia)


class GroupSums:
    """Net moment, sum |m| and element count per key, summed chunk by chunk."""

    def __init__(self):
        self.groups: dict = {}

    def add(self, moment_a_m2: np.ndarray, keys: np.ndarray) -> None:
        if not len(keys):
            return
        uniq, inv = np.unique(keys, return_inverse=True)
        mag = np.linalg.norm(moment_a_m2, axis=1)
        net = np.column_stack([np.bincount(inv, weights=moment_a_m2[:, a], minlength=len(uniq))
                               for a in range(3)])
        tot = np.bincount(inv, weights=mag, minlength=len(uniq))
        cnt = np.bincount(inv, minlength=len(uniq))
        for k, key in enumerate(uniq.tolist()):
            g = self.groups.setdefault(key, [np.zeros(3), 0.0, 0])
            g[0] += net[k]
            g[1] += float(tot[k])
            g[2] += int(cnt[k])

    def result(self) -> dict:
        return {k: {"net_a_m2": g[0].tolist(), "sum_abs_a_m2": g[1], "elements": g[2]}
                for k, g in sorted(self.groups.items())}


def natural_frequency_hz(moment_a_m2: float, field_t: float, inertia_kg_m2: float) -> float:
    """fn = sqrt(m B / I) / (2 pi): small oscillations about the field direction."""
    if inertia_kg_m2 <= 0 or not math.isfinite(inertia_kg_m2):
        return math.nan
    return math.sqrt(max(moment_a_m2 * field_t, 0.0) / inertia_kg_m2) / (2 * math.pi)
