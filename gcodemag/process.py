"""The pipeline: slicer G-code lines + pole map + profile -> magnetised G-code lines.

Pure: lines in, lines out (see :mod:`gcodemag.api` for files). Per chunk of lines the analysis stage
(:meth:`Processor._analyse`) has the reader give the moves and :mod:`gcodemag.split` give every
extrusion move its domain (splitting it where domains meet); the emitting stage
(:meth:`Processor._emit`) writes the lines back, inserting the profile's coil commands at each change
of target polarity. Lines that are not split are passed through as the very same strings. The
analysis needs no output state, so with ``jobs=2`` it runs ahead in a forked worker
(:class:`_AnalysisWorker`) that reads the input again and sends a :class:`ChunkAnalysis` per chunk.

Coil policy: the coil is switched off at the start (safety), switched to a move's polarity right before
the move, kept as it is over travel (fewest toggles) unless ``coil_off_on_travel_mm`` says otherwise,
switched off before every pause (M0, M1, M25, M125, M226, M600, M601, PAUSE) and restored before the
next extrusion, and switched off right after the last extrusion.

Coil commands already in the input (a line that matches the profile's N, S or off command at any
duty, see :class:`gcodemag.coil.CoilMatcher`: an ``M3`` in a start script written for a
spindle, a hand edit) are refused with their file:line:col, unless ``keep_coil_commands``: they are
then passed through, counted, and followed (after an input ``M3 S255`` the coil is N; after one
whose effect is not exactly one of the profile's states the coil counts as unknown, so the next
extrusion switches it again), and the final coil-off goes after the last of them that can switch
the coil on.
"""

from __future__ import annotations

import bisect
import math
import os
import pickle
import sys
import threading
import traceback
from dataclasses import asdict, dataclass, field
from itertools import islice
from typing import Callable, Iterable, Iterator

import numpy as np

from . import __version__
from .errors import GcodemagError, InputError
from .gcode.lexer import lex, number_decimals
from .gcode.reader import (BOM, FLAG_INCH, FLAG_REL_E, FLAG_REL_XYZ, MOVE_DTYPE, GcodeReader, Kind,
                           marks_features)
from .gcode.writer import fmt_number, line_ending, split_e_relative, split_relative
from .polemap.model import PoleMap
from .profiles import Profile
from .gcode.arcs import arc_geometry, arc_point
from .gcode.features import NON_OBJECT_FEATURES, PAUSE_CODES
from .gcode.header import HEADER_PREFIX, MARK
from .coil import CoilMatcher
from .frame import part_offset
from .split import arc_pieces, line_pieces

__all__ = ["ProcessOptions", "ProcessSummary", "DomainStats", "Processor", "ChunkAnalysis",
           "process_lines", "PAUSE_CODES", "MARK", "HEADER_PREFIX", "is_marked", "part_offset", "NON_OBJECT_FEATURES",
           "restore_lines"]

ANNOTATION = " ; pole="
SPLIT_MARK = "; gcodemag-split "  # "... ; gcodemag-split 1/3 of: <original line>"


@dataclass(frozen=True, slots=True)
class ProcessOptions:
    """Options of :func:`gcodemag.process` (same names as the CLI flags)."""

    coil_off_on_travel_mm: float | None = None
    annotate_moves: bool = False
    reprocess: bool = False
    header: str = ""             # text after HEADER_PREFIX in the header line
    chunk_lines: int = 16384
    #: Processes: 1 runs the pipeline in this process; 2 forks a worker that reads and splits the
    #: moves while this process writes (a two-stage pipeline: more than 2 is the same as 2). None
    #: chooses: 2 where the machine has a second CPU and this process runs no other threads
    #: (forking a threaded process, e.g. a Jupyter kernel, is not safe), otherwise 1.
    jobs: int | None = None
    #: Painted poles: ((tool, polarity), ...). Where no map region applies, a move takes the polarity
    #: of the tool that prints it; T commands are then not passed to the printer.
    tool_polarity: tuple[tuple[int, str], ...] | None = None
    #: Whether the file marks its features (``;TYPE:`` comments) anywhere (see
    #: :func:`gcodemag.gcode.reader.marks_features`). Painted poles leave the moves before the first
    #: feature comment (the start G-code) unpainted only in a file that marks features. None: the
    #: processor holds the first chunks back until it meets a feature comment or the end.
    features_marked: bool | None = None
    #: Coil commands found in the input: False refuses them (an InputError at the first one);
    #: True keeps them, follows the coil state they set and reports them.
    keep_coil_commands: bool = False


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


#: Summary fields the analysis stage fills (the worker sends them back at the end).
_ANALYSIS_FIELDS = ("tool_changes_removed",)


def _chunks(lines: Iterable[str], size: int) -> Iterator[tuple[list[str], bool]]:
    """(chunk, is first) over the lines; an empty input still gives one (empty) first chunk. Both
    pipeline stages cut the lines here, so they agree on every chunk."""
    it = iter(lines)
    first = True
    while True:
        chunk = list(islice(it, size))
        full = len(chunk) == size  # before the consumer edits the chunk (the header check pops)
        if not chunk and not first:
            return
        yield chunk, first
        first = False
        if not full:
            return


def _use_two_processes(jobs: int | None) -> bool:
    if jobs is not None:
        return jobs >= 2 and _can_fork()
    if not sys.platform.startswith("linux"):
        return False  # fork is not the safe default on macOS, nor there on Windows
    return (len(os.sched_getaffinity(0)) >= 2 and _can_fork()
            and threading.active_count() == 1)  # forking a threaded process can deadlock the child


def _can_fork() -> bool:
    import multiprocessing
    # A daemonic process (e.g. a multiprocessing.Pool worker) may not have children.
    return ("fork" in multiprocessing.get_all_start_methods()
            and not multiprocessing.current_process().daemon)


