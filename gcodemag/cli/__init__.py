"""The ``gcodemag`` command: thin click wrappers over the Python API (same names and options).

This package is the only code that prints, reads the terminal or exits; the layers below raise
:mod:`gcodemag.errors` exceptions and return values. Their warnings come back as lists of
strings on what they return (``ProcessSummary.warnings``, ``CheckReport.warnings``,
``PreviewResult.notes``), which the commands print to stderr.

One module per command (:mod:`.process`, :mod:`.check` with ``coil fit``, :mod:`.preview`,
:mod:`.profiles`, and the stream commands), the options several commands share in
:mod:`.options`, the exit codes in :mod:`.exitcodes` (0 success, 1 a check failed, 2 bad input,
130 interrupted), and the error and SIGTERM handling in :mod:`.group`. The console script is
:mod:`gcodemag._entry`, which also turns a Ctrl-C during the imports into one line and exit 130.
"""

from __future__ import annotations

import click

from .. import __version__
from .check import check_command, coil_group
from .field import field_command
from .group import MainGroup
from .info import info_command
from .mapcmd import map_group
from .preview import preview_command
from .process import process_command
from .profiles import profiles_command
from .slicer import slicer_group

__all__ = ["main"]

#: Commands that read a G-code file long enough to want a progress bar on a terminal (stream has its
#: own display).
_WITH_PROGRESS = frozenset({"process", "check", "preview", "field", "info", "map"})


@click.group(cls=MainGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="gcodemag")
def main() -> None:
    """Program the magnetisation of 3D-printed magnetic soft robots from slicer G-code."""
    ctx = click.get_current_context()
    if ctx.invoked_subcommand in _WITH_PROGRESS:  # closed with the context, after the command
        from .progress import input_progress
        ctx.with_resource(input_progress(ctx.invoked_subcommand))


main.add_command(process_command)
main.add_command(profiles_command)
main.add_command(check_command)
main.add_command(coil_group)
main.add_command(preview_command)
main.add_command(field_command)
main.add_command(info_command)
main.add_command(map_group)
main.add_command(slicer_group)


def _register_stream() -> None:
    from ..frame import describe_placement
    from .stream import add_commands as stream_commands
    stream_commands(main, process_input=_stream_process, estimate_time=_stream_eta,
                    describe_placement=describe_placement)


def _stream_process(input, pole_map, profile):
    from ..api import process_iter, resolve_map, resolve_profile
    from ..files.inputs import check_input
    # Bad paths fail here, before the port is opened (the lines are made as they are sent).
    check_input(input, "G-code file")
    return process_iter(input, resolve_map(pole_map), profile=resolve_profile(profile))


def _stream_eta(input, profile):
    from ..api import time_remaining
    return time_remaining(input, profile)


_register_stream()
