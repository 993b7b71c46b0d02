"""``simulate``: G-code lines -> motion timeline, coil timeline, placement and coil temperature.

The work is done by the streaming core (:class:`.core.Core`), one pass over the lines chunk by chunk
with bounded state; :func:`simulate` also keeps the per-move rows (``SimResult.moves``) and the pieces
of the moves that cross a domain boundary, for the preview and the guard. :func:`gcodemag.sim.check`
runs the same core without keeping them, in memory that does not grow with the file's moves.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import islice
from typing import Iterable

import numpy as np

from ..polemap.model import PoleMap
from ..profiles import Profile
from ..frame import Placement, place_map
from .core import Core
from .rows import POL_CODE, POL_NAME, SIM_DTYPE
from .sync import Switches
from .thermal import Segment

__all__ = ["SIM_DTYPE", "SimResult", "simulate", "POL_CODE", "POL_NAME", "run"]

CHUNK_LINES = Core.CHUNK_LINES


@dataclass
class SimResult:
    """Everything :func:`simulate` found. Arrays are numpy; see :data:`SIM_DTYPE` for ``moves``."""

    moves: np.ndarray
    total_time_s: float
    layers: list[tuple[float, int, int, float, float]]   # (z_mm, first_line, last_line, t0_s, t1_s)
    coil: dict[str, np.ndarray]          # t_s, temp_c, on (thermal samples); sw_t_s, sw_pol, sw_duty_r
    summary: dict
    switches: Switches
    features: list[str] = field(default_factory=list)
    lines: int = 0
    filament_diameter_mm: float = 1.75
    splits: dict[int, list] = field(default_factory=dict)
    pole_map: PoleMap | None = None
    #: constant (duty, fan) stretches of the coil, for the thermal model and the guard
    thermal_segments: list[Segment] = field(default_factory=list)
    #: line-range times computed while streaming ({every_lines: [(first, last, t0, t1), ...]}),
    #: for results without per-move rows (:func:`gcodemag.sim.check`)
    line_times: dict[int, list] = field(default_factory=dict)

    def time_at_line(self, line: int) -> float:
        """Estimated time (s) at which a G-code line starts executing."""
        k = int(np.searchsorted(self.moves["line"], line, side="left"))
        if k >= len(self.moves):
            return self.total_time_s
        return float(self.moves["t0_s"][k])

    def line_ranges(self, every_lines: int = 1000) -> list[tuple[int, int, float, float]]:
        """(first_line, last_line, t_start_s, t_end_s) for consecutive ranges of ``every_lines`` lines."""
        if every_lines in self.line_times:
            return list(self.line_times[every_lines])
        out = []
        if not self.lines:
            return out
        if not len(self.moves) and self.line_times:
            raise ValueError(f"line ranges of {every_lines} lines were not computed: this result has no "
                             f"per-move rows (pass line_range={every_lines} to check)")
        starts = np.arange(1, self.lines + 1, every_lines)
        lines = self.moves["line"]
        k = np.searchsorted(lines, starts, side="left")
        t = np.where(k < len(lines), self.moves["t0_s"][np.minimum(k, max(len(lines) - 1, 0))]
                     if len(lines) else 0.0, self.total_time_s)
        t_end = np.append(t[1:], self.total_time_s)
        for a, t_a, t_b in zip(starts.tolist(), t.tolist(), t_end.tolist()):
            out.append((a, min(a + every_lines - 1, self.lines), t_a, t_b))
        return out


def simulate(lines: Iterable[str], profile: Profile, pole_map: PoleMap | None = None, *,
             file: str = "<input>", with_stop_baseline: bool = True) -> SimResult:
    """Run the timeline, the coil model and the placement check over G-code lines.

    Parameters
    ----------
    lines : iterable of str
        The G-code, line by line (a processed file, or any slicer file: then the coil is simply off).
    profile : Profile
        Firmware sync model, planner limits, coil and thermal figures, limits.
    pole_map : PoleMap, optional
        Target polarities. A map with ``frame = "part"`` is placed at the offset in the file's
        header when the file was processed for it, else on the part's extrusions the way
        ``gcodemag process`` places it (:func:`gcodemag.frame.place_map`).
    with_stop_baseline : bool
        For ``sync = "stop"``, plan the file a second time without the coil stops to report the time
        they add.
    """
    if pole_map is not None and pole_map.frame == "part" and not isinstance(lines, (list, tuple)):
        lines = list(lines)   # read twice: once for the part's centre
    return run(lambda: lines, profile, pole_map, file=file, keep=True,
               with_stop_baseline=with_stop_baseline)


def run(open_lines, profile: Profile, pole_map: PoleMap | None = None, *, file: str = "<input>",
        keep: bool = False, with_stop_baseline: bool = True, line_range: int | None = None
        ) -> SimResult:
    """The core over the lines ``open_lines()`` gives (an iterable, or a context manager giving
    one; called twice for a ``frame = "part"`` map). ``keep``: keep the per-move rows and pieces."""
    pmap = pole_map
    placement: Placement | None = None
    if pmap is not None and pmap.frame == "part":
        with _lines(open_lines) as lines:
            placement = place_map(lines, pmap, file=file, firmware=profile.firmware)
        pmap = placement.apply(pmap)
    core = Core(profile, pmap, file=file, keep=keep, with_stop_baseline=with_stop_baseline,
                line_range=line_range)
    with _lines(open_lines) as lines:
        it = iter(lines)
        while True:
            chunk = list(islice(it, CHUNK_LINES))
            core.feed(chunk)
            if len(chunk) < CHUNK_LINES:
                break
    out = core.finish()
    summary = out["summary"]
    summary["frame_offset_mm"] = list(placement.offset_mm) if placement else None
    summary["frame_offset_source"] = placement.source if placement else None
    summary["warnings"] = list(placement.warnings) if placement else []
    if keep:
        moves = _join(core.placer.kept_rows, SIM_DTYPE)
        splits = core.placer.kept_splits
    else:
        moves = np.zeros(0, dtype=SIM_DTYPE)
        splits = {}
    return SimResult(moves, out["total"], out["layers"], out["coil"], summary, out["switches"],
                     list(core.events.reader.features), core.events.n_lines,
                     core.events.filament_diameter_mm, splits, pmap,
                     out["segments"], out["line_times"])


class _lines:
    """``with _lines(f) as lines``: f() may return an iterable or a context manager."""

    def __init__(self, open_lines):
        self.obj = open_lines()
        self.cm = hasattr(self.obj, "__enter__") and not isinstance(self.obj, (list, tuple))

    def __enter__(self):
        return self.obj.__enter__() if self.cm else self.obj

    def __exit__(self, *exc):
        if self.cm:
            return self.obj.__exit__(*exc)
        return False


def _join(parts: list[np.ndarray], dtype) -> np.ndarray:
    """Concatenate chunk arrays, freeing each as it is copied (peak: the result plus one chunk)."""
    out = np.empty(sum(len(p) for p in parts), dtype=dtype)
    pos = 0
    parts.reverse()
    while parts:
        p = parts.pop()
        out[pos:pos + len(p)] = p
        pos += len(p)
    return out