class _AnalysisWorker:
    """The analysis stage in a forked process: it reads the input again through ``reopen`` and
    sends a :class:`ChunkAnalysis` per chunk down a pipe. The pipe's buffer is the queue, so the
    worker runs at most a chunk or two ahead and memory stays bounded. Errors it meets (a bad line)
    come back as the same exception, raised here at the same chunk."""

    def __init__(self, proc: "Processor", reopen: Callable[[], Iterable[str]]) -> None:
        import multiprocessing
        ctx = multiprocessing.get_context("fork")
        for stream in (sys.stdout, sys.stderr):  # the child flushes them: no buffered text twice
            stream.flush()
        self._recv, send = ctx.Pipe(duplex=False)
        # Forked now, before any line is read: the child starts from this processor's fresh state.
        self._child = ctx.Process(target=_analysis_main, args=(proc, reopen, send, self._recv),
                                  name="gcodemag-analysis", daemon=True)
        self._child.start()
        send.close()

    def _get(self):
        try:
            return self._recv.recv()
        except (EOFError, OSError):  # OSError: the pipe ended in the middle of a message
            self._child.join(timeout=1.0)
            code = self._child.exitcode
            raise GcodemagError("the analysis worker process ended unexpectedly"
                                + (f" (exit code {code})" if code is not None else "")
                                + "; run again with jobs=1 (--jobs 1) to process in one process"
                                ) from None

    def next(self) -> ChunkAnalysis:
        kind, value = self._get()
        if kind == "chunk":
            return value
        self.close()
        if kind == "error":
            raise value
        exc, frames = value
        # A bug in the worker is reported once, as in one process: the worker's exception itself,
        # carrying the worker's frames as a note (not a second traceback of its own).
        exc.add_note("raised in the analysis worker process (--jobs 2), at:\n" + frames.rstrip())
        raise exc.with_traceback(None) from None

    def finish(self, summary: "ProcessSummary") -> None:
        kind, value = self._get()
        if kind != "done":
            self.close()
            raise RuntimeError(f"gcodemag analysis worker: unexpected {kind!r} at the end")
        for name in _ANALYSIS_FIELDS:
            setattr(summary, name, value[name])
        self._child.join()
        self._recv.close()

    def close(self) -> None:
        """Stop the worker (an error here, or the output abandoned): never leave it running."""
        if self._child.is_alive():
            self._child.kill()
        self._child.join()
        self._recv.close()


def _analysis_main(proc: "Processor", reopen: Callable[[], Iterable[str]], conn, parent_end) -> None:
    # The fork copied the parent's read end of the pipe: close it, so that when the parent is gone
    # (killed, or it stopped reading) a send fails with a broken pipe instead of blocking forever.
    parent_end.close()
    try:
        for chunk, first in proc._decide_features(_chunks(reopen(), proc.opt.chunk_lines)):
            text_hash = hash("".join(chunk))  # forked: the same string hash as in the parent
            analysis = proc._analyse(proc._prepare(chunk, first, []))
            analysis.text_hash = text_hash
            conn.send(("chunk", analysis))
        conn.send(("done", {name: getattr(proc.summary, name) for name in _ANALYSIS_FIELDS}))
    except GcodemagError as exc:
        conn.send(("error", exc))
    except BrokenPipeError:
        pass  # the main process stopped reading (it failed or gave up): nothing to report
    except KeyboardInterrupt:
        pass  # Ctrl-C reaches the whole process group: the main process reports it
    except BaseException:
        exc = sys.exc_info()[1]
        frames = "".join(traceback.format_tb(exc.__traceback__))
        try:
            try:
                conn.send(("crash", (exc.with_traceback(None), frames)))
            except (pickle.PicklingError, TypeError, AttributeError):  # an exception pickle refuses
                conn.send(("crash", (RuntimeError(f"{type(exc).__name__}: {exc}"), frames)))
        except OSError:  # the main process is gone already (a broken pipe): nobody to tell
            pass
    finally:
        conn.close()


def restore_lines(lines: Iterable[str]) -> tuple[list[str], int, bool]:
    """The slicer's lines of a processed file: coil lines and the header dropped, split moves
    rejoined from the original kept on their first piece, annotations removed. Returns (lines,
    number of lines dropped, whether the restored text ends without a final newline)."""
    kept: list[str] = []
    removed = 0
    no_newline = False
    for raw in lines:
        if MARK not in raw and ANNOTATION not in raw:
            kept.append(raw)
            continue
        if ANNOTATION in raw:
            raw = _strip_annotation(raw)
        # A split piece's comment is its first one: a split mark further on (in a region name
        # quoted on a coil line, in a user's comment) restores nothing.
        pos = raw.find(";")
        if pos >= 0 and raw.startswith(SPLIT_MARK, pos):
            rest = raw[pos + len(SPLIT_MARK):]
            if rest.startswith("1/") and " of: " in rest:
                nl = line_ending(raw)
                body = rest[rest.index(" of: ") + 5:]
                kept.append(body[: len(body) - len(nl)] + nl if nl else body)
            else:
                removed += 1
                no_newline |= _end_without_newline(raw, kept)
            continue
        if MARK in raw and is_marked(raw):
            removed += 1
            no_newline |= _end_without_newline(raw, kept)
            continue
        kept.append(raw)
    return kept, removed, no_newline


def is_marked(raw: str) -> bool:
    """True for a line gcodemag inserted (coil command, dwell, header)."""
    return MARK in raw and (raw.startswith(HEADER_PREFIX) or raw.rstrip("\r\n").find(MARK) >= 0
                            and _inserted(raw))


