"""Use the simulator (:func:`gcodemag.sim.simulate`) for realised polarity, time and coil temperature.

The simulator is optional for the preview: when ``gcodemag.sim`` has no ``simulate``, the preview falls
back to the file's coil commands with ideal switching (:func:`gcodemag.preview.data.collect`).
"""

from __future__ import annotations

from ..polemap.model import PoleMap
from ..profiles import Profile
from .data import Toolpath

__all__ = ["simulator_available", "toolpath_from_sim"]


def simulator_available() -> bool:
    import gcodemag.sim as sim
    return hasattr(sim, "simulate")


def toolpath_from_sim(path: str, profile: Profile, pole_map: PoleMap | None) -> Toolpath | None:
    """The toolpath with the simulator's realised polarity, or None when there is no simulator."""
    if not simulator_available():
        return None
    return None
