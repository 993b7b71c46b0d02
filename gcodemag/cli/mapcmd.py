"""``gcodemag map new``: write a commented, valid pole map fitted to a file or an extent."""

from __future__ import annotations

import shlex
import sys

import click

from .options import profile_option

__all__ = ["map_group"]


@click.group("map")
def map_group():
    """Pole maps: make one for your part."""


def _extent(ctx, param, value):
    if value is None:
        return None
    try:
        nums = [float(v) for v in value.replace(",", " ").split()]
    except ValueError:
        raise click.BadParameter(f"{value!r}: give numbers, e.g. 20,5,2 or 0,0,0,20,5,2") from None
    if len(nums) not in (3, 6):
        raise click.BadParameter(f"{value!r}: 3 numbers (a size) or 6 (two corners)")
    return nums


@map_group.command("new")
@click.argument("file", metavar="[FILE]", required=False)
@click.option("--extent", "extent_mm", callback=_extent, default=None, metavar="X,Y,Z|X0,Y0,Z0,X1,Y1,Z1",
              help="Instead of FILE: the part's size in mm, or its two corners.")
@click.option("--stripes", nargs=2, default=None, metavar="AXIS PATTERN",
              help="Equal stripes along x, y or z, e.g. --stripes z SNNS (N, S, - for off).")
@click.option("--halves", nargs=3, default=None, metavar="AXIS BELOW ABOVE",
              help="Two halves split across AXIS at its middle, each with its own stripes, "
                   "e.g. --halves z SNNS NSSN (the capsule).")
@click.option("--stripe-axis", type=click.Choice(["x", "y", "z"]), default=None,
              help="With --halves: the stripes' axis [the split's].")
@click.option("--polarity", default=None, metavar="N|S|off", help="One polarity for the whole part.")
@click.option("--shape", type=click.Choice(["box", "cylinder", "shell"]), default="box", show_default=True,
              help="What covers the part: a box, an upright cylinder, or a cylinder shell (bore off).")
@click.option("--inner-radius", "inner_radius_mm", type=click.FloatRange(min=0, min_open=True), default=None,
              metavar="MM", help="The shell's bore radius [measured from FILE].")
@click.option("--frame", type=click.Choice(["part", "bed"]), default="part", show_default=True,
              help="part: the map moves with the part; bed: machine coordinates.")
@click.option("--grow", "grow_mm", type=click.FloatRange(min=0), default=0.2, show_default=True,
              metavar="MM", help="How far the shape reaches past the outer beads' centre-lines (X, Y).")
@profile_option
@click.option("-o", "--output", default=None, metavar="MAP.toml", help="Write here [stdout].")
@click.option("--force", is_flag=True, help="Replace an existing MAP.toml.")
def new_command(file, extent_mm, stripes, halves, stripe_axis, polarity, shape, inner_radius_mm, frame,
            grow_mm, profile, output, force):
    """Write a pole map for FILE's object (or for --extent), ready to edit.

    \b
    The paper's designs:
      gcodemag map new bar.gcode --stripes x SNNS -o bar.toml
      gcodemag map new capsule.gcode --shape shell --halves z SNNS NSSN -o capsule.toml
      gcodemag map new capsule.gcode --shape shell --stripes z NSSNNSSN -o capsule8.toml
    """
    from ..files.inputs import check_input
    from ..newmap import new_map
    if file is not None:
        check_input(file, "G-code file")
    command = "gcodemag map new " + " ".join(shlex.quote(a) for a in sys.argv[3:]) if sys.argv[1:3] == [
        "map", "new"] else None
    text = new_map(file, extent_mm=extent_mm, stripes=tuple(stripes) if stripes else None,
                   halves=tuple(halves) if halves else None, stripe_axis=stripe_axis, polarity=polarity,
                   shape=shape, frame=frame, inner_radius_mm=inner_radius_mm, grow_mm=grow_mm,
                   output=output, force=force, profile=profile, command=command)
    if output is None or output == "-":
        click.echo(text, nl=False)
    else:
        click.echo(f"wrote {output}; see it with: gcodemag preview {file or 'FILE'} --pole-map {output}",
                   err=True)
