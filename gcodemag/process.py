"""The pipeline: slicer G-code lines + pole map + profile -> magnetised G-code lines.

Pure: lines in, lines out (see :mod:`gcodemag.api` for files). :class:`Processor` cuts the lines into
chunks and runs two stages over each: the analysis (:mod:`gcodemag.process_analysis`: the reader gives
the moves, :mod:`gcodemag.split` gives every extrusion move its domain, splitting it where domains
meet; painted poles from :mod:`gcodemag.toolchange.painting`) and the emitting stage
(:mod:`gcodemag.process_emit`: the lines written back with the profile's coil commands at each change
of target polarity; the coil policy is there). Lines that are not split are passed through as the very
same strings. The analysis needs no output state, so with ``jobs=2`` it runs ahead in a forked worker
(:mod:`gcodemag.process_worker`).

Coil commands already in the input (a line that matches the profile's N, S or off command at any
duty, see :class:`gcodemag.coil.CoilMatcher`: an ``M3`` in a start script written for a
spindle, a hand edit) are refused with their file:line:col, unless ``keep_coil_commands``: they are
then passed through, counted, and followed (after an input ``M3 S255`` the coil is N; after one
whose effect is not exactly one of the profile's states the coil counts as unknown, so the next
extrusion switches it again), and the final coil-off goes after the last of them that can switch
the coil on.
"""

from __future__ import annotations

from typing import Callable, Iterable, Iterator

from . import __version__
from .errors import InputError
from .gcode.header import HEADER_PREFIX, MARK
from .gcode.marks import is_ours, one_line, restore_lines
from .gcode.reader import BOM, GcodeReader
from .gcode.writer import SPLIT_MARK, line_ending
from .polemap.model import PoleMap
from .process_analysis import ChunkAnalyser, ChunkAnalysis
from .process_emit import CoilEmitter
from .process_options import ProcessOptions
from .process_summary import DomainStats, ProcessSummary
from .process_worker import AnalysisWorker, chunks, use_two_processes
from .profiles import Profile
from .toolchange.painting import ToolPainter

__all__ = ["Processor", "process_lines"]


