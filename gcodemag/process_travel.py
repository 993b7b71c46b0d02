"""The coil off over long travel (``coil_off_on_travel_mm``): where in a chunk it goes.

A gap between two extrusions longer than the limit gets a coil-off: right after the gap's last
input coil command that can switch the coil on, if there is one, else right after the extrusion. A
gap that began in the previous chunk switches off at the start of the held-back stretch.

:class:`TravelCoilOff` is the part of :class:`gcodemag.process_emit.CoilEmitter` that does this; it
uses the emitter's held-back stretch (``_carry``, ``_stretch_state``, ``_carry_travel_parts``) and
steps (``_off_lines``, ``_drop_carry_offs``).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

__all__ = ["TravelCoilOff"]


class TravelCoilOff:
    """Long travels and their coil-offs (a base class of the coil emitter)."""

    def _long_travels(self, tidx, lens, idx, limit, on_in=()) -> list[tuple[int, float, int]]:
        """(line where the off goes, travel mm, next row) for every gap between extrusions longer
        than limit; ``tidx``, ``lens``: line index and length of the chunk's travel moves. The off
        goes right after the gap's last input coil command that can switch the coil on (``on_in``,
        sorted line indices), if there is one, else right after the extrusion."""
        # Each gap's length is math.fsum of its moves' lengths (the travel begun in the previous
        # chunk carried as its parts, not their sum): correctly rounded whatever the grouping, so
        # the off and the "travel of N mm" text do not depend on where a chunk ends.
        lens = lens.tolist() if hasattr(lens, "tolist") else list(lens)
        out = []
        bounds = [-1] + list(idx)
        for k in range(len(bounds)):
            a = bounds[k]
            b = bounds[k + 1] if k + 1 < len(bounds) else None
            lo = int(np.searchsorted(tidx, a, side="right"))
            if b is None:
                self._carry_travel_parts.extend(lens[lo:])
                break
            parts = lens[lo:int(np.searchsorted(tidx, b))]
            if k == 0:
                parts = self._carry_travel_parts + parts
                self._carry_travel_parts = []
            dist = math.fsum(parts)
            j = bisect.bisect_left(on_in, b) - 1
            last_on = on_in[j] if j >= 0 and on_in[j] > a else None
            if k == 0:
                if dist > limit and last_on is not None:
                    out.append((last_on + 1, dist, k))  # the input switched the coil in this chunk
                elif dist > limit and self._carry is not None and self._stretch_state != "off":
                    # The travel began in the previous chunk: switch off at the held-back start.
                    # Pause coil-offs held back after it are then moot (as within one chunk).
                    self._drop_carry_offs()
                    self._carry[:0] = self._off_lines(f"travel of {dist:.1f} mm")
                    self._stretch_state = "off"
                continue
            if dist > limit:
                out.append((a + 1 if last_on is None else last_on + 1, dist, k))
        return out
