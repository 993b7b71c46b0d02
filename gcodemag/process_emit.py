"""The pipeline's emitting stage, and the coil policy: the lines written back with the coil commands.

The coil is switched off at the start (safety), switched to a move's polarity right before the move,
kept as it is over travel (fewest toggles) unless ``coil_off_on_travel_mm`` says otherwise, switched
off before every pause (M0, M1, M25, M125, M226, M600, M601, PAUSE) and restored before the next
extrusion, and switched off right after the last extrusion. The input's own coil commands, kept with
``keep_coil_commands``, are followed: the final coil-off goes after the last of them that can switch
the coil on.

Unchanged lines are copied in slices; work is done only at the events. Output since the last
extrusion is held back (the "stretch"), since the coil-off after the file's last extrusion, or
before a long travel, goes at its start. Where a long travel's coil-off goes is
:mod:`gcodemag.process_travel`'s job.
"""

from __future__ import annotations

import bisect

import numpy as np

from .gcode.arcwriter import batch_arc_piece_texts
from .gcode.header import MARK
from .gcode.marks import annotated
from .gcode.writer import batch_piece_texts, line_ending, piece_texts
from .process_analysis import ChunkAnalysis, merge_same_polarity
from .process_options import ProcessOptions
from .process_summary import ProcessSummary, tally
from .process_travel import TravelCoilOff
from .profiles import Profile

__all__ = ["CoilEmitter"]

_AFTER_LAST = "after the last extrusion"