def _is_ours(raw: str) -> bool:
    """A line only gcodemag writes: its header, a split piece, or a command ending in
    ``; gcodemag: why`` or ``; gcodemag`` (a user's comment that merely mentions gcodemag is not)."""
    if raw.startswith(HEADER_PREFIX):
        return True
    body = raw.rstrip("\r\n")
    if body.endswith(MARK) or (MARK + ":") in body:
        return True
    pos = body.find(SPLIT_MARK)
    return pos >= 0 and body[pos + len(SPLIT_MARK):pos + len(SPLIT_MARK) + 1].isdigit()


def _inserted(raw: str) -> bool:
    # An inserted line is "<command> ; gcodemag..." or a pure "; gcodemag..." comment; a user's line
    # that merely mentions gcodemag in a comment has other text before it.
    pos = raw.find(MARK)
    tail = raw[pos + len(MARK):pos + len(MARK) + 1]
    return tail in (":", "", "\r", "\n", " ")


class Processor:
    """Streams lines through the pipeline. Use :meth:`run`; read :attr:`summary` afterwards."""

    def __init__(self, pole_map: PoleMap, profile: Profile, options: ProcessOptions | None = None,
                 *, file: str = "<input>") -> None:
        self.map = pole_map
        self.profile = profile
        self.opt = options or ProcessOptions()
        self.file = file
        self.reader = GcodeReader(file=file, firmware=profile.firmware)
        self.summary = ProcessSummary(frame=pole_map.frame,
                                      frame_offset_mm=tuple(float(v) for v in pole_map.offset_mm))
        self.summary.domains = [DomainStats(d.polarity, d.region, d.stripe, d.stripes, d.label())
                                for d in pole_map.domains]
        pols = list(pole_map.polarity_of)
        # Names are data: written into comments, so never as a line break (a map built in Python
        # skips the loader's check).
        self._labels = [_one_line(d.label()) for d in pole_map.domains]
        self._tool_dom: dict[int, int] = {}
        for tool, pol in (self.opt.tool_polarity or ()):
            self._tool_dom[tool] = len(pols)
            pols.append(pol)
            self._labels.append(f"{pol}, painted with tool T{tool}")
            self.summary.domains.append(DomainStats(pol, f"tool T{tool}", None, None, self._labels[-1]))
        self._pol_of = np.array(pols, dtype=object)
        self._pol_list = list(pols)
        self._switch_cache: dict[int, list[str]] = {}
        self._pol_code = np.array([{"N": 1, "S": 2, "off": 0}[p] for p in pols], dtype=np.int8)
        self._coil = {p: profile.coil_commands(p) for p in ("N", "S", "off")}
        self._matcher = CoilMatcher(profile)
        #: "N", "S", "off", or "?" (an input coil command left it in no state of the profile's)
        self._actual = "off"
        # Output since the last extrusion is held back (the "stretch"): the coil-off after the last
        # extrusion of the file, or before a long travel, goes at its start. None before any extrusion.
        self._carry: list[str] | None = None
        self._carry_offs: list[tuple[int, int]] = []  # (position, lines) of pause coil-offs in it
        self._carry_travel_mm = 0.0
        self._stretch_state = "off"
        self._stretch_why = _AFTER_LAST
        self._nl = "\n"
        self._last_raw = ""
        self._warned_n = False
        #: (line number, offset) at every change of the G92/G28 offset, as far as emitted
        self._offsets: list[tuple[int, tuple[float, float, float]]] = [(0, (0.0, 0.0, 0.0))]
        self._features_marked = self.opt.features_marked
        self._bom = ""
        self._no_final_newline = False  # --reprocess: the processed file's last line was ours, unended
        self._lines_prepared = 0  # input lines seen by _prepare (file line numbers before --reprocess)

    # -- public ------------------------------------------------------------------------------------
    def run(self, lines: Iterable[str], *, reopen: Callable[[], Iterable[str]] | None = None
            ) -> Iterator[str]:
        """Yield the output text, one string per chunk of input lines.

        ``reopen``, if given, returns a fresh iterator over the same lines (the input file opened
        again). It lets the pipeline run in two processes when :attr:`ProcessOptions.jobs` allows:
        a forked worker reads and splits the moves while this process writes. The output is the
        same byte for byte either way.
        """
        stage = None
        if reopen is not None and _use_two_processes(self.opt.jobs):
            stage = _AnalysisWorker(self, reopen)
        chunks = _chunks(lines, self.opt.chunk_lines)
        if stage is None:
            chunks = self._decide_features(chunks)
        try:
            for chunk, first in chunks:
                out: list[str] = []
                if stage is not None:
                    analysis = stage.next()
                    if analysis.text_hash != hash("".join(chunk)):
                        raise InputError("the file changed while it was being read (the two "
                                         "pipeline stages read different lines); run again",
                                         file=self.file)
                chunk = self._prepare(chunk, first, out)
                if stage is None:
                    analysis = self._analyse(chunk)
                self.summary.lines_in += len(chunk)
                if chunk:
                    self._last_raw = chunk[-1]
                yield "".join(self._emit(chunk, analysis, out))
            if stage is not None:
                stage.finish(self.summary)
                stage = None
        finally:
            if stage is not None:
                stage.close()
        yield "".join(self._finish())
        self._regions_warnings()

    # -- chunk processing --------------------------------------------------------------------------
    def _decide_features(self, chunks: Iterator[tuple[list[str], bool]]
                         ) -> Iterator[tuple[list[str], bool]]:
        """Painted poles must know whether the file marks features before painting its first
        moves: hold chunks back until the first feature comment (or the end of the file)."""
        if not self._tool_dom or self._features_marked is not None:
            yield from chunks
            return
        held = []
        for item in chunks:
            held.append(item)
            if marks_features(item[0]):
                self._features_marked = True
                break
        else:
            self._features_marked = False
        yield from held
        yield from chunks

    def _prepare(self, lines: list[str], first: bool, out: list[str]) -> list[str]:
        """What both pipeline stages do to a chunk's lines before reading them (--reprocess
        restores the slicer's lines; the first chunk gets the header checks)."""
        if first and lines and lines[0][:1] == BOM:
            # A byte-order mark is read past, and written back first in the output (_start).
            lines = [lines[0][1:]] + lines[1:]
            self._bom = BOM
        if self.opt.reprocess:
            lines = self._restore(lines)
        else:
            self._refuse_processed(lines)
        if first:
            self._start(lines, out)
        return lines

    def _refuse_processed(self, lines: list[str]) -> None:
        """A file gcodemag already processed (its header, or any line it inserts, anywhere: lines
        may have been prepended) is refused at the first such line, before the output is renamed
        into place; the input is read once, as it streams."""
        first = self._lines_prepared + 1
        self._lines_prepared += len(lines)
        if MARK not in "".join(lines):  # the common case, in C
            return
        painted = bool(self._tool_dom)
        for k, raw in enumerate(lines):
            if MARK in raw and _is_ours(raw) and not (
                    # Painted poles: the tool-change cleaner ran first and marks its own edits
                    # "; gcodemag: ..."; a processed file still shows its header, split pieces and
                    # coil lines, which the cleaner never writes.
                    painted and not raw.startswith(HEADER_PREFIX) and SPLIT_MARK not in raw
                    and not self._matcher.is_candidate(raw)):
                raise InputError(
                    f"this file was already processed by gcodemag (line {first + k}); run on the "
                    "slicer's original, or pass --reprocess to strip the coil commands and redo it",
                    file=self.file, line=first + k, col=raw.find(MARK) + 1 if
                    not raw.startswith(HEADER_PREFIX) else 1, source_line=raw.rstrip("\r\n"))

    def _analyse(self, lines: list[str]) -> ChunkAnalysis:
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
                d, sp = arc_pieces(self.map, ext[ar])
                doms[ar] = d
                for r, pieces in sp.items():
                    splits[int(ar[r])] = pieces
            if self._tool_dom:
                self._paint(ext, doms, splits)
        specials: list[tuple[int, int]] = []   # (line index, 2 pause | 3 drop | 4 input coil)
        coil_in: dict[int, str] = {}
        matcher = self._matcher
        heads = matcher.first_words
        for i, code, _ in chunk.events:
            if code in PAUSE_CODES:
                specials.append((i, 2))
            elif self._tool_dom and code[0] == "T" and code[1:].isdigit():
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
                             _move_lengths(ext), ext["e_mm"], specials, travel_idx, travel_mm,
                             reader.offset_log[n_offsets:], coil_in=coil_in)

    def _refuse_coil_command(self, raw: str, line_no: int) -> InputError:
        body = raw.rstrip("\r\n")
        col = len(body) - len(body.lstrip()) + 1
        head = body.split(";")[0].split()
        if head and head[0][:1] in "Nn" and head[0][1:].isdigit() and len(head) > 1:
            col = body.find(head[1], col - 1) + 1  # point at the command, past its line number
        return InputError(
            f"the input already switches the coil: this line is a coil command of profile "
            f"{self.profile.name!r} (N: {' / '.join(self._coil['N'])}; S: {' / '.join(self._coil['S'])}; "
            f"off: {' / '.join(self._coil['off'])}; at any duty). gcodemag switches the coil itself; "
            "a start script written for a spindle or a hand edit would leave it on. Remove the line, "
            "or pass --keep-coil-commands to keep it (gcodemag then follows the state it sets and "
            "still switches the coil off at the end)",
            file=self.file, line=line_no, col=col, source_line=body)

    def _restore(self, lines: list[str]) -> list[str]:
        """--reprocess: give back the slicer's lines (see :func:`restore_lines`)."""
        kept, removed, no_newline = restore_lines(lines)
        self.summary.removed_lines += removed
        self._no_final_newline |= no_newline
        return kept

    def _merge_same_polarity(self, doms, splits) -> None:
        """Split only where the polarity changes; a move whose pieces agree stays one line."""
        pol_of = self._pol_list
        for r, pieces in list(splits.items()):
            if len(pieces) == 2 and pol_of[pieces[0][2]] != pol_of[pieces[1][2]]:
                self.summary.split_moves += 1
                self.summary.pieces_added += 1
                continue
            merged = _joined(pieces, lambda d0, d1: pol_of[d0] == pol_of[d1])
            if len(merged) == 1:
                del splits[r]
                doms[r] = merged[0][2]
            else:
                splits[r] = merged
                self.summary.split_moves += 1
                self.summary.pieces_added += len(merged) - 1

    def _start(self, lines: list[str], out: list[str]) -> None:
        if lines:
            self._nl = line_ending(lines[0]) or "\n"
        header = HEADER_PREFIX + _one_line(self.opt.header or f"by gcodemag {__version__}") + self._nl
        pre: list[str] = []
        if lines and lines[0].startswith(";") and not lines[0].startswith(HEADER_PREFIX):
            pre.append(lines.pop(0))
            self.reader.line_no += 1  # that line is passed through without being read as G-code
            self.summary.lines_in += 1
        if self._bom:
            if pre:
                pre[0] = self._bom + pre[0]
            else:
                # Marlin and Klipper do not run a line that starts with the mark (Marlin's
                # gcode/parser.cpp GCodeParser::parse bails when the first letter is not G, M or T;
                # Klipper's klippy/gcode.py takes "\ufeffM83" for an unknown command): the
                # slicer's first command would have been lost on the printer.
                # Our header takes the mark now, so that command runs, as it is read here.
                header = self._bom + header
                if lines and lines[0].strip():
                    self.summary.warnings.append(
                        f"{self.file}:1: the file starts with a UTF-8 byte-order mark, so a printer "
                        f"would not have run its first line ({lines[0].strip()!r}); gcodemag read "
                        "it, and in the output the mark is before the header, so it runs")
        out.extend(pre)
        out.append(header)
        out.extend(self._coil_lines("off", "start, coil off before the first extrusion"))

    def _offset_at(self, line_no: int) -> tuple[float, float, float]:
        """G92/G28 offset (machine = logical + offset) in force at a line: pieces are written back in
        the file's logical coordinates."""
        log = self._offsets
        k = bisect.bisect_right(log, line_no, key=lambda item: item[0]) - 1
        return log[max(k, 0)][1]

    def _paint(self, ext, doms, splits) -> None:
        """Where no map region applies (domain 0), take the polarity of the move's tool."""
        tools = np.where(ext["tool"] < 0, 0, ext["tool"])  # firmware starts on T0
        # Skirt, brim, purge and the start G-code are printed with some tool but are not the part:
        # they stay at the map's default (the coil need not heat for them).
        features = self.reader.features
        marked = self._features_marked
        if marked:
            skip = [k for k, name in enumerate(features)
                    if any(w in name.lower() for w in NON_OBJECT_FEATURES)]
            not_part = np.isin(ext["feature"], skip) | (ext["feature"] < 0)
        else:
            not_part = np.zeros(len(ext), dtype=bool)
        known = np.isin(tools, list(self._tool_dom))
        need = ((doms == 0) & ~not_part) | np.isin(np.arange(len(ext)), list(splits))
        bad = np.nonzero(need & ~known)[0]
        if len(bad):
            r = ext[bad[0]]
            raise InputError(f"extrusion printed with tool T{int(tools[bad[0]])}, which "
                             "--poles-from-tools gives no polarity (add e.g. "
                             f"T{int(tools[bad[0]])}=off)", file=self.file, line=int(r["line"]))
        lut = np.zeros(max(self._tool_dom) + 1, dtype=np.int32)
        for tool, dom in self._tool_dom.items():
            lut[tool] = dom
        zero = np.nonzero((doms == 0) & ~not_part)[0]
        doms[zero] = lut[tools[zero]]
        for r, pieces in list(splits.items()):
            if not_part[r]:
                continue
            painted = [(t0, t1, dom if dom else int(lut[tools[r]])) for t0, t1, dom in pieces]
            merged = _joined(painted, lambda d0, d1: d0 == d1)
            if len(merged) == 1:
                del splits[r]
                doms[r] = merged[0][2]
            else:
                splits[r] = merged

    def _stats(self, a: ChunkAnalysis) -> None:
        s = self.summary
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
            self._add(k, int(counts[k]), float(lsum[k]), float(esum[k]), int(first[k]), int(last[k]))

    def _add(self, k, moves, length, e, first, last) -> None:
        d = self.summary.domains[k]
        d.moves += moves
        d.length_mm += length
        d.e_mm += e
        d.first_line = first if d.first_line is None else min(d.first_line, first)
        d.last_line = last if d.last_line is None else max(d.last_line, last)
        self.summary.length_mm[d.polarity] += length
        self.summary.e_mm[d.polarity] += e

    # -- emitting ----------------------------------------------------------------------------------
    def _coil_lines(self, polarity: str, why: str) -> list[str]:
        cmds = self._coil[polarity]
        nl = self._nl
        self.summary.coil_commands += 1
        first = f"{cmds[0]} {MARK}: {why}{nl}"
        return [first] + [f"{c} {MARK}{nl}" for c in cmds[1:]]

    def _switch(self, polarity: str, dom: int, out: list[str]) -> None:
        if polarity != self._actual:
            block = self._switch_cache.get(dom)
            if block is None:  # the lines for a domain are the same every time: make them once
                block = self._switch_cache[dom] = self._coil_lines(polarity, self._labels[dom])
            else:
                self.summary.coil_commands += 1
            out.extend(block)
            self._actual = polarity
            self.summary.toggles += 1

    def _off_lines(self, why: str) -> list[str]:
        self._actual = "off"
        self.summary.toggles += 1
        return self._coil_lines("off", why)

    def _emit(self, lines: list[str], a: ChunkAnalysis, out: list[str]) -> list[str]:
        """Write the chunk: unchanged lines are copied in slices; work is done only at the events
        (a move whose polarity differs from the coil's, a split move, a pause, a dropped line, the
        start of a long travel). Returns the text to write now; the stretch after the chunk's last
        extrusion is held back for the next chunk."""
        self._stats(a)  # by domain, before pieces of the same polarity are joined
        self._merge_same_polarity(a.doms, a.splits)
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
        ready = self._batch_piece_texts(lines, a) if splits else {}
        rec_at = {k: j for j, k in enumerate(a.split_keys.tolist())} if len(ready) < len(splits) \
            else {}
        stretch = -1 if self._carry is None else 0   # position in out where the stretch starts
        offs = [(p, c) for p, c in self._carry_offs] if self._carry is not None else []
        state_at_stretch = self._stretch_state
        why = self._stretch_why
        on_line = -1  # the last input coil command that can leave the coil on, in this chunk
        prev = 0
        ann = _annotated
        last_line = idx[-1] if n_rows else -1
        after_last = -1  # where in out the line after the chunk's last extrusion goes, if copied
        for line, order, what in events:
            if line > prev:
                if prev <= last_line < line:
                    after_last = len(out) + last_line - prev + 1
                if annotate:
                    self._copy_annotated(lines, prev, line, idx, first_pol, out)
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
                self._copy_annotated(lines, prev, len(lines), idx, first_pol, out)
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

    def _copy_annotated(self, lines, a, b, idx, pols, out) -> None:
        arr = np.asarray(idx)
        k0, k1 = np.searchsorted(arr, a), np.searchsorted(arr, b)
        rows = dict(zip(idx[k0:k1], pols[k0:k1]))
        for i in range(a, b):
            pol = rows.get(i)
            out.append(lines[i] if pol is None else _annotated(lines[i], pol))

    def _long_travels(self, tidx, lens, idx, limit, on_in=()) -> list[tuple[int, float, int]]:
        """(line where the off goes, travel mm, next row) for every gap between extrusions longer
        than limit; ``tidx``, ``lens``: line index and length of the chunk's travel moves. The off
        goes right after the gap's last input coil command that can switch the coil on (``on_in``,
        sorted line indices), if there is one, else right after the extrusion."""
        cum = np.concatenate([[0.0], np.cumsum(lens)])
        out = []
        bounds = [-1] + list(idx)
        for k in range(len(bounds)):
            a = bounds[k]
            b = bounds[k + 1] if k + 1 < len(bounds) else None
            if b is None:
                self._carry_travel_mm += float(cum[-1] - cum[np.searchsorted(tidx, a, side="right")])
                break
            dist = float(cum[np.searchsorted(tidx, b)] - cum[np.searchsorted(tidx, a, side="right")])
            j = bisect.bisect_left(on_in, b) - 1
            last_on = on_in[j] if j >= 0 and on_in[j] > a else None
            if k == 0:
                dist += self._carry_travel_mm
                self._carry_travel_mm = 0.0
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

    def _batch_piece_texts(self, lines, a: ChunkAnalysis) -> dict[int, list[str]]:
        """Piece lines of every simple split move of a chunk at once (straight, absolute XYZ, mm,
        words X Y Z E F only): the new numbers are computed with numpy and formatted in bulk."""
        if len(self._offsets) > 1:
            return {}  # G92 shifts in the file: the general writer handles offsets
        splits, recs = a.splits, a.split_recs
        simple = np.nonzero((recs["arc"] == 0) & ((recs["flags"] & (FLAG_INCH | FLAG_REL_XYZ)) == 0))[0]
        if not len(simple):
            return {}
        keys = a.split_keys[simple]
        line_idx = recs["idx"][simple].tolist()
        parsed, sel = [], []
        for j, r, i in zip(simple.tolist(), keys.tolist(), line_idx):
            if r not in splits:
                continue  # its pieces were all of one polarity: joined again
            raw = lines[i]
            nl = line_ending(raw)
            body = raw[: len(raw) - len(nl)] if nl else raw
            if ";" in body:
                continue
            parts = body.split()
            if parts[0] not in ("G0", "G1"):
                continue
            words = {}
            for w in parts[1:]:
                if w[:1] not in _PLAIN_LETTERS or len(w) < 2 or not _plain_number(w[1:]):
                    break  # "E0.5e1": the lexer reads that as two words; the general writer does too
                words[w[:1]] = w[1:]
            else:
                if "E" in words:
                    parsed.append((r, parts[0], body, nl, words))
                    sel.append(j)
        if not parsed:
            return {}
        sub = recs[np.array(sel)]
        ts = [[pc[1] for pc in splits[r][:-1]] for r, *_ in parsed]
        counts = [len(t) for t in ts]
        owner = np.repeat(np.arange(len(parsed)), counts)
        tt = np.fromiter((t for row in ts for t in row), dtype=np.float64, count=sum(counts))
        # The new numbers, formatted column by column at the decimals of each row's own word (all
        # rows of a file usually share them, so a column is one comprehension).
        texts_of = {}
        for letter, a, b, least in (("X", "x0", "x1", 3), ("Y", "y0", "y1", 3), ("Z", "z0", "z1", 3),
                                    ("E", "e0", None, 4)):
            if b is None:
                e1 = np.array([float(p[4]["E"]) for p in parsed])[owner]
                v0 = sub["e0"][owner]
                vals = (v0 + (e1 - v0) * tt).tolist()
            else:
                v0, v1 = sub[a][owner], sub[b][owner]
                vals = (v0 + (v1 - v0) * tt).tolist()
            decs = [_decimals(p[4].get(letter, ""), least) for p in parsed]
            if min(decs) == max(decs):
                fmt = _FMT[decs[0]]
                texts_of[letter] = [(fmt % v).rstrip("0").rstrip(".") or "0" for v in vals]
            else:
                row_dec = np.repeat(decs, counts).tolist()
                texts_of[letter] = [(_FMT[d] % v).rstrip("0").rstrip(".") or "0"
                                    for v, d in zip(vals, row_dec)]
        rel_e = ((sub["flags"] & FLAG_REL_E) != 0).tolist()
        out: dict[int, list[str]] = {}
        k = 0
        mark = SPLIT_MARK
        default_end = self._nl
        for j, (r, head, body, nl, words) in enumerate(parsed):
            m = counts[j]
            n = m + 1
            cols = []
            for letter in ("X", "Y", "Z"):
                text = words.get(letter)
                if text is not None:
                    col = [letter + v for v in texts_of[letter][k:k + m]]
                    col.append(letter + text)
                    cols.append(col)
            etext = words["E"]
            if rel_e[j]:
                es = split_e_relative(etext, [p[1] - p[0] for p in splits[r]], min_decimals=4)
            else:
                es = texts_of["E"][k:k + m]
                es.append(etext)
            k += m
            if _e_starved(es, None if rel_e[j] else float(sub["e0"][j]), etext):
                continue  # a piece would get no E at these decimals: the general writer adds some
            end = nl or default_end
            f_word = " F" + words["F"] if "F" in words else ""
            if len(cols) == 2:  # X and Y, the usual move
                cx, cy = cols
                texts = [f"{head} {cx[0]} {cy[0]} E{es[0]}{f_word} {mark}1/{n} of: {body}{end}"]
                texts += [f"{head} {cx[q]} {cy[q]} E{es[q]} {mark}{q + 1}/{n}{end}"
                          for q in range(1, n)]
            else:
                texts = [" ".join([head] + [c[0] for c in cols])
                         + f" E{es[0]}{f_word} {mark}1/{n} of: {body}{end}"]
                texts += [" ".join([head] + [c[q] for c in cols]) + f" E{es[q]} {mark}{q + 1}/{n}{end}"
                          for q in range(1, n)]
            if not nl:
                texts[-1] = texts[-1][: -len(end)]
            out[r] = texts
        return out

    def _drop_carry_offs(self) -> None:
        """Remove the pause coil-offs from the held-back stretch (an off at its start replaces them)."""
        for p, c in sorted(self._carry_offs, reverse=True):
            del self._carry[p:p + c]
            self.summary.toggles -= 1
            self.summary.coil_commands -= 1
        self._carry_offs = []

    def _finish(self) -> list[str]:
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
            out.extend(self._coil_lines("off", "end of file"))
            self._actual = "off"
        last = self._last_raw
        no_final_newline = self._no_final_newline or bool(last and not line_ending(last))
        if out and no_final_newline and line_ending(out[-1]):
            # The input ends without a newline, so does the output: --reprocess then gives the
            # input back byte for byte (see _restore).
            out[-1] = out[-1][: -len(line_ending(out[-1]))]
        return out

    def _no_newline_fix(self, out: list[str] | None = None) -> list[str]:
        """A line ending to write before our lines when the text so far ends without one (the
        file's last line had no newline)."""
        last = next((t for t in reversed(out or []) if t), None)
        if last is None:
            last = self._last_raw
        return [self._nl] if last and not line_ending(last) else []

    def _note_input_coil(self, line_no: int, raw: str, state: str) -> None:
        if self.summary.input_coil_lines == 1:
            self.summary.warnings.append(
                f"{self.file}:{line_no}: the input's own coil command {raw.split(';')[0].strip()!r} "
                "was kept (--keep-coil-commands); gcodemag followed the state it sets"
                + ("" if state != "?" else " (not one of the profile's full-power states: the "
                   "coil counts as unknown until gcodemag switches it)"))

    def _regions_warnings(self) -> None:
        hit = {d.region for d in self.summary.domains if d.moves and d.region is not None}
        for r in self.map.regions:
            if r.name not in hit:
                self.summary.warnings.append(f'{self.map.source}: region "{r.name}" matches no '
                                             "extrusion move")

    # -- writing pieces ----------------------------------------------------------------------------
    def _piece_texts(self, raw: str, row, pieces) -> list[str]:
        """The G-code lines for the pieces of one split move, in the input's style."""
        row = dict(zip(_NAMES, row.item()))  # plain floats: numpy scalar access is slow here
        nl = line_ending(raw)
        body = raw[: len(raw) - len(nl)] if nl else raw
        semi = body.find(";")
        code_text = body[:semi] if semi >= 0 else body
        w = lex(code_text, file=self.file, line_no=int(row["line"])).words
        head = code_text.split()[0].upper()
        if head[:1] == "N":
            head = code_text.split()[1].upper()
            if not self._warned_n:
                self.summary.warnings.append(f"{self.file}: split moves drop their N line numbers and "
                                             "checksums (a host adds its own when streaming)")
                self._warned_n = True
        flags = int(row["flags"])
        inch = bool(flags & FLAG_INCH)
        rel = bool(flags & FLAG_REL_XYZ)
        rel_e = bool(flags & FLAG_REL_E)
        k = 25.4 if inch else 1.0
        off = self._offset_at(int(row["line"]))
        ends_t = [p[1] for p in pieces]
        fr = [p[1] - p[0] for p in pieces]
        arc = int(row["arc"])
        p0 = np.array([row["x0"], row["y0"], row["z0"]])
        p1 = np.array([row["x1"], row["y1"], row["z1"]])
        if arc:
            cmd = "G2" if arc == 2 else "G3"
            rad, a0, sweep = arc_geometry(row["x0"], row["y0"], row["x1"], row["y1"], row["cx"],
                                          row["cy"], arc == 2, int(row["turns"]))
            pts = arc_point(row["cx"], row["cy"], rad, a0, sweep, row["z0"], row["z1"],
                            np.asarray(ends_t))
        else:
            cmd = head if head in ("G0", "G1", "G00", "G01") else "G1"
            pts = p0[None, :] + np.asarray(ends_t)[:, None] * (p1 - p0)[None, :]
        cols: dict[str, list[str]] = {}
        for ax, letter in enumerate("XYZ"):
            if letter not in w and not (arc and letter in "XY"):
                continue
            text = w.get(letter)
            dec = max(number_decimals(text) if text else 3, 4 if inch else 3)
            logical = (pts[:, ax] - off[ax]) / k
            if rel:
                start = (p0[ax] - off[ax]) / k
                if text is None:
                    text = fmt_number((p1[ax] - p0[ax]) / k, dec)
                cols[letter] = split_relative(text, list(logical - start), dec)
            else:
                vals = [fmt_number(v, dec) for v in logical[:-1]]
                cols[letter] = vals + [text if text is not None else fmt_number(logical[-1], dec)]
        if arc:
            dec_ij = max(number_decimals(w.get("I", "0.000")), number_decimals(w.get("J", "0.000")), 3)
            starts = np.vstack([p0[None, :], pts[:-1]])
            cols["I"] = [fmt_number((row["cx"] - s[0]) / k, dec_ij) for s in starts]
            cols["J"] = [fmt_number((row["cy"] - s[1]) / k, dec_ij) for s in starts]
            # A piece sweeping more than a full circle keeps its extra turns (P, as the reader
            # reads it: P = extra turns + 1); a piece within one turn needs no P.
            extra_turns = [math.ceil(abs(sweep) * f / (2 * math.pi) - 1e-9) - 1 for f in fr]
            if any(extra_turns):
                cols["P"] = [str(t + 1) if t > 0 else "" for t in extra_turns]
        cols["E"] = _e_pieces(w["E"], row["e0"] / k, fr, ends_t, rel_e)
        extra = [f"{L}{v}" for L, v in w.items() if L not in "XYZEFIJRP"]
        out = []
        n = len(pieces)
        for j in range(n):
            words = [cmd] + [f"{L}{cols[L][j]}" for L in ("X", "Y", "Z", "I", "J", "P")
                             if L in cols and cols[L][j]]
            words.append(f"E{cols['E'][j]}")
            if j == 0:
                if "F" in w:
                    words.append(f"F{w['F']}")
                words += extra
            text = " ".join(words)
            # The first piece keeps the original line, so --reprocess can rejoin the move exactly.
            text += f" {SPLIT_MARK}{j + 1}/{n}" + (f" of: {body}" if j == 0 else "")
            out.append(text + (nl or self._nl))
        if not nl:
            out[-1] = out[-1][: -len(self._nl)]
        return out


