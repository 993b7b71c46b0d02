"""The streaming core of :func:`~gcodemag.sim.simulate` and :func:`~gcodemag.sim.check`.

One pass over the file, chunk by chunk, in four stages that each keep only a bounded tail:

1. **read** (:class:`.events.EventReader`): the reader's moves, the planner statics of every block
   (:func:`.planner.block_statics`), the pole-map domain of every extrusion (:mod:`.targets`, from
   point membership alone), and the events (limit commands, drains and dwells, coil requests, fan,
   layers);
2. **time** (:class:`.timing.MoveTimer`): :class:`.planner.StreamPlanner` gives the speeds of the
   blocks whose look-ahead is final (about ``planner_blocks`` behind the reader), then their start
   and end times; the layer and line-range times and the fan times are taken here;
3. **switch** (:class:`.switching.CoilSwitcher`): the coil requests whose move times are known
   become switch times by the ``coil.sync`` model (Klipper's minimum interval gating is a small
   state machine);
4. **place** (:class:`.placing.MovePlacer`): the moves that no future switch can reach (they end
   before the earliest time a request not yet timed could switch the coil) get their realised
   polarity, misplaced length, their pieces along the bead, the boundary matching and the short
   domains, each map domain's length and correct length, and the runs of one target polarity that
   are never realised, into accumulators.

What stays for the whole file is small: the applied switches (17 bytes each) and fan changes, the
layers, the line-range times, the top-N worst cases. With ``keep=True`` (:func:`simulate`, for the
preview and the guard) the placed per-move rows and pieces are kept as well.
"""

from __future__ import annotations

import numpy as np

from ..profiles import Profile
from .events import EventReader
from .placing import MovePlacer
from .rows import POL_CODE
from .summary import summarise
from .switching import CoilSwitcher
from .timing import MoveTimer

__all__ = ["Core"]


class Core:
    """Feed chunks of lines with :meth:`feed`, then :meth:`finish` for the results."""

    CHUNK_LINES = 16384

    def __init__(self, profile: Profile, pmap=None, *, file: str = "<input>", keep: bool = False,
                 with_stop_baseline: bool = True, line_range: int | None = None):
        self.profile = profile
        self.pmap = pmap
        self.file = file
        self.keep = keep
        pol_code = (np.array([POL_CODE[p] for p in pmap.polarity_of], dtype=np.int8)
                    if pmap is not None else None)
        with_baseline = profile.sync == "stop" and with_stop_baseline
        self.events = EventReader(profile, pmap, pol_code, file=file, with_baseline=with_baseline)
        self.timer = MoveTimer(self.events, self.events.limits.planner_blocks,
                               with_baseline=with_baseline, line_range=line_range)
        self.switcher = CoilSwitcher(profile, self.events, self.timer, keep=keep)
        coil = profile["coil"]
        min_interval_s = float(coil["min_interval_s"])
        self.placer = MovePlacer(pmap, pol_code, self.switcher,
                                 switch_time_s=float(coil["switch_time_s"]),
                                 transition_mm=float(coil["transition_mm"]),
                                 gap_s=min_interval_s if profile.sync == "inline" else 0.0, keep=keep)

    def feed(self, buf: list[str]) -> None:
        chunk = self.events.read(buf)
        if chunk is not None:
            self.placer.unplaced_splits.update(chunk.splits)
            self.placer.add_timed(self.timer.feed(chunk))
        self._advance(final=False)

    def _advance(self, final: bool) -> None:
        low = self.switcher.advance(final)
        self.placer.advance(low, final)

    def finish(self) -> dict:
        self.placer.add_timed(self.timer.finish())
        self._advance(final=True)
        end_extra = sum(self.events.dwell_before_s.values())   # dwells after the last move
        total = self.timer.timed_end_s + end_extra
        self.placer.finish()
        return summarise(self, total)
