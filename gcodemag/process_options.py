"""The options of a ``process`` run: the pipeline's (:class:`ProcessOptions`) and a whole job's
(:class:`ProcessJob`, what :func:`gcodemag.api.process` takes beside the input and the map)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .profiles import Profile

__all__ = ["ProcessOptions", "ProcessJob"]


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


@dataclass(frozen=True, slots=True)
class ProcessJob:
    """One :func:`gcodemag.api.process` run beside its input and map: where to write, what to add,
    and the pipeline options a caller sets (same names as the CLI flags; see ``process``)."""

    profile: "str | Profile | None" = None
    output: str | None = None
    in_place: bool = False
    report: str | None = None
    coil_off_on_travel_mm: float | None = None
    annotate_moves: bool = False
    reprocess: bool = False
    poles_from_tools: str | None = None
    thermal_guard: bool = False
    jobs: int | None = None
    keep_coil_commands: bool = False
    allow_unmagnetised: bool = False

    def pipeline_options(self, *, header: str, tool_polarity: tuple[tuple[int, str], ...] | None,
                         features_marked: bool | None) -> ProcessOptions:
        """The Processor's options for this job, with what ``process`` worked out from the files."""
        return ProcessOptions(coil_off_on_travel_mm=self.coil_off_on_travel_mm,
                              annotate_moves=self.annotate_moves, reprocess=self.reprocess,
                              header=header, tool_polarity=tool_polarity, jobs=self.jobs,
                              keep_coil_commands=self.keep_coil_commands,
                              features_marked=features_marked)
