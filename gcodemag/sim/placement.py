"""Placement: the polarity in effect along every extrusion, against the pole map's target.

Positions along the print are measured as extruded path length ``s`` (mm of bead, travel excluded), so
a switch made during a travel lands exactly at the next bead's start. Fidelity is the fraction of the
extruded filament (E) laid down with the target polarity. The material just after each switch (the
driver's ``switch_time_s`` at the head's speed, plus the profile's ``transition_mm``) has no defined
orientation whatever the sync model; it is reported as ``undefined_mm`` and not counted as misplaced.
"""

from __future__ import annotations

import math

import numpy as np

from ..gcode.reader import Kind
from .planner import distance_at
from .sync import Switches

__all__ = ["placement"]

_TOL_S = 1e-9
_WORST = 10
_NAMES = ("off", "N", "S")


def placement(moves: np.ndarray, splits: dict[int, list], sw: Switches, pmap, profile, total_s: float,
              filament_d_mm: float) -> dict:
    """Fill ``moves['realised']`` and ``moves['mismatch_mm']``; return the placement summary."""
    n = len(moves)
    t0 = moves["t0_s"]
    t1 = moves["t1_s"]
    ts = sw.t_s
    # Polarity in effect at each move's start.
    j = np.searchsorted(ts, t0 + _TOL_S, side="right") - 1
    real = np.where(j >= 0, sw.pol[np.maximum(j, 0)] if len(ts) else 0, 0).astype(np.int8)
    moves["realised"] = real
    moves["mismatch_mm"] = 0.0
    # Switches strictly inside a move (Klipper's delayed changes, ...).
    inside: dict[int, list[tuple[float, int]]] = {}
    if len(ts) and n:
        m = np.searchsorted(t0, ts, side="right") - 1
        ok = (m >= 0) & (ts > t0[np.maximum(m, 0)] + _TOL_S) & (ts < t1[np.maximum(m, 0)] - _TOL_S)
        for jj in np.nonzero(ok)[0].tolist():
            inside.setdefault(int(m[jj]), []).append((float(ts[jj]), int(sw.pol[jj])))
    is_ext = moves["kind"] == Kind.EXTRUDE
    L = moves["length_mm"]
    e = moves["e_mm"]
    target = moves["target"]
    have_map = pmap is not None
    pol_code = None
    if have_map:
        pol_code = np.array([{"off": 0, "N": 1, "S": 2}[p] for p in pmap.polarity_of], dtype=np.int8)
    mis = np.where(is_ext & (target >= 0) & (real != target), L, 0.0)
    # Target pieces of the moves that cross a boundary, flat: (move, t_start, t_end, polarity).
    tgt_flat = _flatten(splits, pol_code) if (splits and have_map) else None
    if tgt_flat is not None:
        fk, fa, fb, fp = tgt_flat
        plain = ~np.isin(fk, np.fromiter(inside.keys(), dtype=np.int64, count=len(inside)))
        # Coil constant over the move: the wrong share is the pieces of another polarity.
        wrong = np.where(plain & (fp != real[fk]), fb - fa, 0.0)
        sums = np.bincount(fk, weights=wrong, minlength=n)
        moves_plain = np.unique(fk[plain])
        mis[moves_plain] = np.where(is_ext[moves_plain], sums[moves_plain] * L[moves_plain], 0.0)
    pieces_r: dict[int, list[tuple[float, float, int]]] = {}
    for k in inside:
        # A switch inside the move: realised pieces along it from the trapezoid (few moves).
        row = moves[k]
        if k in splits and have_map:
            tp = [(a, b, int(pol_code[d])) for a, b, d in splits[k]]
        else:
            tp = [(0.0, 1.0, int(target[k]))]
        rp = []
        u, cur = 0.0, int(real[k])
        for t_sw, p in inside[k]:
            dist = distance_at(t_sw - row["t0_s"], float(row["length_mm"]), float(row["accel_mm_s2"]),
                               float(row["v_in_mm_s"]), float(row["v_out_mm_s"]),
                               float(row["v_nom_mm_s"]))
            v = min(max(dist / max(float(row["length_mm"]), 1e-12), u), 1.0)
            if v > u:
                rp.append((u, v, cur))
            u, cur = v, p
        rp.append((u, 1.0, cur))
        pieces_r[k] = rp
        # Realised over most of the move.
        best = max(rp, key=lambda q: q[1] - q[0])
        moves["realised"][k] = best[2]
        if is_ext[k] and have_map:
            wrong_u = 0.0
            for a, b, p in tp:
                for c, d, q in rp:
                    lo, hi = max(a, c), min(b, d)
                    if hi > lo and p != q:
                        wrong_u += hi - lo
            mis[k] = wrong_u * float(row["length_mm"])
    moves["mismatch_mm"] = mis
    real = moves["realised"]

    ext = np.nonzero(is_ext)[0]
    e_ext = e[ext]
    total_e = float(e_ext.sum())
    with np.errstate(divide="ignore", invalid="ignore"):
        wrong_frac = np.where(L[ext] > 0, mis[ext] / L[ext], 0.0)
    mis_e = float((e_ext * wrong_frac).sum())
    area = math.pi * filament_d_mm ** 2 / 4.0
    out: dict = {
        "extruded_mm": float(L[ext].sum()),
        "extruded_e_mm": total_e,
        "fidelity_r": (1.0 - mis_e / total_e if total_e > 0 else 1.0) if have_map else None,
        "misplaced_mm": float(mis.sum()),
        "misplaced_e_mm": mis_e,
        "misplaced_mm3": mis_e * area,
        "target_e_mm": {},
        "realised_e_mm": {},
    }
    if have_map:
        for code, name in enumerate(_NAMES):
            out["target_e_mm"][name] = float(e_ext[target[ext] == code].sum())
    for code, name in enumerate(_NAMES):
        out["realised_e_mm"][name] = float(e_ext[real[ext] == code].sum())

    # -- positions along the bead ------------------------------------------------------------------
    s_start_all = np.concatenate([[0.0], np.cumsum(np.where(is_ext, L, 0.0))])[:-1] if n else np.zeros(0)
    worst_idx = np.argsort(-mis)[:_WORST] if n else []
    out["worst_moves"] = [{"line": int(moves["line"][k]), "target": _NAMES[target[k]] if target[k] >= 0
                           else None, "realised": _NAMES[real[k]], "mismatch_mm": float(mis[k])}
                          for k in worst_idx if mis[k] > 0]
    coil = profile["coil"]
    out["undefined_mm"] = _undefined(moves, sw, s_start_all, is_ext, float(coil["switch_time_s"]),
                                     float(coil["transition_mm"]))
    if not have_map or not len(ext):
        out["boundaries"] = {"count": 0, "landed": 0, "missing": 0, "max_mm": 0.0, "mean_mm": 0.0,
                             "worst": []}
        out["short_domains"] = {"count": 0, "resolution_mm": None, "worst": []}
        return out
    tgt_s, tgt_p, tgt_k = _sequence(ext, s_start_all, L, target, tgt_flat)
    rl_s, rl_p, rl_k = _sequence(ext, s_start_all, L, real,
                                 _flatten(pieces_r, None) if pieces_r else None)
    tb = np.nonzero(tgt_p[1:] != tgt_p[:-1])[0] + 1
    rb = np.nonzero(rl_p[1:] != rl_p[:-1])[0] + 1
    b_s, b_p, b_k = tgt_s[tb], tgt_p[tb], tgt_k[tb]
    r_s, r_p, r_k = rl_s[rb], rl_p[rb], rl_k[rb]
    edges = np.concatenate([[0.0], b_s, [float(s_start_all[ext[-1]] + L[ext[-1]])]])
    run = np.diff(edges)  # target runs: before the first boundary, between, after the last
    # A boundary lands at the nearest realised change to the same polarity between its neighbouring
    # intended boundaries; with none there it is missing (its domain vanished, or merged with one
    # next to it).
    win_lo, win_hi = edges[:-2], edges[2:]
    dist = np.full(len(b_s), np.inf)
    land_k = np.full(len(b_s), -1, dtype=np.int64)
    for p in (0, 1, 2):
        sel_b = np.nonzero(b_p == p)[0]
        sel_r = np.nonzero(r_p == p)[0]
        if not len(sel_b) or not len(sel_r):
            continue
        rs = r_s[sel_r]
        sb = b_s[sel_b]
        pos = np.searchsorted(rs, sb)
        best = np.full(len(sb), np.inf)
        best_j = np.full(len(sb), -1, dtype=np.int64)
        for cand in (pos - 1, pos):
            ok = (cand >= 0) & (cand < len(rs))
            c = np.clip(cand, 0, len(rs) - 1)
            d = np.abs(rs[c] - sb)
            inside = ok & (rs[c] >= win_lo[sel_b] - 1e-9) & (rs[c] <= win_hi[sel_b] + 1e-9)
            better = inside & (d < best)
            best = np.where(better, d, best)
            best_j = np.where(better, c, best_j)
        dist[sel_b] = best
        land_k[sel_b] = np.where(best_j >= 0, r_k[sel_r][np.maximum(best_j, 0)], -1)
    missing = ~np.isfinite(dist)
    landed = ~missing
    order = np.argsort(-np.where(landed, dist, np.inf))
    out["boundaries"] = {
        "count": int(len(b_s)),
        "landed": int(landed.sum()),
        "missing": int(missing.sum()),
        "max_mm": float(dist[landed].max()) if landed.any() else 0.0,
        "mean_mm": float(dist[landed].mean()) if landed.any() else 0.0,
        "worst": [{"line": int(moves["line"][b_k[i]]), "to": _NAMES[b_p[i]],
                   "lands_line": int(moves["line"][land_k[i]]) if land_k[i] >= 0 else None,
                   "distance_mm": float(dist[i]) if np.isfinite(dist[i]) else None}
                  for i in order[:_WORST] if not landed[i] or dist[i] > 1e-6],
    }
    # -- domains too short to resolve --------------------------------------------------------------
    sw_time = float(coil["switch_time_s"])
    gap_s = float(coil["min_interval_s"]) if profile.sync == "inline" else 0.0
    inner = run[1:-1]                          # runs that start and end at a boundary
    if len(inner):
        start_k = b_k[:-1]
        end_k = b_k[1:]
        v = moves["v_nom_mm_s"][start_k].astype(np.float64)
        res = float(coil["transition_mm"]) + v * (sw_time + gap_s)
        short = inner < res
        t_a = moves["t0_s"][start_k]
        t_b = moves["t0_s"][end_k]
        if gap_s > 0:
            short |= (t_b - t_a) < gap_s
        idx = np.nonzero(short)[0]
        idx = idx[np.argsort(inner[idx] - res[idx])][:_WORST]
        out["short_domains"] = {
            "count": int(short.sum()),
            "resolution_mm": float(np.median(res)),
            "worst": [{"first_line": int(moves["line"][start_k[i]]),
                       "last_line": int(moves["line"][max(end_k[i] - 1, start_k[i])]),
                       "polarity": _NAMES[b_p[i]], "length_mm": float(inner[i]),
                       "resolution_mm": float(res[i]), "duration_s": float(t_b[i] - t_a[i])}
                      for i in idx.tolist()],
        }
    else:
        out["short_domains"] = {"count": 0, "resolution_mm": None, "worst": []}
    return out


