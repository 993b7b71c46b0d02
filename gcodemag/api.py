"""The documented Python API over files. The CLI is a thin wrapper over these functions."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Iterator

from . import __version__
from .errors import InputError
from .gcode.header import header_text
from .gcode.reader import marks_features
from .io import atomic_write, open_gcode_lines, write_json
from .polemap import PoleMap, resolve_map
from .process import ProcessOptions, ProcessSummary, Processor, part_offset
from .profiles import Profile, resolve_profile

__all__ = ["process", "process_iter", "time_remaining", "default_output_path", "resolve_map",
           "resolve_profile", "write_json"]


#: With jobs=None, files smaller than this are processed in one process.
AUTO_JOBS_MIN_BYTES = 2_000_000


def default_output_path(input_path: str) -> str:
    p = Path(input_path)
    return str(p.with_name(p.stem + ".mag" + (p.suffix or ".gcode")))


def process(input: str, pole_map: str | os.PathLike | PoleMap | None = None, *,
            profile: str | Profile | None = None, output: str | None = None, in_place: bool = False,
            report: str | None = None, coil_off_on_travel_mm: float | None = None,
            annotate_moves: bool = False, reprocess: bool = False,
            poles_from_tools: str | None = None, thermal_guard: bool = False,
            jobs: int | None = None) -> ProcessSummary:
    """Magnetise a slicer G-code file: give every extrusion its polarity, insert the coil commands.

    Parameters
    ----------
    input : str
        G-code file from the slicer, or ``"-"`` for stdin.
    pole_map : path or PoleMap
        The pole map (TOML, see the README).
    profile : str or Profile, optional
        Shipped profile name, path to a profile file, or a loaded profile. Default ``sandraw-s180``.
    output : str, optional
        Where to write (``"-"`` for stdout). Default: ``<input stem>.mag.gcode`` beside the input.
    in_place : bool
        Replace the input (what slicer post-processing expects). Atomic: on any error the input is
        left untouched.
    report : str, optional
        Write the summary as JSON here.
    coil_off_on_travel_mm, annotate_moves, reprocess
        See :class:`gcodemag.ProcessOptions`.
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

    Returns
    -------
    ProcessSummary
    """
    from .tools import ToolChangeCleaner, parse_tool_poles
    prof = resolve_profile(profile)
    tool_polarity = parse_tool_poles(poles_from_tools) if poles_from_tools is not None else None
    if pole_map is None and tool_polarity is None:
        raise InputError("give a pole map (--pole-map) or painted poles (--poles-from-tools)")
    pmap = resolve_map(pole_map) if pole_map is not None else PoleMap([], source="<tools>")
    if in_place:
        if input == "-":
            raise InputError("--in-place needs a file, not stdin")
        if output is not None:
            raise InputError("give either an output file or in-place editing, not both")
        output = input
    elif output is None:
        output = "-" if input == "-" else default_output_path(input)
    elif output != "-" and input != "-" and _same_file(input, output):
        output = input  # writing over the input is in-place editing; still atomic
    spool = None
    cleaner = None
    try:
        if input == "-" and (pmap.frame == "part" or tool_polarity is not None):
            # The part frame and painted poles read the file twice: keep stdin in a temporary file.
            spool = tempfile.NamedTemporaryFile("w", delete=False, suffix=".gcode", encoding="utf-8",
                                                errors="surrogateescape", newline="")
            with open_gcode_lines("-") as lines:
                shutil.copyfileobj(lines, spool)
            spool.close()
            input_path = spool.name
        else:
            input_path = input
        warnings: list[str] = []
        name = "<stdin>" if input == "-" else input
        if pmap.frame == "part" and pole_map is not None:
            with open_gcode_lines(input_path) as lines:
                if tool_polarity is not None:  # the part's place without what the cleaner removes
                    lines = ToolChangeCleaner(file=name, firmware=prof.firmware).run(lines)
                offset, warnings = part_offset(lines, pmap, file=name, firmware=prof.firmware)
            pmap = pmap.translated(offset)
        header = header_text(__version__, Path(str(pmap.source)).name, prof.name,
                             note="coil lines end in '; gcodemag'; run with --reprocess to redo")
        options = ProcessOptions(coil_off_on_travel_mm=coil_off_on_travel_mm,
                                 annotate_moves=annotate_moves, reprocess=reprocess, header=header,
                                 tool_polarity=tool_polarity, jobs=jobs,
                                 features_marked=_features_marked(input_path, tool_polarity))
        proc = Processor(pmap, prof, options, file=name)
        guard = None

        def cleaned(lines):
            if tool_polarity is None:
                return lines, None
            # one nozzle: drop what a second extruder would need
            cleaner = ToolChangeCleaner(file=name, tools={t for t, _ in tool_polarity},
                                        firmware=prof.firmware)
            return cleaner.run(lines), cleaner

        def reopen():  # the same lines again, for a second pipeline process
            with open_gcode_lines(input_path) as again:
                yield from cleaned(again)[0]

        if input_path == "-":
            reopen = None  # stdin can be read once only
        elif jobs is None and os.path.getsize(input_path) < AUTO_JOBS_MIN_BYTES:
            reopen = None  # a small file: a second process would cost more than it saves
        with open_gcode_lines(input_path) as lines:
            lines, cleaner = cleaned(lines)
            if thermal_guard:
                # The guard simulates the whole processed file, then inserts cool-down dwells (or
                # lowers the duty): the file is held in memory for that, and written once at the end.
                from .sim.guard import apply_thermal_guard
                processed = "".join(proc.run(lines, reopen=reopen)).splitlines(keepends=True)
                guarded, guard = apply_thermal_guard(processed, prof, pmap)
                atomic_write(output, guarded)
            else:
                atomic_write(output, proc.run(lines, reopen=reopen))
        summary = proc.summary
        if guard is not None:
            summary.thermal_guard = {
                "changed": guard.changed, "dwells": [list(d) for d in guard.dwells],
                "time_added_s": guard.time_added_s, "duty_scale_r": guard.duty_scale_r,
                "peak_before_c": guard.peak_before_c, "peak_after_c": guard.peak_after_c,
                "ok_after": guard.ok_after, "messages": list(guard.messages)}
            if not guard.ok_after:
                warnings.append("thermal guard: the coil still exceeds its limits after the guard: "
                                + "; ".join(guard.messages))
        if cleaner is not None:
            warnings += cleaner.report.warnings + [cleaner.report.summary()]
        summary.warnings[:0] = warnings
    finally:
        if spool is not None:
            os.unlink(spool.name)
    if report:
        data = {"gcodemag": __version__, "input": input, "output": output,
                "pole_map": str(pmap.source), "profile": prof.name, **summary.to_dict()}
        if cleaner is not None:
            data["tool_cleanup"] = cleaner.report.to_dict()
        write_json(report, data)
    return summary


def _features_marked(path: str, tool_polarity) -> bool | None:
    """Painted poles need to know up front whether the file marks its features (one look, which
    stops at the first feature comment)."""
    if tool_polarity is None:
        return None
    with open_gcode_lines(path) as lines:
        return marks_features(lines)


def _same_file(a: str, b: str) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def process_iter(input: str, pole_map: str | os.PathLike | PoleMap, *,
                 profile: str | Profile | None = None, **options) -> Iterator[str]:
    """The ``process`` pipeline as a generator of output lines (for streaming on the fly).

    Same options as :func:`process`; nothing is written. A frame = "part" map reads the file once
    more first, to place the map.
    """
    from .tools import ToolChangeCleaner, parse_tool_poles
    prof = resolve_profile(profile)
    pmap = resolve_map(pole_map)
    name = "<stdin>" if input == "-" else input
    if pmap.frame == "part":
        with open_gcode_lines(input) as lines:
            offset, _ = part_offset(lines, pmap, file=name, firmware=prof.firmware)
        pmap = pmap.translated(offset)
    tools = options.pop("poles_from_tools", None)
    tool_polarity = parse_tool_poles(tools) if tools else None
    header = header_text(__version__, Path(str(pmap.source)).name, prof.name)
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
