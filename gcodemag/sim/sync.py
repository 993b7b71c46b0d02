"""When the coil really switches, given the profile's ``sync`` model.

- ``stop``: the firmware drains the planner first (Marlin M3/M4/M5, M400 + M42): the switch is at the
  end of the move before the command, and the head stops there (the planner sees a drain).
- ``inline``: the switch is carried with the motion to the end of the move before the command, without
  stopping (Klipper SET_PIN, RepRapFirmware M42). A firmware minimum interval (``min_interval_s``,
  Klipper output_pin: 0.1 s) delays a change to at least that long after the previous one, and a
  request arriving while one is still pending replaces it (the pending value is dropped).
- ``immediate``: the command runs when it is parsed, while up to ``planner_blocks`` earlier moves are
  still queued (Marlin M42 without M400): the switch lands at the end of the move ``planner_blocks``
  moves before the command, i.e. that many moves early (less right after a drain, when the queue is
  still filling).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Switches", "switch_times"]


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


def switch_times(model: str, req_k: np.ndarray, req_off_s: np.ndarray, req_drain_k: np.ndarray,
                 req_pol: np.ndarray, req_duty: np.ndarray, req_line: np.ndarray,
                 t0: np.ndarray, t1: np.ndarray, *, blocks: int, min_interval_s: float) -> Switches:
    """Times at which the coil requests of a file take effect.

    Parameters
    ----------
    req_k : (r,) index of the first move after each command (len(t0) if after the last move)
    req_off_s : (r,) dwell time already spent at that move boundary when the command is reached
    req_drain_k : (r,) move index of the last planner drain before the command (0 at file start)
    t0, t1 : (n,) move start and end times, s
    """
    r = len(req_k)
    n = len(t0)
    k = np.asarray(req_k, dtype=np.int64)
    end_prev = np.where(k > 0, t1[np.clip(k - 1, 0, max(n - 1, 0))] if n else 0.0, 0.0)
    t_req = end_prev + req_off_s
    if model == "immediate" and r:
        j = k - 1 - blocks
        d = np.asarray(req_drain_k, dtype=np.int64)
        full = j >= d
        t_full = t1[np.clip(j, 0, max(n - 1, 0))] if n else np.zeros(r)
        # Queue not full yet: the command is parsed as soon as the drain ends (start of move d).
        t_fill = np.where(d < n, t0[np.clip(d, 0, max(n - 1, 0))] if n else 0.0, end_prev)
        t_fill = np.where(d >= k, t_req, t_fill)
        t_req = np.where(full, t_full, t_fill)
    out = Switches(np.asarray(t_req, dtype=float), np.asarray(req_pol, dtype=np.int8),
                   np.asarray(req_duty, dtype=float), np.asarray(req_line, dtype=np.int64), requested=r)
    if model == "inline" and min_interval_s > 0 and r:
        out = _gate(out, min_interval_s)
    else:
        # Close toggles are still worth reporting for the relay / driver limit.
        dt = np.diff(out.t_s)
        for i in np.nonzero(dt < min_interval_s)[0].tolist():
            out.too_close.append((int(out.line[i]), int(out.line[i + 1]), float(dt[i])))
    return out


def _gate(sw: Switches, gap_s: float) -> Switches:
    """Klipper output_pin: changes at least ``gap_s`` apart; a newer request replaces a pending one."""
    ts, pols, duties, lines = [], [], [], []
    pending: list | None = None   # [t_sched, pol, duty, line, t_req]
    last_t = -np.inf
    out_delayed, out_dropped, close = [], [], []
    prev_req_t, prev_req_line = None, None
    for t, p, d, ln in zip(sw.t_s.tolist(), sw.pol.tolist(), sw.duty_r.tolist(), sw.line.tolist()):
        if prev_req_t is not None and t - prev_req_t < gap_s:
            close.append((prev_req_line, ln, t - prev_req_t))
        prev_req_t, prev_req_line = t, ln
        if pending is not None and pending[0] <= t:
            ts.append(pending[0]), pols.append(pending[1]), duties.append(pending[2])
            lines.append(pending[3])
            if pending[0] > pending[4]:
                out_delayed.append((pending[3], pending[0] - pending[4]))
            last_t = pending[0]
            pending = None
        if pending is not None:
            out_dropped.append(pending[3])
            pending[1], pending[2], pending[3], pending[4] = p, d, ln, t
            continue
        t_s = max(t, last_t + gap_s)
        if t_s <= t:
            ts.append(t), pols.append(p), duties.append(d), lines.append(ln)
            last_t = t
        else:
            pending = [t_s, p, d, ln, t]
    if pending is not None:
        ts.append(pending[0]), pols.append(pending[1]), duties.append(pending[2])
        lines.append(pending[3])
        out_delayed.append((pending[3], pending[0] - pending[4]))
    res = Switches(np.asarray(ts, dtype=float), np.asarray(pols, dtype=np.int8),
                   np.asarray(duties, dtype=float), np.asarray(lines, dtype=np.int64),
                   requested=sw.requested)
    res.delayed, res.dropped, res.too_close = out_delayed, out_dropped, close
    return res