class Processor:
    """Streams lines through the pipeline. Use :meth:`run`; read :attr:`summary` afterwards."""

    def __init__(self, pole_map: PoleMap, profile: Profile, options: ProcessOptions | None = None,
                 *, file: str = "<input>") -> None:
        self._unterminated = False  # the output so far ends without a line ending
        self.map = pole_map
        self.profile = profile
        self.opt = options or ProcessOptions()
        self.file = file
        self.summary = ProcessSummary(frame=pole_map.frame,
                                      frame_offset_mm=tuple(float(v) for v in pole_map.offset_mm))
        self.summary.domains = [DomainStats(d.polarity, d.region, d.stripe, d.stripes, d.label())
                                for d in pole_map.domains]
        pols = list(pole_map.polarity_of)
        # Names are data: written into comments, so never as a line break (a map built in Python
        # skips the loader's check).
        labels = [one_line(d.label()) for d in pole_map.domains]
        self.painter = None
        if self.opt.tool_polarity:
            self.painter = ToolPainter(self.opt.tool_polarity, len(pols),
                                       features_marked=self.opt.features_marked, file=file)
            for pol, label, tool in self.painter.domains:
                pols.append(pol)
                labels.append(label)
                self.summary.domains.append(DomainStats(pol, f"tool T{tool}", None, None, label))
        self.analyser = ChunkAnalyser(pole_map, profile, self.opt, self.summary, self.painter, file=file)
        self.emitter = CoilEmitter(profile, self.opt, self.summary, pols, labels, file=file)
        self._bom = ""
        self._lines_prepared = 0  # input lines seen by _prepare (file line numbers before --reprocess)

    # -- public ------------------------------------------------------------------------------------
    @property
    def reader(self) -> GcodeReader:
        """The analysis stage's reader in this process (with jobs=2 the worker has its own)."""
        return self.analyser.reader

    def run(self, lines: Iterable[str], *, reopen: Callable[[], Iterable[str]] | None = None
            ) -> Iterator[str]:
        """Yield the output text, one string per chunk of input lines.

        ``reopen``, if given, returns a fresh iterator over the same lines (the input file opened
        again). It lets the pipeline run in two processes when :attr:`ProcessOptions.jobs` allows:
        a forked worker reads and splits the moves while this process writes. The output is the
        same byte for byte either way.
        """
        stage = None
        if reopen is not None and use_two_processes(self.opt.jobs):
            stage = AnalysisWorker(self, reopen)
        todo = chunks(lines, self.opt.chunk_lines)
        if stage is None:
            todo = self._decide_features(todo)
        try:
            for chunk, first in todo:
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
                    self.emitter.last_raw = chunk[-1]
                yield self._counted("".join(self.emitter.emit(chunk, analysis, out)))
            if stage is not None:
                stage.finish(self.summary)
                stage = None
        finally:
            if stage is not None:
                stage.close()
        tail = self._counted("".join(self.emitter.finish()))
        if self._unterminated:  # the file's last line has no line ending: it is a line too
            self.summary.lines_out += 1
        yield tail
        self._regions_warnings()

    def _counted(self, text: str) -> str:
        """Count the output's lines (every ending: \n, \r\n and a lone \r) as it goes out."""
        if text:
            n = text.count("\n")
            if "\r" in text:  # CRLF and lone CR endings (a quick scan where there are none)
                n += text.count("\r") - text.count("\r\n")
            self.summary.lines_out += n
            self._unterminated = text[-1] not in "\r\n"
        return text

    # -- both stages -------------------------------------------------------------------------------
    def _decide_features(self, todo: Iterator[tuple[list[str], bool]]
                         ) -> Iterator[tuple[list[str], bool]]:
        """Painted poles must know whether the file marks features before painting its first
        moves (see :meth:`ToolPainter.decide_features`)."""
        return todo if self.painter is None else self.painter.decide_features(todo)

    def _analyse(self, lines: list[str]) -> ChunkAnalysis:
        return self.analyser.analyse(lines)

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
        painted = self.painter is not None
        for k, raw in enumerate(lines):
            if MARK in raw and is_ours(raw) and not (
                    # Painted poles: the tool-change cleaner ran first and marks its own edits
                    # "; gcodemag: ..."; a processed file still shows its header, split pieces and
                    # coil lines, which the cleaner never writes.
                    painted and not raw.startswith(HEADER_PREFIX) and SPLIT_MARK not in raw
                    and not self.analyser.matcher.is_candidate(raw)):
                raise InputError(
                    f"this file was already processed by gcodemag (line {first + k}); run on the "
                    "slicer's original, or pass --reprocess to strip the coil commands and redo it",
                    file=self.file, line=first + k, col=raw.find(MARK) + 1 if
                    not raw.startswith(HEADER_PREFIX) else 1, source_line=raw.rstrip("\r\n"))

    def _restore(self, lines: list[str]) -> list[str]:
        """--reprocess: give back the slicer's lines (see :func:`restore_lines`)."""
        kept, removed, no_newline = restore_lines(lines)
        self.summary.removed_lines += removed
        self.emitter.no_final_newline |= no_newline
        return kept

    def _start(self, lines: list[str], out: list[str]) -> None:
        if lines:
            self.emitter.nl = line_ending(lines[0]) or "\n"
        header = HEADER_PREFIX + one_line(self.opt.header or f"by gcodemag {__version__}") + self.emitter.nl
        pre: list[str] = []
        if lines and lines[0].startswith(";") and not lines[0].startswith(HEADER_PREFIX):
            pre.append(lines.pop(0))
            self.analyser.reader.line_no += 1  # that line is passed through without being read as G-code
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
        out.extend(self.emitter.coil_lines("off", "start, coil off before the first extrusion"))

    def _regions_warnings(self) -> None:
        hit = {d.region for d in self.summary.domains if d.moves and d.region is not None}
        for r in self.map.regions:
            if r.name not in hit:
                self.summary.warnings.append(f'{self.map.source}: region "{r.name}" matches no '
                                             "extrusion move")


def process_lines(lines: Iterable[str], pole_map: PoleMap, profile: Profile,
                  options: ProcessOptions | None = None, *, file: str = "<input>"
                  ) -> tuple[Iterator[str], Processor]:
    """Pure core: returns (output text iterator, processor whose ``summary`` fills as it runs)."""
    proc = Processor(pole_map, profile, options, file=file)
    return proc.run(lines), proc
