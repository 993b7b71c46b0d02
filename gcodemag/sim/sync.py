"""When the coil really switches, given the profile's ``sync`` model (computed, request by request
as the move times become known, by :class:`gcodemag.sim.switching.CoilSwitcher`; here the result type).

- ``stop``: the firmware drains the planner first (Marlin M3/M4/M5, M400 + M42): the switch is at the
  end of the move before the command, and the head stops there (the planner sees a drain).
- ``inline``: the switch is carried with the motion to the end of the move before the command, without
  stopping (Klipper SET_PIN, RepRapFirmware M42). A firmware minimum interval (``min_interval_s``,
  Klipper output_pin: 0.1 s) delays a change to at least that long after the previous one, and a
  request arriving while one is still pending replaces it (the pending value is dropped).
- ``immediate``: the command runs when it is parsed, while the earlier moves are still queued
  (Marlin M42 without M400). Marlin's ring of ``planner_blocks`` (BLOCK_BUFFER_SIZE) blocks holds at
  most ``planner_blocks - 1`` of them (``Marlin/src/module/planner.h``, ``moves_free()``), so the
  switch lands at the end of the move ``planner_blocks`` moves before the command: 15 moves early
  with the usual 16 (fewer right after a drain, when the queue is still filling).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Switches"]


@dataclass
class Switches:
    """Applied coil changes, in time order."""

    t_s: np.ndarray          # (m,) when the coil state changes
    pol: np.ndarray          # (m,) int8 0 off, 1 N, 2 S
    duty_r: np.ndarray       # (m,) float
    line: np.ndarray         # (m,) int line of the command that caused it (int32 from the core)
    requested: int = 0
    delayed: list[tuple[int, float]] = field(default_factory=list)   # (line, delay_s)
    dropped: list[int] = field(default_factory=list)                 # lines whose change vanished
    too_close: list[tuple[int, int, float]] = field(default_factory=list)  # (line_a, line_b, dt_s)
