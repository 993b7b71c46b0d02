"""Predict the printed part's magnetic moment, mass properties and field from its G-code.

>>> import gcodemag
>>> r = gcodemag.field("capsule.mag.gcode", pole_map="capsule-nssn-snns.toml")  # doctest: +SKIP
>>> r.moment_a_m2, r.sum_abs_a_m2, r.mass.mass_kg  # doctest: +SKIP

Every bead of the realised toolpath (the simulator's polarity per stretch) becomes cuboid elements of
at most 0.5 mm, magnetised by a direction model with the ink's M0 from the profile's ``[material]``.
B is magpylib's exact cuboid field near an element and a numpy dipole sum farther away.
"""

from .api import PAPER_ACTUATION_T, field
from .result import FieldResult, compare_text

__all__ = ["field", "FieldResult", "compare_text", "PAPER_ACTUATION_T"]
