"""``gcodemag info``: what a slicer file holds, before a pole map is written for it."""

from __future__ import annotations

import click

from .options import profile_option

__all__ = ["info_command"]


@click.command("info")
@click.argument("file", metavar="FILE")
@profile_option
@click.option("--json", "as_json", is_flag=True, help="Print the findings as JSON.")
@click.option("--no-time", is_flag=True, help="Skip the time estimate (a second pass over the file).")
def info_command(file, profile, as_json, no_time):
    """Describe FILE: slicer, modes, the object's box, layers, extrusion per feature, where a
    part-frame map goes, and the estimated time (the profile gives the firmware's E-mode rule and
    the timing)."""
    from ..info import info
    from ..files.inputs import check_input
    from ..files.outputs import json_text
    check_input(file, "G-code file")
    fi = info(file, profile, estimate=not no_time)
    if as_json:
        click.echo(json_text(fi.to_dict()), nl=False)
        for w in fi.warnings:
            click.echo(f"warning: {w}", err=True)
    else:
        click.echo(fi.text())
