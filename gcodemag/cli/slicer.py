"""``gcodemag slicer``: set a slicer up to run gcodemag after every export."""

from __future__ import annotations

import click

__all__ = ["slicer_group"]


@click.group("slicer")
def slicer_group():
    """Slicer set-up (Cura's post-processing script)."""


@slicer_group.command("install-cura")
@click.option("--folder", default=None, metavar="DIR",
              help="Cura's scripts folder [the newest found in Cura's settings folder].")
def install_cura_command(folder):
    """Install the "Magnetise with gcodemag" script into Cura's scripts folder.

    Then restart Cura: Extensions > Post Processing > Modify G-Code > Add a script >
    Magnetise with gcodemag, and set the pole map.
    """
    from ..slicers import install_cura
    path = install_cura(folder)
    click.echo(f"installed {path}")
    click.echo("restart Cura, then: Extensions > Post Processing > Modify G-Code > Add a script > "
               "Magnetise with gcodemag (set Pole map)")
