"""The documented Python API over files. The CLI is a thin wrapper over these functions."""

from __future__ import annotations

import contextlib
import os
from dataclasses import replace
from pathlib import Path
from typing import Iterator

from . import __version__
from .errors import InputError
from .frame import map_name, part_offset
from .gcode.header import header_text, round_offset
from .gcode.reader import marks_features
import numpy as np

from .files.inputs import check_input, open_gcode_lines, spooled
from .files.outputs import Outputs, input_files, json_text, same_file, write_json
from .polemap import PoleMap, resolve_map
from .gcode.marks import restore_lines
from .process import Processor
from .process_options import ProcessJob, ProcessOptions
from .process_summary import ProcessSummary
from .profiles import Profile, profile_dirs, resolve_profile

__all__ = ["process", "ProcessJob", "process_iter", "time_remaining", "default_output_path", "resolve_map",
           "resolve_profile", "write_json", "profile_ref", "input_files"]


#: With jobs=None, files smaller than this are processed in one process.
AUTO_JOBS_MIN_BYTES = 2_000_000


def default_output_path(input_path: str) -> str:
    p = Path(input_path)
    return str(p.with_name(p.stem + ".mag" + (p.suffix or ".gcode")))


def process(input: str, pole_map: str | os.PathLike | PoleMap | None = None,
            job: ProcessJob | None = None, **fields) -> ProcessSummary:
    """Magnetise a slicer G-code file: give every extrusion its polarity, insert the coil commands.

    Parameters
    ----------
    input : str
        G-code file from the slicer, or ``"-"`` for stdin. Stdin, a FIFO or ``/dev/fd/N`` (a
        shell's ``<(...)``) is copied once to a temporary file and read from there.
    pole_map : path or PoleMap
        The pole map (TOML, see the README).
    job : ProcessJob, optional
        All the options below in one record; ``fields`` given as keywords (the same names) override
        its values, so ``process(path, map, output="o.gcode")`` needs no record.
    profile : str or Profile, optional
        Shipped profile name, path to a profile file, or a loaded profile. Default ``sandraw-s180``.
    output : str, optional
        Where to write (``"-"`` for stdout). Default: ``<input stem>.mag.gcode`` beside the input.
        The input's own path means in-place editing.
    in_place : bool
        Replace the input (what slicer post-processing expects). Atomic: on any error the input is
        left untouched. Through a symbolic link the file it points to is replaced (the link stays);
        a file with several hard links is replaced by a new file under this name only.
    report : str, optional
        Write the summary as JSON here.
    coil_off_on_travel_mm, annotate_moves, reprocess, keep_coil_commands
        See :class:`gcodemag.ProcessOptions`. A coil command already in the input is refused
        (InputError with its file:line:col) unless ``keep_coil_commands``.
    thermal_guard : bool
        Simulate the coil (see ``gcodemag check``) and, where its temperature or duty limit would be
        exceeded, insert coil-off cool-down dwells at the next layer change (or lower the duty
        where the profile's driver takes PWM), so that ``check`` passes; reports the time added.
    poles_from_tools : str, optional
        Painted poles, e.g. ``"T0=N,T1=S"``: where no map region applies, each tool's extrusions get
        that polarity (a map, if also given, overrides it in its regions).
    jobs : int, optional
        1: run in this process. 2: a forked worker process reads and splits the moves while this
        one writes (same output, about 1.3x faster on a large file). Default: 2 for a file over
        2 MB where there is a second CPU and no other thread in this process (so not in a Jupyter
        kernel, where forking is unsafe), else 1.
    allow_unmagnetised : bool
        Write the output even when no extrusion falls in any region of the map and nothing is
        magnetised (otherwise an :class:`InputError` names the map's and the part's bounds, and
        nothing is written).

    Returns
    -------
    ProcessSummary

    Raises
    ------
    InputError
        Bad paths, an output that names an input, an unwritable output; nothing is written then.
    """
    from .toolchange.painting import parse_tool_poles
    job = ProcessJob(**fields) if job is None else replace(job, **fields)
    check_input(input, "G-code file")
    prof = resolve_profile(job.profile)
    tool_polarity = parse_tool_poles(job.poles_from_tools) if job.poles_from_tools is not None else None
    if pole_map is None and tool_polarity is None:
        raise InputError("give a pole map (--pole-map) or painted poles (--poles-from-tools)")
    pmap = resolve_map(pole_map) if pole_map is not None else PoleMap([], source="<tools>")
    output, in_place = _output_of(input, job.output, job.in_place)
    inputs = input_files(input, pole_map, prof)
    with Outputs(inputs, in_place=input if in_place else None) as outs, \
            contextlib.ExitStack() as stack:
        # every output is staged (its folder proven writable) before the input is read
        out_file = outs.add(output, "output")
        report_file = outs.add(job.report, "report") if job.report else None
        input_path = stack.enter_context(spooled(input))
        name = "<stdin>" if input == "-" else input
        offset, warnings = None, []
        if pmap.frame == "part" and pole_map is not None:
            offset, warnings = _placed_offset(input_path, pmap, prof, name, job.reprocess, tool_polarity)
            pmap = pmap.translated(offset)
        warnings += _file_warnings(input, in_place, out_file, report_file)
        header = header_text(__version__, map_name(pmap), profile_ref(prof), offset_mm=offset,
                             note="coil lines end in '; gcodemag'; run with --reprocess to redo")
        options = job.pipeline_options(header=header, tool_polarity=tool_polarity,
                                       features_marked=_features_marked(input_path, tool_polarity))
        proc = Processor(pmap, prof, options, file=name)
        guard, cleaner = _write_processed(proc, out_file, input_path, name, prof, pmap, job, tool_polarity)
        summary = proc.summary
        if not job.allow_unmagnetised:
            _check_map_reached(pmap, summary, input_path, name, prof)
        if guard is not None:
            summary.thermal_guard = _guard_record(guard)
            if not guard.ok_after:
                warnings.append("thermal guard: the coil still exceeds its limits after the guard: "
                                + "; ".join(guard.messages))
        if cleaner is not None:
            warnings += cleaner.report.warnings + [cleaner.report.summary()]
        summary.warnings[:0] = warnings
        if report_file is not None:
            data = {"gcodemag": __version__, "input": input, "output": output,
                    "pole_map": str(pmap.source), "profile": prof.name, **summary.to_dict()}
            if cleaner is not None:
                data["tool_cleanup"] = cleaner.report.to_dict()
            report_file.write([json_text(data)])
    return summary


