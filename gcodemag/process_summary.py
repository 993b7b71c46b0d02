"""What a ``process`` run reports: counts, the coil's toggles, and every domain of the map as printed."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .process_analysis import ChunkAnalysis

__all__ = ["ProcessSummary", "DomainStats", "tally"]


@dataclass
class DomainStats:
    """One domain of the map as printed: which input lines deposit it and how much."""

    polarity: str
    region: str | None
    stripe: int | None
    stripes: int | None
    label: str
    first_line: int | None = None
    last_line: int | None = None
    moves: int = 0
    length_mm: float = 0.0
    e_mm: float = 0.0


@dataclass
class ProcessSummary:
    lines_in: int = 0
    lines_out: int = 0
    extrusion_moves: int = 0
    split_moves: int = 0
    pieces_added: int = 0
    toggles: int = 0
    coil_commands: int = 0
    pauses: int = 0
    input_coil_lines: int = 0  # coil commands of the input's own, kept (keep_coil_commands)
    removed_lines: int = 0
    tool_changes_removed: int = 0
    length_mm: dict[str, float] = field(default_factory=lambda: {"N": 0.0, "S": 0.0, "off": 0.0})
    e_mm: dict[str, float] = field(default_factory=lambda: {"N": 0.0, "S": 0.0, "off": 0.0})
    frame: str = "bed"
    frame_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    domains: list[DomainStats] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    thermal_guard: dict | None = None  # what --thermal-guard did (dwells, time added, peaks)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["frame_offset_mm"] = list(self.frame_offset_mm)
        return d


def tally(s: "ProcessSummary", a: "ChunkAnalysis") -> None:
    """Add a chunk's extrusion to the summary, by domain (split moves by their pieces' shares)."""
    doms, splits = a.doms, a.splits
    n_rows = len(doms)
    s.extrusion_moves += n_rows
    if not n_rows:
        return
    length = a.length_mm
    e = a.e_mm
    lines_no = a.idx.astype(np.int64) + a.first_line
    # Whole moves, and the pieces of split moves with their share of the move: one tally.
    rows = np.ones(n_rows, dtype=bool)
    if splits:
        rows[list(splits)] = False
    rs = np.nonzero(rows)[0]
    ks = doms[rs]
    fs = np.ones(len(rs))
    if splits:
        pr = [r for r, pieces in splits.items() for _ in pieces]
        pk = [k for pieces in splits.values() for _, _, k in pieces]
        pf = [t1 - t0 for pieces in splits.values() for t0, t1, _ in pieces]
        rs = np.concatenate([rs, pr]).astype(np.int64)
        ks = np.concatenate([ks, pk]).astype(np.int64)
        fs = np.concatenate([fs, pf])
    n_dom = len(s.domains)
    counts = np.bincount(ks, minlength=n_dom)
    lsum = np.bincount(ks, weights=length[rs] * fs, minlength=n_dom)
    esum = np.bincount(ks, weights=e[rs] * fs, minlength=n_dom)
    first = np.full(n_dom, np.iinfo(np.int64).max)
    last = np.full(n_dom, -1)
    np.minimum.at(first, ks, lines_no[rs])
    np.maximum.at(last, ks, lines_no[rs])
    for k in np.nonzero(counts)[0].tolist():
        _add(s, k, int(counts[k]), float(lsum[k]), float(esum[k]), int(first[k]), int(last[k]))

def _add(s: "ProcessSummary", k, moves, length, e, first, last) -> None:
    d = s.domains[k]
    d.moves += moves
    d.length_mm += length
    d.e_mm += e
    d.first_line = first if d.first_line is None else min(d.first_line, first)
    d.last_line = last if d.last_line is None else max(d.last_line, last)
    s.length_mm[d.polarity] += length
    s.e_mm[d.polarity] += e
