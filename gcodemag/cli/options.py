"""Options shared by several commands: one declaration, one help text each.

What a command does with the option (judge the placement, draw the domains, process on the fly)
is said in that command's own help.
"""

from __future__ import annotations

import click

__all__ = ["profile_option", "pole_map_option"]

#: ``--profile NAME|PATH``: a shipped profile's name or a TOML file; None is the default profile.
profile_option = click.option("--profile", default=None, metavar="NAME|PATH",
                              help="Printer profile [sandraw-s180].")

#: ``--pole-map MAP`` (parameter ``pole_map``): the pole map's TOML file.
pole_map_option = click.option("--pole-map", "pole_map", default=None, metavar="MAP",
                               help="Pole map (TOML).")