def _output_of(input: str, output: str | None, in_place: bool) -> tuple[str, bool]:
    """(where to write, whether that is editing the input in place), from the job's options."""
    if in_place:
        if input == "-":
            raise InputError("--in-place needs a file, not stdin")
        if output is not None and not same_file(input, output):
            raise InputError("give either an output file or in-place editing, not both")
        output = input
    elif output is None:
        output = "-" if input == "-" else default_output_path(input)
    elif output != "-" and input != "-" and same_file(input, output):
        output = input  # writing over the input is in-place editing; still atomic
        in_place = True
    if in_place and not os.path.isfile(input):
        raise InputError("in-place editing needs a regular file (this is a pipe or a device)",
                         file=input)
    return output, in_place


def _placed_offset(input_path: str, pmap: PoleMap, prof: Profile, name: str, reprocess: bool,
                   tool_polarity) -> tuple[tuple[float, float, float], list[str]]:
    """The offset of a part-frame map, rounded as the header writes it (so readers place it
    identically), and the warnings of finding it."""
    from .toolchange.cleaner import ToolChangeCleaner
    with open_gcode_lines(input_path) as lines:
        if reprocess:
            lines = _slicer_lines(lines)
        if tool_polarity is not None:  # the part's place without what the cleaner removes
            lines = ToolChangeCleaner(file=name, firmware=prof.firmware).run(lines)
        offset, warnings = part_offset(lines, pmap, file=name, firmware=prof.firmware)
    return round_offset(offset), warnings