class CoilEmitter(TravelCoilOff):
    """Writes the chunks back in order, inserting the profile's coil commands.

    ``pols`` and ``labels``: each domain's polarity and its name for the coil lines' comments (the
    map's domains, then the painted tools'). The processor sets :attr:`nl` (the file's line ending)
    from the first line, :attr:`last_raw` after every chunk and :attr:`no_final_newline` when
    ``--reprocess`` restores a file whose last line was ours.
    """

    def __init__(self, profile: Profile, options: ProcessOptions, summary: ProcessSummary,
                 pols: list[str], labels: list[str], *, file: str) -> None:
        self.opt = options
        self.summary = summary
        self.file = file
        self._labels = labels
        self._pol_of = np.array(pols, dtype=object)
        self._pol_list = list(pols)
        self._pol_code = np.array([{"N": 1, "S": 2, "off": 0}[p] for p in pols], dtype=np.int8)
        self._switch_cache: dict[int, list[str]] = {}
        self._coil = {p: profile.coil_commands(p) for p in ("N", "S", "off")}
        #: "N", "S", "off", or "?" (an input coil command left it in no state of the profile's)
        self._actual = "off"
        # The held-back stretch: None before any extrusion.
        self._carry: list[str] | None = None
        self._carry_offs: list[tuple[int, int]] = []  # (position, lines) of pause coil-offs in it
        self._carry_travel_parts: list[float] = []  # travel lengths since the last extrusion
        self._stretch_state = "off"
        self._stretch_why = _AFTER_LAST
        self.nl = "\n"
        self.last_raw = ""
        self.no_final_newline = False
        self._warned_n = False
        #: (line number, offset) at every change of the G92/G28 offset, as far as emitted
        self._offsets: list[tuple[int, tuple[float, float, float]]] = [(0, (0.0, 0.0, 0.0))]

    def coil_lines(self, polarity: str, why: str) -> list[str]:
        cmds = self._coil[polarity]
        nl = self.nl
        self.summary.coil_commands += 1
        first = f"{cmds[0]} {MARK}: {why}{nl}"
        return [first] + [f"{c} {MARK}{nl}" for c in cmds[1:]]

    def _switch(self, polarity: str, dom: int, out: list[str]) -> None:
        if polarity != self._actual:
            block = self._switch_cache.get(dom)
            if block is None:  # the lines for a domain are the same every time: make them once
                block = self._switch_cache[dom] = self.coil_lines(polarity, self._labels[dom])
            else:
                self.summary.coil_commands += 1
            out.extend(block)
            self._actual = polarity
            self.summary.toggles += 1

    def _off_lines(self, why: str) -> list[str]:
        self._actual = "off"
        self.summary.toggles += 1
        return self.coil_lines("off", why)

    def emit(self, lines: list[str], a: ChunkAnalysis, out: list[str]) -> list[str]:
        """Write the chunk: unchanged lines are copied in slices; work is done only at the events
        (a move whose polarity differs from the coil's, a split move, a pause, a dropped line, the
        start of a long travel). Returns the text to write now; the stretch after the chunk's last
        extrusion is held back for the next chunk."""
        tally(self.summary, a)  # by domain, before pieces of the same polarity are joined
        merge_same_polarity(a.doms, a.splits, self._pol_list, self.summary)
        doms, splits, specials = a.doms, a.splits, a.specials
        self._offsets.extend(a.offsets_added)
        n_rows = len(a.idx)
        idx = a.idx.tolist()
        limit = self.opt.coil_off_on_travel_mm
        travel_off: list[tuple[int, float, int]] = []
        if limit is not None:  # before the carry is written: it may get an off at its start
            on_in = sorted(i for i, st in a.coil_in.items() if st != "off")
            travel_off = self._long_travels(a.travel_idx, a.travel_mm, idx, limit, on_in)
        if self._carry is not None:
            out.extend(self._carry)
        pol_of = self._pol_of
        first_pol = pol_of[doms].tolist() if n_rows else []
        last_pol = list(first_pol)
        for r, pieces in splits.items():
            first_pol[r] = pol_of[pieces[0][2]]
            last_pol[r] = pol_of[pieces[-1][2]]
        # Rows that need a look: polarity differs from the previous row's, split rows, rows after
        # a special line or a long travel (the coil may have been switched off in between).
        need = set(splits)
        if n_rows > 1:
            fa = self._pol_code[doms]
            la = fa.copy()
            for r, pieces in splits.items():
                fa[r] = self._pol_code[pieces[0][2]]
                la[r] = self._pol_code[pieces[-1][2]]
            need.update((np.nonzero(fa[1:] != la[:-1])[0] + 1).tolist())
        if n_rows:
            need.add(0)
        need.update(k for _, _, k in travel_off)
        events: list[tuple[int, int, int]] = []  # (line, order, what): what 0 travel-off, 1 row, 2/3
        if specials and n_rows:
            arr = np.asarray(idx)
            for i, _ in specials:
                k = int(np.searchsorted(arr, i))
                if k < n_rows:
                    need.add(k)
        events.extend((i, 1, w) for i, w in specials)
        events.extend((i, 0, -1 - j) for j, (i, _, _) in enumerate(travel_off))
        events.extend((idx[k], 2, k) for k in need)
        events.sort()
        annotate = self.opt.annotate_moves
        # G92 shifts in the file: the general writer handles offsets
        ready = {}
        if splits and len(self._offsets) == 1:
            ready = batch_piece_texts(lines, splits, a.split_keys, a.split_recs, self.nl)
            ready.update(batch_arc_piece_texts(lines, splits, a.split_keys, a.split_recs, self.nl))
        rec_at = {k: j for j, k in enumerate(a.split_keys.tolist())} if len(ready) < len(splits) \
            else {}
        stretch = -1 if self._carry is None else 0   # position in out where the stretch starts
        offs = [(p, c) for p, c in self._carry_offs] if self._carry is not None else []
        state_at_stretch = self._stretch_state
        why = self._stretch_why
        on_line = -1  # the last input coil command that can leave the coil on, in this chunk
        prev = 0
        ann = annotated
        last_line = idx[-1] if n_rows else -1
        after_last = -1  # where in out the line after the chunk's last extrusion goes, if copied
        for line, order, what in events:
            if line > prev:
                if prev <= last_line < line:
                    after_last = len(out) + last_line - prev + 1
                if annotate:
                    _copy_annotated(lines, prev, line, idx, first_pol, out)
                else:
                    out.extend(lines[prev:line])
            if order == 0:   # a long travel starts here
                if self._actual != "off":
                    out.extend(self._off_lines(f"travel of {travel_off[-1 - what][1]:.1f} mm"))
                prev = line
                continue
            if order == 1 and what == 4:  # the input's own coil command: followed, kept
                out.append(lines[line])
                state = a.coil_in[line]
                self._actual = state
                self.summary.input_coil_lines += 1
                self._note_input_coil(a.first_line + line, lines[line], state)
                if state != "off":
                    # It can leave the coil on: the stretch (where the final off goes) starts after it.
                    stretch = len(out)
                    offs = []
                    state_at_stretch = state
                    why = f"after the input's own coil command on line {a.first_line + line}"
                    on_line = line
                prev = line + 1
                continue
            if order == 1:
                raw = lines[line]
                if what == 3:
                    self.summary.removed_lines += 1
                else:
                    self.summary.pauses += 1
                    if self._actual != "off":
                        pos = len(out)
                        out.extend(self._off_lines("before pause; restored before the next "
                                                   "extrusion"))
                        offs.append((pos, len(out) - pos))
                    out.append(raw)
                prev = line + 1
                continue
            k = what
            raw = lines[line]
            pieces = splits.get(k)
            if pieces is None:
                pol = first_pol[k]
                if pol != self._actual:
                    self._switch(pol, int(doms[k]), out)
                out.append(ann(raw, pol) if annotate else raw)
            else:
                texts = ready.get(k) or self._piece_texts(raw, a.split_recs[rec_at[k]], pieces)
                for text, (t0, t1, dom) in zip(texts, pieces):
                    pol = pol_of[dom]
                    self._switch(pol, dom, out)
                    out.append(ann(text, pol) if annotate else text)
            prev = line + 1
            # the stretch after this row starts here, unless a later row follows without events
            stretch = len(out)
            offs = []
            state_at_stretch = self._actual
            why = _AFTER_LAST
        if prev < len(lines):
            if prev <= last_line:
                after_last = len(out) + last_line - prev + 1
            if annotate:
                _copy_annotated(lines, prev, len(lines), idx, first_pol, out)
            else:
                out.extend(lines[prev:])
        if n_rows:
            # Rows after the last event row were copied in bulk: the stretch starts after the last row.
            if (not need or max(idx[k] for k in need) < last_line) and on_line < last_line:
                stretch = after_last
                offs = [(p, c) for p, c in offs if p >= stretch]
                state_at_stretch = last_pol[-1]
                why = _AFTER_LAST
        if stretch < 0:
            return out
        self._carry = out[stretch:]
        self._carry_offs = [(p - stretch, c) for p, c in offs if p >= stretch]
        self._stretch_state = state_at_stretch
        self._stretch_why = why
        return out[:stretch]

    def _piece_texts(self, raw: str, row, pieces) -> list[str]:
        offset = _offset_at(self._offsets, int(row["line"]))
        texts, numbered = piece_texts(raw, row, pieces, offset=offset, default_end=self.nl, file=self.file)
        if numbered and not self._warned_n:
            self.summary.warnings.append(f"{self.file}: split moves drop their N line numbers and "
                                         "checksums (a host adds its own when streaming)")
            self._warned_n = True
        return texts

    def _drop_carry_offs(self) -> None:
        """Remove the pause coil-offs from the held-back stretch (an off at its start replaces them)."""
        for p, c in sorted(self._carry_offs, reverse=True):
            del self._carry[p:p + c]
            self.summary.toggles -= 1
            self.summary.coil_commands -= 1
        self._carry_offs = []

    def finish(self) -> list[str]:
        out: list[str] = []
        carry = self._carry
        if carry is not None:
            if self._stretch_state != "off":
                # Off right after the last extrusion (or the input's last coil command that can
                # leave the coil on); pause offs later in the stretch are then moot.
                self._drop_carry_offs()
                if not carry:
                    out.extend(self._no_newline_fix())
                out.extend(self._off_lines(self._stretch_why))
            out.extend(carry)
            self._carry = None
        if self._actual != "off":
            out.extend(self._no_newline_fix(out))
            out.extend(self.coil_lines("off", "end of file"))
            self._actual = "off"
        last = self.last_raw
        no_final_newline = self.no_final_newline or bool(last and not line_ending(last))
        if out and no_final_newline and line_ending(out[-1]):
            # The input ends without a newline, so does the output: --reprocess then gives the
            # input back byte for byte (see restore_lines).
            out[-1] = out[-1][: -len(line_ending(out[-1]))]
        return out

    def _no_newline_fix(self, out: list[str] | None = None) -> list[str]:
        """A line ending to write before our lines when the text so far ends without one (the
        file's last line had no newline)."""
        last = next((t for t in reversed(out or []) if t), None)
        if last is None:
            last = self.last_raw
        return [self.nl] if last and not line_ending(last) else []

    def _note_input_coil(self, line_no: int, raw: str, state: str) -> None:
        if self.summary.input_coil_lines == 1:
            self.summary.warnings.append(
                f"{self.file}:{line_no}: the input's own coil command {raw.split(';')[0].strip()!r} "
                "was kept (--keep-coil-commands); gcodemag followed the state it sets"
                + ("" if state != "?" else " (not one of the profile's full-power states: the "
                   "coil counts as unknown until gcodemag switches it)"))


def _offset_at(log: list, line_no: int) -> tuple[float, float, float]:
    """G92/G28 offset (machine = logical + offset) in force at a line: pieces are written back in
    the file's logical coordinates."""
    k = bisect.bisect_right(log, line_no, key=lambda item: item[0]) - 1
    return log[max(k, 0)][1]


def _copy_annotated(lines, a, b, idx, pols, out) -> None:
    """Lines a..b into out, the extrusion rows (line index idx, polarity pols) annotated."""
    arr = np.asarray(idx)
    k0, k1 = np.searchsorted(arr, a), np.searchsorted(arr, b)
    rows = dict(zip(idx[k0:k1], pols[k0:k1]))
    for i in range(a, b):
        pol = rows.get(i)
        out.append(lines[i] if pol is None else annotated(lines[i], pol))
