"""The pipeline's analysis stage: a chunk's moves read, every extrusion given its domain.

It needs no output state, so with ``jobs=2`` it runs ahead in a forked worker
(:mod:`gcodemag.process_worker`); what it finds is a :class:`ChunkAnalysis`, small enough to pass
between processes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .coil import COIL_STATES, CoilMatcher
from .errors import InputError
from .gcode.arcs import arc_geometries
from .gcode.features import PAUSE_CODES
from .gcode.moves import Kind
from .gcode.reader import GcodeReader
from .polemap.model import PoleMap
from .profiles import Profile
from .split import arc_pieces, joined, line_pieces

if TYPE_CHECKING:
    from .process_options import ProcessOptions
    from .process_summary import ProcessSummary
    from .toolchange.painting import ToolPainter

__all__ = ["ChunkAnalysis", "ChunkAnalyser", "merge_same_polarity", "move_lengths"]


@dataclass(slots=True)
class ChunkAnalysis:
    """What the analysis stage found in one chunk: all the emitter needs, and small enough to pass
    between processes (no lines; full move records only for the split moves)."""

    first_line: int                 # file line number of the chunk's first line
    idx: np.ndarray                 # (rows,) line index in the chunk of every extrusion move
    doms: np.ndarray                # (rows,) int32 domain of each row (split rows: see splits)
    splits: dict[int, list]         # row -> [(t0, t1, domain), ...] where the domain changes
    split_keys: np.ndarray          # the rows of `splits`, in its order
    split_recs: np.ndarray          # their MOVE_DTYPE records, same order
    length_mm: np.ndarray           # (rows,) length of each move
    e_mm: np.ndarray                # (rows,) filament of each move
    specials: list[tuple[int, int]]  # (line index, 2 pause | 3 line to drop)
    travel_idx: np.ndarray | None   # with coil_off_on_travel_mm: line index of every travel move
    travel_mm: np.ndarray | None    # and its length
    offsets_added: list             # G92/G28 offset changes read in this chunk (reader.offset_log)
    text_hash: int | None = None    # from a worker: hash of the chunk's text, to prove both read it
    #: line index -> coil state after each of the input's own coil commands ("N", "S", "off", "?")
    coil_in: dict[int, str] = field(default_factory=dict)


class ChunkAnalyser:
    """Reads the chunks in order (the reader's modal state carries over) and splits their
    extrusion moves where the map's domains meet; painted poles (``painter``) fill in the moves no
    region takes. Input coil commands are refused here, or followed with ``keep_coil_commands``."""

    def __init__(self, pole_map: PoleMap, profile: Profile, options: "ProcessOptions",
                 summary: "ProcessSummary", painter: "ToolPainter | None", *, file: str) -> None:
        self.map = pole_map
        self.profile = profile
        self.opt = options
        self.summary = summary
        self.painter = painter
        self.file = file
        self.reader = GcodeReader(file=file, firmware=profile.firmware)
        self.matcher = CoilMatcher(profile)

    def analyse(self, lines: list[str]) -> ChunkAnalysis:
        """Read a chunk's moves and give every extrusion its domain, splitting it where the
        polarity changes; tally the domains. Needs no output state, so it can run ahead in a
        second process."""
        reader = self.reader
        n_offsets = len(reader.offset_log)
        chunk = reader.read_chunk(lines)
        moves = chunk.moves
        ext = moves[moves["kind"] == Kind.EXTRUDE]
        doms = np.zeros(len(ext), dtype=np.int32)
        splits: dict[int, list] = {}
        arc_geo = None
        if len(ext):
            is_arc = ext["arc"] != 0
            lr = np.nonzero(~is_arc)[0]
            p0 = np.column_stack([ext["x0"][lr], ext["y0"][lr], ext["z0"][lr]])
            p1 = np.column_stack([ext["x1"][lr], ext["y1"][lr], ext["z1"][lr]])
            d, sp = line_pieces(self.map, p0, p1)
            doms[lr] = d
            if len(lr) == len(ext):
                splits = sp  # no arcs: the rows are the moves
            else:
                for r, pieces in sp.items():
                    splits[int(lr[r])] = pieces
            if is_arc.any():
                ar = np.nonzero(is_arc)[0]
                arc_geo = arc_geometries(ext[ar])
                d, sp = arc_pieces(self.map, ext[ar], arc_geo)
                doms[ar] = d
                for r, pieces in sp.items():
                    splits[int(ar[r])] = pieces
            if self.painter is not None:
                self.painter.paint(ext, doms, splits, reader.features)
        specials: list[tuple[int, int]] = []   # (line index, 2 pause | 3 drop | 4 input coil)
        coil_in: dict[int, str] = {}
        matcher = self.matcher
        heads = matcher.first_words
        for i, code, _ in chunk.events:
            if code in PAUSE_CODES:
                specials.append((i, 2))
            elif self.painter is not None and code[0] == "T" and code[1:].isdigit():
                specials.append((i, 3))  # one nozzle: the printer must not switch tools
                self.summary.tool_changes_removed += 1
            elif code in heads:
                raw = lines[i]
                if not matcher.affects_coil(raw):
                    matcher.note(raw)  # a line all three commands share (M400): part of one
                    continue
                if not self.opt.keep_coil_commands:
                    raise self._refuse_coil_command(raw, chunk.first_line + i)
                coil_in[i] = matcher.state_after(raw)
                specials.append((i, 4))
        keys = np.fromiter(splits, dtype=np.int64, count=len(splits))
        travel_idx = travel_mm = None
        if self.opt.coil_off_on_travel_mm is not None:
            tr = moves[(moves["kind"] == Kind.TRAVEL) | (moves["kind"] == Kind.WIPE)]
            travel_idx = tr["idx"]
            travel_mm = np.sqrt((tr["x1"] - tr["x0"]) ** 2 + (tr["y1"] - tr["y0"]) ** 2 +
                                (tr["z1"] - tr["z0"]) ** 2)
        return ChunkAnalysis(chunk.first_line, ext["idx"], doms, splits, keys, ext[keys],
                             move_lengths(ext, arc_geo), ext["e_mm"], specials, travel_idx, travel_mm,
                             reader.offset_log[n_offsets:], coil_in=coil_in)

    def _refuse_coil_command(self, raw: str, line_no: int) -> InputError:
        body = raw.rstrip("\r\n")
        col = len(body) - len(body.lstrip()) + 1
        head = body.split(";")[0].split()
        if head and head[0][:1] in "Nn" and head[0][1:].isdigit() and len(head) > 1:
            col = body.find(head[1], col - 1) + 1  # point at the command, past its line number
        coil = {p: self.profile.coil_commands(p) for p in COIL_STATES}
        return InputError(
            f"the input already switches the coil: this line is a coil command of profile "
            f"{self.profile.name!r} (N: {' / '.join(coil['N'])}; S: {' / '.join(coil['S'])}; "
            f"off: {' / '.join(coil['off'])}; at any duty). gcodemag switches the coil itself; "
            "a start script written for a spindle or a hand edit would leave it on. Remove the line, "
            "or pass --keep-coil-commands to keep it (gcodemag then follows the state it sets and "
            "still switches the coil off at the end)",
            file=self.file, line=line_no, col=col, source_line=body)


def merge_same_polarity(doms: np.ndarray, splits: dict[int, list], pol_of: list[str],
                        summary: "ProcessSummary") -> None:
    """Split only where the polarity changes; a move whose pieces agree stays one line."""
    for r, pieces in list(splits.items()):
        if len(pieces) == 2 and pol_of[pieces[0][2]] != pol_of[pieces[1][2]]:
            summary.split_moves += 1
            summary.pieces_added += 1
            continue
        merged = joined(pieces, lambda d0, d1: pol_of[d0] == pol_of[d1])
        if len(merged) == 1:
            del splits[r]
            doms[r] = merged[0][2]
        else:
            splits[r] = merged
            summary.split_moves += 1
            summary.pieces_added += len(merged) - 1


def move_lengths(rows, arc_geo: np.ndarray | None = None) -> np.ndarray:
    """Length (mm) of each move record, arcs along their sweep (``arc_geo``: their
    ``arcs.arc_geometries``, in order, if known)."""
    dx = rows["x1"] - rows["x0"]
    dy = rows["y1"] - rows["y0"]
    dz = rows["z1"] - rows["z0"]
    length = np.sqrt(dx * dx + dy * dy + dz * dz)
    arcs = np.nonzero(rows["arc"] != 0)[0]
    if len(arcs):
        geo = arc_geometries(rows[arcs]) if arc_geo is None else arc_geo
        length[arcs] = np.hypot(np.abs(geo[:, 2]) * geo[:, 0], dz[arcs])
    return length