def _write_processed(proc, out_file, input_path: str, name: str, prof: Profile, pmap: PoleMap,
                     job: ProcessJob, tool_polarity):
    """Run the processor over the input into ``out_file`` (through the tool-change cleaner and the
    thermal guard when asked); returns (the guard's result or None, the cleaner or None)."""
    from .toolchange.cleaner import ToolChangeCleaner

    def cleaned(lines):
        if tool_polarity is None:
            return lines, None
        # one nozzle: drop what a second extruder would need
        cleaner = ToolChangeCleaner(file=name, tools={t for t, _ in tool_polarity},
                                    firmware=prof.firmware)
        return cleaner.run(lines), cleaner

    def reopen():  # the same lines again (the input is a regular file or its spool)
        with open_gcode_lines(input_path) as again:
            yield from cleaned(again)[0]

    # a small file: a second process would cost more than it saves
    small = job.jobs is None and os.path.getsize(input_path) < AUTO_JOBS_MIN_BYTES
    again = None if small else reopen
    guard = None
    with open_gcode_lines(input_path) as lines:
        lines, cleaner = cleaned(lines)
        if job.thermal_guard:
            # The guard simulates the whole processed file, then inserts cool-down dwells (or
            # lowers the duty): the file is held in memory for that, and written once at the end.
            from .sim.guard import apply_thermal_guard
            processed = "".join(proc.run(lines, reopen=again)).splitlines(keepends=True)
            guarded, guard = apply_thermal_guard(processed, prof, pmap)
            out_file.write(guarded)
        else:
            out_file.write(proc.run(lines, reopen=again))
    return guard, cleaner


def _guard_record(guard) -> dict:
    """The thermal guard's result as the summary (and --report) records it."""
    return {"changed": guard.changed, "dwells": [list(d) for d in guard.dwells],
            "time_added_s": guard.time_added_s, "duty_scale_r": guard.duty_scale_r,
            "peak_before_c": guard.peak_before_c, "peak_after_c": guard.peak_after_c,
            "ok_after": guard.ok_after, "messages": list(guard.messages)}


def profile_ref(prof: Profile) -> str:
    """How the header names a profile so that ``check`` can load it again: a shipped profile by
    its name, a user profile by its file's absolute path."""
    src = Path(prof.source)
    shipped = src.stem == prof.name and any(src.resolve().parent == d.resolve()
                                             for d in profile_dirs())
    return prof.name if shipped else str(src.resolve())


def _slicer_lines(lines):
    """A processed file's lines as the slicer wrote them (--reprocess places the map on those)."""
    chunk: list[str] = []
    for raw in lines:
        chunk.append(raw)
        if len(chunk) >= 16384:
            yield from restore_lines(chunk)[0]
            chunk = []
    yield from restore_lines(chunk)[0]
def _file_warnings(input: str, in_place: bool, *staged) -> list[str]:
    out = [f"{stale}: a temporary file left by an earlier run that was killed; remove it unless "
           "another gcodemag is writing it now"
           for s in staged if s is not None for stale in s.stale]
    if in_place and staged[0].links > 1:
        out.append(f"{input} had {staged[0].links} hard links: the processed file replaces it under "
                   "this name only, the other names keep the slicer's file")
    return out


def _check_map_reached(pmap: PoleMap, summary: ProcessSummary, path: str, name: str,
                       prof: Profile) -> None:
    """Refuse a map whose regions receive none of the part's extrusion (nothing magnetised)."""
    if not pmap.regions or summary.extrusion_moves == 0:
        return
    if any(d.moves and d.region is not None for d in summary.domains):
        return
    if summary.length_mm["N"] or summary.length_mm["S"]:
        return  # the map's default (or painted tools) magnetises the part: the warnings say the rest
    part = _extrusion_bounds(path, name, prof)
    if part is None:
        return
    boxes = [r.shape.bounds() for r in pmap.regions]
    bounded = [b for b in boxes if b is not None]
    if bounded:
        lo = np.min([b[0] for b in bounded], axis=0)
        hi = np.max([b[1] for b in bounded], axis=0)
        where = "span " + _box_text(lo, hi)
    else:
        lo = hi = None
        where = "are unbounded"
    hint = ""
    if lo is not None:
        overlaps_xy = bool(np.all(lo[:2] <= part[1][:2]) and np.all(hi[:2] >= part[0][:2]))
        if pmap.frame == "bed" and not overlaps_xy:
            hint = '; did you mean frame = "part" (the map in the model\'s own coordinates)?'
        elif pmap.frame == "part":
            off = np.asarray(pmap.offset_mm, dtype=float)
            lo0, hi0 = lo - off, hi - off
            if np.all(lo0[:2] <= part[1][:2]) and np.all(hi0[:2] >= part[0][:2]):
                hint = '; did you mean frame = "bed" (the regions as given lie on the part)?'
            elif lo[2] > part[1][2] or hi[2] < part[0][2]:
                hint = "; the regions' z range misses the part (z = 0 is the bed)"
    raise InputError(
        f"no extrusion falls in any region of the map, so nothing would be magnetised: its "
        f"regions ({pmap.frame} frame) {where} on the bed, the part's extrusion "
        f"{_box_text(*part)}{hint} (--allow-unmagnetised writes it anyway)", file=str(pmap.source))