def _flatten(pieces: dict[int, list], pol_code):
    """{move: [(t0, t1, id), ...]} -> flat arrays (move, t0, t1, polarity); ids are mapped through
    ``pol_code`` (domain ids) unless it is None (already polarities)."""
    counts = np.fromiter((len(v) for v in pieces.values()), dtype=np.int64, count=len(pieces))
    k = np.repeat(np.fromiter(pieces.keys(), dtype=np.int64, count=len(pieces)), counts)
    flat = np.array([q for v in pieces.values() for q in v], dtype=np.float64).reshape(-1, 3)
    ids = flat[:, 2].astype(np.int64)
    pol = (pol_code[ids] if pol_code is not None else ids).astype(np.int8)
    return k, flat[:, 0], flat[:, 1], pol


def _sequence(ext, s_start, L, pol, flat):
    """Piece starts along the bead: (s (p,), polarity (p,), move index (p,)), in path order."""
    s = s_start[ext]
    p = pol[ext].astype(np.int8)
    k = ext
    if flat is not None:
        fk, fa, _fb, fp = flat
        isx = np.isin(fk, ext)
        fk, fa, fp = fk[isx], fa[isx], fp[isx]
        keep = ~np.isin(ext, fk)
        s = np.concatenate([s[keep], s_start[fk] + fa * L[fk]])
        p = np.concatenate([p[keep], fp])
        k = np.concatenate([k[keep], fk])
        order = np.lexsort((s, k))
        s, p, k = s[order], p[order], k[order]
    return s, p, k


def _undefined(moves, sw: Switches, s_start_all, is_ext, switch_time_s, transition_mm) -> float:
    """Bead length with no defined orientation after the switches (driver time + transition)."""
    if not len(sw.t_s) or not len(moves):
        return 0.0
    change = np.concatenate([[sw.pol[0] != 0], sw.pol[1:] != sw.pol[:-1]])
    t = sw.t_s[change]
    if not len(t):
        return 0.0

    def s_at(tt):
        m = np.clip(np.searchsorted(moves["t0_s"], tt, side="right") - 1, 0, len(moves) - 1)
        dur = moves["t1_s"][m] - moves["t0_s"][m]
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.clip(np.where(dur > 0, (tt - moves["t0_s"][m]) / dur, 1.0), 0.0, 1.0)
        return s_start_all[m] + np.where(is_ext[m], f * moves["length_mm"][m], 0.0)

    s0 = s_at(t)
    s1 = s_at(t + switch_time_s) + transition_mm
    s_end = float(s_start_all[-1] + (moves["length_mm"][-1] if is_ext[-1] else 0.0))
    nxt = np.append(s0[1:], s_end)
    return float(np.clip(np.minimum(s1, nxt) - s0, 0.0, None).sum())
