"""``gcodemag process``: a thin wrapper over :func:`gcodemag.api.process`, and its summary lines."""

from __future__ import annotations

import click

from .options import pole_map_option, profile_option

__all__ = ["process_command"]


@click.command("process")
@click.argument("input", metavar="INPUT")
@pole_map_option
@click.option("--poles-from-tools", default=None, metavar="T0=N,T1=S",
              help="Painted poles: each tool's extrusions get this polarity.")
@profile_option
@click.option("-o", "--output", default=None, metavar="OUT",
              help="Output file ('-' for stdout) [INPUT stem + .mag.gcode].")
@click.option("--in-place", is_flag=True, help="Edit INPUT in place (slicer post-processing).")
@click.option("--report", default=None, metavar="REPORT.json", help="Write the summary as JSON.")
@click.option("--coil-off-on-travel", "coil_off_on_travel_mm", type=click.FloatRange(min=0),
              default=None, metavar="MM", help="Switch the coil off for travel longer than MM.")
@click.option("--annotate-moves", is_flag=True, help="Append '; pole=N|S|off' to every extrusion.")
@click.option("--reprocess", is_flag=True, help="Strip an earlier run's coil lines and redo.")
@click.option("--keep-coil-commands", is_flag=True,
              help="Keep coil commands found in INPUT (followed and reported; the coil is still off "
                   "at the end). Default: refuse them.")
@click.option("--thermal-guard", is_flag=True,
              help="Insert coil cool-down dwells (or lower the duty) where the coil would overheat.")
@click.option("--jobs", type=click.IntRange(min=1), default=None, metavar="N",
              help="Processes: 1, or 2 to read and split in a worker while writing (same output) "
                   "[2 with a second CPU and a file over 2 MB].")
@click.option("--allow-unmagnetised", is_flag=True,
              help="Write the output even if no extrusion falls in any region of the map.")
def process_command(input, pole_map, poles_from_tools, profile, output, in_place, report,
            coil_off_on_travel_mm, annotate_moves, reprocess, keep_coil_commands, thermal_guard, jobs,
            allow_unmagnetised):
    """Give every extrusion of INPUT its polarity and insert the coil commands.

    As a PrusaSlicer/OrcaSlicer post-processing script the slicer appends the G-code path:
    gcodemag process --pole-map /path/map.toml --in-place
    """
    from ..api import default_output_path, process as run
    if in_place and output:
        raise click.UsageError("give -o/--output or --in-place, not both")
    summary = run(input, pole_map, profile=profile, output=output, in_place=in_place, report=report,
                  coil_off_on_travel_mm=coil_off_on_travel_mm, annotate_moves=annotate_moves,
                  reprocess=reprocess, poles_from_tools=poles_from_tools,
                  thermal_guard=thermal_guard, jobs=jobs, keep_coil_commands=keep_coil_commands,
                  allow_unmagnetised=allow_unmagnetised)
    shown = input if in_place else (output or ("-" if input == "-" else default_output_path(input)))
    _echo_summary(summary, shown)


def _echo_summary(s, output: str) -> None:
    err = output == "-"  # keep stdout clean when the G-code goes there
    mm = s.length_mm
    click.echo(f"wrote {output}" if output != "-" else "wrote <stdout>", err=err)
    if s.frame == "part":
        ox, oy, oz = s.frame_offset_mm
        click.echo(f"frame part: map offset X{ox:+.6f} Y{oy:+.6f} Z{oz:+.6f} mm (computed from the "
                   "part's extrusions)", err=err)
    click.echo(f"extrusion moves {s.extrusion_moves}, split {s.split_moves} (+{s.pieces_added} "
               f"pieces), coil toggles {s.toggles}, pauses {s.pauses}"
               + (f", coil command lines kept from the input {s.input_coil_lines}"
                  if s.input_coil_lines else ""), err=err)
    click.echo(f"extruded length N {mm['N']:.1f} mm, S {mm['S']:.1f} mm, off {mm['off']:.1f} mm", err=err)
    if s.thermal_guard is not None:
        g = s.thermal_guard
        if g["changed"]:
            click.echo(f"thermal guard: {len(g['dwells'])} cool-down dwells, "
                       f"{g['time_added_s']:.1f} s added, duty x{g['duty_scale_r']:.3f}; coil peak "
                       f"{g['peak_before_c']:.1f} -> {g['peak_after_c']:.1f} C", err=err)
        else:
            click.echo(f"thermal guard: coil within its limits (peak {g['peak_before_c']:.1f} C), "
                       "nothing added", err=err)
    for w in s.warnings:
        click.echo(f"warning: {w}", err=True)
