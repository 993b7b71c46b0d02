"""Toolpath simulator: motion timeline, firmware coil timing, placement, coil duty and temperature.

>>> from gcodemag.sim import check
>>> report = check("part.mag.gcode", "bar-snns.toml", profile="sandraw-s180")  # doctest: +SKIP
>>> report.ok, report.summary["fidelity_r"], report.summary["total_time_s"]  # doctest: +SKIP

:func:`simulate` is the pure core (lines in, :class:`SimResult` out); :func:`check` reads a file and
evaluates the profile's limits; :func:`apply_thermal_guard` (in :mod:`.guard`) edits processed lines so
the coil stays within its limits; :func:`fit_coil` (in :mod:`.fit`) fits thermal figures to a
measured heating curve.

Units are in the names, as docs/units.md sets them out for the whole package: ``_mm``, ``_s``,
``_mm_s``, ``_mm_s2``, ``_c``, and ``_r`` for ratios 0..1.
"""

from .timeline import POL_CODE, POL_NAME, SIM_DTYPE, SimResult, simulate
from .report import CheckReport, LimitResult, check, evaluate_limits, format_time

__all__ = ["simulate", "SimResult", "SIM_DTYPE", "POL_CODE", "POL_NAME", "check", "CheckReport",
           "LimitResult", "evaluate_limits", "format_time", "apply_thermal_guard", "GuardReport",
           "fit_coil", "CoilFit"]


def __getattr__(name):
    # guard and fit are loaded on first use: check does not need them.
    if name in ("apply_thermal_guard", "GuardReport"):
        from . import guard
        return getattr(guard, name)
    if name in ("fit_coil", "CoilFit"):
        from . import fit
        return getattr(fit, name)
    raise AttributeError(name)