def _box_text(lo, hi) -> str:
    return " ".join(f"{a} {lo[k]:.2f}..{hi[k]:.2f}" for k, a in enumerate("XYZ")) + " mm"


def _extrusion_bounds(path: str, name: str, prof: Profile):
    """(min (3,), max (3,)) of the file's extrusion moves, or None without any."""
    from .gcode.moves import Kind
    from .gcode.reader import GcodeReader
    reader = GcodeReader(file=name, firmware=prof.firmware)
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    chunk: list[str] = []

    def take(ch):
        nonlocal lo, hi
        m = reader.read_chunk(ch).moves
        m = m[m["kind"] == Kind.EXTRUDE]
        if len(m):
            pts = np.concatenate([np.stack([m["x0"], m["y0"], m["z0"]], axis=1),
                                  np.stack([m["x1"], m["y1"], m["z1"]], axis=1)])
            lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))

    with open_gcode_lines(path) as lines:
        for raw in lines:
            chunk.append(raw)
            if len(chunk) >= 16384:
                take(chunk)
                chunk = []
        take(chunk)
    return (lo, hi) if np.all(np.isfinite(lo)) else None


def _features_marked(path: str, tool_polarity) -> bool | None:
    """Painted poles need to know up front whether the file marks its features (one look, which
    stops at the first feature comment)."""
    if tool_polarity is None:
        return None
    with open_gcode_lines(path) as lines:
        return marks_features(lines)


def process_iter(input: str, pole_map: str | os.PathLike | PoleMap, *,
                 profile: str | Profile | None = None, **options) -> Iterator[str]:
    """The ``process`` pipeline as a generator of output lines (for streaming on the fly).

    Same options as :func:`process`; nothing is written. A frame = "part" map reads the file once
    more first, to place the map.
    """
    from .toolchange.cleaner import ToolChangeCleaner
    from .toolchange.painting import parse_tool_poles
    prof = resolve_profile(profile)
    pmap = resolve_map(pole_map)
    name = "<stdin>" if input == "-" else input
    offset = None
    if pmap.frame == "part":
        with open_gcode_lines(input) as lines:
            if options.get("reprocess"):
                lines = _slicer_lines(lines)
            offset, _ = part_offset(lines, pmap, file=name, firmware=prof.firmware)
        offset = round_offset(offset)
        pmap = pmap.translated(offset)
    tools = options.pop("poles_from_tools", None)
    tool_polarity = parse_tool_poles(tools) if tools else None
    header = header_text(__version__, map_name(pmap), profile_ref(prof), offset_mm=offset)
    marked = _features_marked(input, tool_polarity) if input != "-" else None
    proc = Processor(pmap, prof, ProcessOptions(header=header, tool_polarity=tool_polarity,
                                                features_marked=marked, **options), file=name)
    with open_gcode_lines(input) as lines:
        if tool_polarity is not None:
            lines = ToolChangeCleaner(file=name, tools={t for t, _ in tool_polarity},
                                      firmware=prof.firmware).run(lines)
        for text in proc.run(lines):
            yield from text.splitlines(keepends=True)


def time_remaining(path: str, profile: str | Profile | None = None):
    """``f(line_index) -> seconds left`` after 0-based line ``line_index`` of ``path``, from the
    simulator's timeline (for a streamer's ETA)."""
    from .sim import simulate
    prof = resolve_profile(profile)
    with open_gcode_lines(path) as lines:
        res = simulate(lines, prof, file=path)
    total = res.total_time_s

    def left(line_index: int) -> float:
        return max(total - res.time_at_line(line_index + 2), 0.0)  # line index + 1 is done
    return left