_NAMES = MOVE_DTYPE.names
_AFTER_LAST = "after the last extrusion"


_PLAIN_LETTERS = frozenset("XYZEF")
_FMT = {d: f"%.{d}f" for d in range(0, 40)}  # by decimals; more than 39 is not a G-code number


def _one_line(text: str) -> str:
    """Text for a comment: control characters and line/paragraph separators escaped
    (``\\n``, ``\\x0b``, ``\\u2028``), so it can never become a line of its own."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() or c == " " else c.encode("unicode_escape").decode("ascii")
                   for c in text)


def _plain_number(text: str) -> bool:
    """Digits with at most one point and a sign: nothing the lexer would read differently."""
    body = text[1:] if text[:1] in "+-" else text
    return body.isascii() and body.replace(".", "", 1).isdigit()


def _decimals(text: str, least: int) -> int:
    dot = text.find(".")
    return least if dot < 0 else max(len(text) - dot - 1, least)


def _e_pieces(etext: str, e0: float, fr: list[float], ends_t: list[float], rel_e: bool) -> list[str]:
    """E words of a split move's pieces (relative: adding up exactly to the original's digits;
    absolute: interpolated, the last one the original). A piece shorter than the last printed
    digit of E would get none of it and print as a travel: such moves get more decimals (up to 8)."""
    dec = max(number_decimals(etext), 4)
    e1 = float(etext)
    while True:
        if rel_e:
            vals = split_e_relative(etext, fr, min_decimals=dec)
        else:
            vals = [fmt_number(e0 + (e1 - e0) * t, dec) for t in ends_t[:-1]] + [etext]
        if dec >= 8 or not _e_starved(vals, None if rel_e else e0, etext):
            return vals
        dec += 1


def _e_starved(vals: list[str], e0: float | None, etext: str) -> bool:
    """Whether an extruding move's E pieces leave one piece without E (relative: a zero piece;
    absolute, e0 the E before the move: a piece ending where the one before it ended)."""
    if e0 is None:
        return float(etext) != 0.0 and any(float(v) == 0.0 for v in vals)
    printed = [round(e0, 9)] + [float(v) for v in vals]
    if printed[-1] == printed[0]:
        return False
    dec = max(number_decimals(v) for v in vals)
    printed[0] = round(e0, dec)
    return any(a == b for a, b in zip(printed[:-1], printed[1:]))


def _joined(pieces: list, same: Callable[[int, int], bool]) -> list:
    """Neighbouring pieces whose domains are ``same`` joined into one (keeping the first's domain)."""
    merged = [pieces[0]]
    for t0, t1, dom in pieces[1:]:
        if same(merged[-1][2], dom):
            merged[-1] = (merged[-1][0], t1, merged[-1][2])
        else:
            merged.append((t0, t1, dom))
    return merged


def _move_lengths(rows) -> np.ndarray:
    dx = rows["x1"] - rows["x0"]
    dy = rows["y1"] - rows["y0"]
    dz = rows["z1"] - rows["z0"]
    length = np.sqrt(dx * dx + dy * dy + dz * dz)
    arcs = np.nonzero(rows["arc"] != 0)[0]
    for j in arcs.tolist():
        r = rows[j]
        rad, _, sweep = arc_geometry(r["x0"], r["y0"], r["x1"], r["y1"], r["cx"], r["cy"],
                                     r["arc"] == 2, int(r["turns"]))
        length[j] = float(np.hypot(abs(sweep) * rad, dz[j]))
    return length


def _end_without_newline(removed: str, kept: list[str]) -> bool:
    """A removed line of ours without a line ending was the file's last: the input's last line had
    no newline either (``_finish`` writes it so), so the restored text ends without one (when that
    line is in this chunk; else ``_finish`` takes the newline off the output's end). True then."""
    if line_ending(removed):
        return False
    if kept:
        kept[-1] = kept[-1][: len(kept[-1]) - len(line_ending(kept[-1]))]
    return True


def _annotated(raw: str, pol: str) -> str:
    nl = line_ending(raw)
    return raw[: len(raw) - len(nl)] + ANNOTATION + pol + nl


def _strip_annotation(raw: str) -> str:
    nl = line_ending(raw)
    pos = raw.rfind(ANNOTATION)
    return raw[:pos] + nl


def process_lines(lines: Iterable[str], pole_map: PoleMap, profile: Profile,
                  options: ProcessOptions | None = None, *, file: str = "<input>"
                  ) -> tuple[Iterator[str], Processor]:
    """Pure core: returns (output text iterator, processor whose ``summary`` fills as it runs)."""
    proc = Processor(pole_map, profile, options, file=file)
    return proc.run(lines), proc
