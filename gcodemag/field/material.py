"""The ink's magnetisation and density from a profile's ``[material]`` section.

M0 = alignment x powder volume fraction x Mr, with Mr = Br / mu0 of the powder's material
(MAGNETICS.md "Magnetisation"). At the shipped figures (1.8:1 by weight, NdFeB 7.5 and silicone
1.1 g/cm3, Br 1.0 T, alignment 0.6) that is a 20.9 vol% ink of 2.44 g/cm3 with M0 of about 100 kA/m;
every figure but the weight ratio is assumed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from ..errors import InputError

__all__ = ["Material", "MU0", "material_from_profile"]

MU0 = 4e-7 * math.pi  # T m / A (the pre-2019 exact value; the difference is 1e-10)


@dataclass(frozen=True)
class Material:
    """The composite ink. ``magnetisation_a_m`` is M0 of fully laid material (A/m)."""

    powder_per_binder_by_weight: float
    powder_density_g_cm3: float
    binder_density_g_cm3: float
    particle_remanence_t: float
    alignment_r: float
    magnetisation_given_ka_m: float | None = None
    filament_diameter_mm: float | None = None
    bead_width_mm: float = 0.45
    bead_height_mm: float | None = None

    @property
    def volume_fraction_r(self) -> float:
        """Powder volume over ink volume (the weight ratio turned into volumes)."""
        vp = self.powder_per_binder_by_weight / self.powder_density_g_cm3
        vb = 1.0 / self.binder_density_g_cm3
        return vp / (vp + vb)

    @property
    def weight_fraction_r(self) -> float:
        w = self.powder_per_binder_by_weight
        return w / (1.0 + w)

    @property
    def density_kg_m3(self) -> float:
        """The composite's density (mass per volume of ink, both parts)."""
        phi = self.volume_fraction_r
        g_cm3 = phi * self.powder_density_g_cm3 + (1 - phi) * self.binder_density_g_cm3
        return g_cm3 * 1000.0

    @property
    def magnetisation_a_m(self) -> float:
        if self.magnetisation_given_ka_m is not None:
            return self.magnetisation_given_ka_m * 1e3
        return self.alignment_r * self.volume_fraction_r * self.particle_remanence_t / MU0

    @property
    def polarisation_t(self) -> float:
        """J = mu0 M0, what magpylib takes."""
        return MU0 * self.magnetisation_a_m

    def to_dict(self) -> dict:
        return {"powder_per_binder_by_weight": self.powder_per_binder_by_weight,
                "powder_density_g_cm3": self.powder_density_g_cm3,
                "binder_density_g_cm3": self.binder_density_g_cm3,
                "particle_remanence_t": self.particle_remanence_t, "alignment_r": self.alignment_r,
                "magnetisation_given_ka_m": self.magnetisation_given_ka_m,
                "volume_fraction_r": self.volume_fraction_r, "weight_fraction_r": self.weight_fraction_r,
                "density_kg_m3": self.density_kg_m3, "m0_a_m": self.magnetisation_a_m}

    def text(self) -> str:
        src = ("given" if self.magnetisation_given_ka_m is not None else
               f"= {self.alignment_r:g} alignment x {self.volume_fraction_r * 100:.1f} vol% x Br "
               f"{self.particle_remanence_t:g} T / mu0")
        return (f"ink {self.powder_per_binder_by_weight:g}:1 by weight -> {self.volume_fraction_r * 100:.1f} "
                f"vol% powder, {self.density_kg_m3 / 1000:.2f} g/cm3; M0 {self.magnetisation_a_m / 1e3:.1f} "
                f"kA/m ({src})")


def material_from_profile(section: Mapping, *, m0_ka_m: float | None = None) -> Material:
    """The profile's ``[material]`` (defaults filled in by the profile schema); ``m0_ka_m``
    overrides M0 (the ``--m0`` option)."""
    given = m0_ka_m if m0_ka_m is not None else section.get("magnetisation_ka_m")
    if given is not None and (not math.isfinite(given) or given < 0):
        raise InputError(f"M0 must be a finite number >= 0 kA/m, not {given!r}")
    return Material(float(section["powder_per_binder_by_weight"]), float(section["powder_density_g_cm3"]),
                    float(section["binder_density_g_cm3"]), float(section["particle_remanence_t"]),
                    float(section["alignment_r"]), None if given is None else float(given),
                    section.get("filament_diameter_mm"), float(section["bead_width_mm"]),
                    section.get("bead_height_mm"))
