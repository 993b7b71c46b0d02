"""Bead laid down while the coil's field is still changing: from each change of state until the
switch time (plus the transition length) has passed, or the next change comes first. Times become
bead positions through each move's own motion profile (:func:`.planner.distance_at`)."""

from __future__ import annotations

import numpy as np


__all__ = ["UndefinedTally", "distances_at"]


def distances_at(tau_s, L, a, v_in, v_out, v_nom) -> np.ndarray:
    """:func:`.planner.distance_at` over arrays: the distance ``tau_s`` seconds into each block."""
    tau_s, L, a, v_in, v_out, v_nom = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in
                                                            (tau_s, L, a, v_in, v_out, v_nom)))
    a = np.where(a > 0, a, 1.0)
    s_acc = (v_nom ** 2 - v_in ** 2) / (2 * a)
    s_dec = (v_nom ** 2 - v_out ** 2) / (2 * a)
    cruise = s_acc + s_dec <= L
    v_top = np.where(cruise, v_nom, np.sqrt(np.maximum((2 * a * L + v_in ** 2 + v_out ** 2) / 2.0, 0.0)))
    s_acc = np.where(cruise, s_acc, (v_top ** 2 - v_in ** 2) / (2 * a))
    s_dec = np.where(cruise, s_dec, (v_top ** 2 - v_out ** 2) / (2 * a))
    t_acc = (v_top - v_in) / a
    with np.errstate(divide="ignore", invalid="ignore"):
        t_cr = np.where(v_top > 0, (L - s_acc - s_dec) / np.where(v_top > 0, v_top, 1.0), 0.0)
    td = tau_s - t_acc - t_cr
    t_dec = (v_top - v_out) / a
    out = np.where(tau_s < t_acc, v_in * tau_s + 0.5 * a * tau_s ** 2,
                   np.where(tau_s < t_acc + t_cr, s_acc + v_top * (tau_s - t_acc),
                            np.where(td >= t_dec, L,
                                     np.minimum(L, s_acc + v_top * t_cr + v_top * td - 0.5 * a * td ** 2))))
    return np.where((L <= 0) | (tau_s <= 0), 0.0, out)


class UndefinedTally:
    def __init__(self, switch_time_s: float, transition_mm: float):
        self.switch_time_s = switch_time_s
        self.transition_mm = transition_mm
        self.from_t_s: list[float] = []   # change times waiting for their bead position
        self.to_t_s: list[float] = []     # the same + switch time
        self.from_mm: list[float] = []    # bead positions of both, waiting to be paired
        self.to_mm: list[float] = []
        self.undefined_mm = 0.0

    def add_changes(self, t_s: list[float]) -> None:
        self.from_t_s.extend(t_s)
        self.to_t_s.extend([x + self.switch_time_s for x in t_s])

    def place(self, rows, s_start, is_ext, t_bound: float, final: bool) -> None:
        """Bead positions of the change times that fall in these placed rows (all of them when
        ``final``, else those before ``t_bound``)."""
        t0 = rows["t0_s"]
        L = rows["length_mm"]

        def s_at(tt):
            """Bead position at times tt: where the move's trapezoid has got to (not linear in
            time: a change during a deceleration lands nearer the move's end)."""
            tt = np.asarray(tt, dtype=np.float64)
            m = np.clip(np.searchsorted(t0, tt, side="right") - 1, 0, len(t0) - 1)
            along = distances_at(tt - t0[m], L[m], rows["accel_mm_s2"][m].astype(np.float64),
                                 rows["v_in_mm_s"][m].astype(np.float64),
                                 rows["v_out_mm_s"][m].astype(np.float64),
                                 rows["v_nom_mm_s"][m].astype(np.float64))
            return s_start[m] + np.where(is_ext[m], along, 0.0)

        for q, r, plus in ((self.from_t_s, self.from_mm, 0.0), (self.to_t_s, self.to_mm, self.transition_mm)):
            if not q:
                continue
            cnt = len(q) if final else int(np.searchsorted(q, t_bound, side="left"))
            if cnt:
                r.extend((s_at(q[:cnt]) + plus).tolist())
                del q[:cnt]
        self.pair()

    def pair(self, s_end: float | None = None) -> None:
        """Add the undefined stretches whose both ends are known (and, with ``s_end``, the last one
        open at the end of the bead)."""
        s0, s1 = self.from_mm, self.to_mm
        m = min(len(s0) - 1, len(s1))
        if m > 0:
            a0 = np.asarray(s0[:m + 1])
            a1 = np.asarray(s1[:m])
            self.undefined_mm += float(np.clip(np.minimum(a1, a0[1:]) - a0[:-1], 0.0, None).sum())
            del s0[:m]
            del s1[:m]
        if s_end is not None and s0 and s1:
            self.undefined_mm += float(max(min(s1[0], s_end) - s0[0], 0.0))
            s0.clear()
            s1.clear()
