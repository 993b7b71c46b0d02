"""Per map domain, the bead length and how much of it has the domain's polarity; and the runs of
one target polarity along the bead that are never realised (missing domains)."""

from __future__ import annotations

import numpy as np

from .placement import overlay
from .rows import POL_NAME

__all__ = ["DomainTally", "DOMAIN_TOL_MM", "MISSING_LISTED"]

#: Along the bead, runs of one target polarity shorter than the output's coordinate precision are
#: not domains (float slivers where a move touches a boundary).
DOMAIN_TOL_MM = 1e-3
MISSING_LISTED = 20


def is_missing(length_mm: float, correct_mm: float) -> bool:
    return length_mm > DOMAIN_TOL_MM and correct_mm <= DOMAIN_TOL_MM


class DomainTally:
    def __init__(self, pmap, pol_code):
        self.pmap = pmap
        self.pol_code = pol_code
        n_domains = len(pmap.domains) if pmap is not None else 0
        self.target_mm = np.zeros(n_domains)     # bead length per map domain
        self.correct_mm = np.zeros(n_domains)    # ... of it with the domain's polarity
        # the run of one target polarity still open at the end of the placed bead:
        # [polarity, first domain, first line, last line, length_mm, correct_mm]
        self.run_open: list | None = None
        self.missing: list[dict] = []             # runs the part reaches but never realised
        self.n_missing = 0

    def add(self, dom, rl, s_end: float, lines: np.ndarray) -> None:
        """Overlay the target domains ``dom`` and the realised polarities ``rl`` along the bead."""
        xs, length, d, q, k = overlay(dom, rl, s_end)
        keep = length > 0
        xs, length, d, q, k = xs[keep], length[keep], d[keep], q[keep], k[keep]
        if not len(xs):
            return
        pol = self.pol_code[d]
        good = np.where(pol == q, length, 0.0)
        n_dom = len(self.target_mm)
        self.target_mm += np.bincount(d, weights=length, minlength=n_dom)
        self.correct_mm += np.bincount(d, weights=good, minlength=n_dom)
        op = self.run_open
        new = np.empty(len(pol), dtype=bool)
        new[0] = op is None or pol[0] != op[0]
        new[1:] = pol[1:] != pol[:-1]
        rid = np.cumsum(new) - (1 if new[0] else 0)   # run 0 may go on from the last chunk
        nr = int(rid[-1]) + 1
        r_len = np.bincount(rid, weights=length, minlength=nr)
        r_good = np.bincount(rid, weights=good, minlength=nr)
        first = np.nonzero(new)[0]
        if not new[0]:
            first = np.concatenate([[0], first])
        last = np.append(first[1:] - 1, len(pol) - 1)
        ln = lines[k]
        # Only the first run (it may go on from the last chunk), the last (still open) and the
        # missing ones are needed one by one.
        pick = (r_len > DOMAIN_TOL_MM) & (r_good <= DOMAIN_TOL_MM)
        pick[0] = pick[-1] = True
        runs = [[int(pol[first[r]]), int(d[first[r]]), int(ln[first[r]]), int(ln[last[r]]),
                 float(r_len[r]), float(r_good[r])] for r in np.nonzero(pick)[0].tolist()]
        if not new[0]:   # the first run goes on from the previous chunk
            head = runs[0]
            op[3], op[4], op[5] = head[3], op[4] + head[4], op[5] + head[5]
            runs[0] = op
        elif op is not None:
            self._close_run(op)
        for run in runs[:-1]:
            self._close_run(run)
        self.run_open = runs[-1] if nr > 1 or new[0] else op

    def finish(self) -> None:
        if self.run_open is not None:
            self._close_run(self.run_open)
            self.run_open = None

    def _close_run(self, run: list) -> None:
        pol, d, first, last, length, good = run
        if is_missing(length, good):
            self.n_missing += 1
            if len(self.missing) < MISSING_LISTED:
                self.missing.append({"domain": self.pmap.domains[d].label(), "polarity": POL_NAME[pol],
                                     "first_line": first, "last_line": last, "length_mm": length})

    def domain_list(self) -> list[dict]:
        """Every map domain the part reaches: its bead length and fidelity (correct / target)."""
        out = []
        for d in np.nonzero(self.target_mm > DOMAIN_TOL_MM)[0].tolist():
            dm = self.pmap.domains[d]
            target, good = float(self.target_mm[d]), float(self.correct_mm[d])
            out.append({"domain": dm.label(), "polarity": dm.polarity, "region": dm.region,
                        "stripe": None if dm.stripe is None else dm.stripe + 1,
                        "target_mm": target, "correct_mm": good, "fidelity_r": good / target})
        return out
