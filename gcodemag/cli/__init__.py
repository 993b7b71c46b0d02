"""The ``gcodemag`` command: thin click wrappers over the Python API (same names and options).

This is the only module that prints, reads the terminal or exits. Exit codes: 0 success, 1 a check
failed (``check``), 2 bad input (a clear message, never a traceback), 130 interrupted (Ctrl-C).
SIGTERM is handled as Ctrl-C is (temporary files removed, nothing written), then the process ends
by SIGTERM as the sender expects. The console script is :mod:`gcodemag._entry`, which also turns a
Ctrl-C during the imports into one line and exit 130.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

import click

from .. import __version__
from ..errors import GcodemagError
from ..io import display_name, remove_spools

EXIT_OK, EXIT_FAIL, EXIT_INPUT = 0, 1, 2
_MAIN_PID = os.getpid()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that every cleanup runs as for Ctrl-C."""


def _on_sigterm(signum, frame) -> None:
    if os.getpid() != _MAIN_PID:  # a forked worker: just end (its parent cleans up)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    raise Terminated()


def _fail(exc: GcodemagError) -> None:
    if exc.file is not None:
        exc.file = display_name(exc.file)  # a spooled input under the name the user gave
    click.echo(f"gcodemag: error: {exc}", err=True)
    sys.exit(exc.exit_code)


class _Group(click.Group):
    """Turns every GcodemagError into a message and exit code 2 (no tracebacks for users)."""

    def invoke(self, ctx):
        previous = None
        if threading.current_thread() is threading.main_thread():  # signals go to the main thread
            previous = signal.signal(signal.SIGTERM, _on_sigterm)
        try:
            return super().invoke(ctx)
        except GcodemagError as exc:
            _fail(exc)
        except Terminated:
            remove_spools()
            click.echo("gcodemag: terminated (SIGTERM); nothing was written", err=True)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            sys.exit(128 + signal.SIGTERM)  # not reached unless SIGTERM is blocked
        except KeyboardInterrupt:
            click.echo("gcodemag: interrupted", err=True)
            sys.exit(130)
        except BrokenPipeError:
            sys.exit(0)
        except OSError as exc:  # a file error no layer below turned into a message
            where = f"{display_name(exc.filename)}: " if exc.filename else ""
            click.echo(f"gcodemag: error: {where}{exc.strerror or exc}", err=True)
            sys.exit(EXIT_INPUT)
        finally:
            remove_spools()
            if previous is not None:  # called from Python (a test, a notebook): leave it as it was
                signal.signal(signal.SIGTERM, previous)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="gcodemag")
def main() -> None:
    """Program the magnetisation of 3D-printed magnetic soft robots from slicer G-code."""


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


@main.command()
@click.argument("input", metavar="INPUT")
@click.option("--pole-map", "pole_map", default=None, metavar="MAP", help="Pole map (TOML).")
@click.option("--poles-from-tools", default=None, metavar="T0=N,T1=S",
              help="Painted poles: each tool's extrusions get this polarity.")
@click.option("--profile", default=None, metavar="NAME|PATH", help="Printer profile [sandraw-s180].")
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
def process(input, pole_map, poles_from_tools, profile, output, in_place, report,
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


@main.command()
@click.argument("name", required=False)
def profiles(name):
    """List the shipped profiles, or show one (NAME or a path) with every value resolved."""
    from ..profiles import list_profiles, load_profile
    if name:
        click.echo(load_profile(name).describe())
        return
    for n in list_profiles():
        p = load_profile(n)
        click.echo(f"{n:16s} sync={p.sync:9s} {p['profile']['description']}")


def _register() -> None:
    # Each feature package defines its own thin click wrappers; they are all registered here.
    from ..preview.commands import add_commands as preview_commands
    from ..sim.commands import add_commands as sim_commands
    from .stream import add_commands as stream_commands
    sim_commands(main)
    preview_commands(main)
    from ..frame import describe_placement
    stream_commands(main, process_input=_stream_process, estimate_time=_stream_eta,
                    describe_placement=describe_placement)


def _stream_process(input, pole_map, profile):
    from ..api import process_iter, resolve_map, resolve_profile
    from ..io import check_input
    # Bad paths fail here, before the port is opened (the lines are made as they are sent).
    check_input(input, "G-code file")
    return process_iter(input, resolve_map(pole_map), profile=resolve_profile(profile))


def _stream_eta(input, profile):
    from ..api import time_remaining
    return time_remaining(input, profile)


_register()
