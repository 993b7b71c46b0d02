"""``gcodemag profiles``: list the shipped printer profiles, or show one resolved."""

from __future__ import annotations

import click

__all__ = ["profiles_command"]


@click.command("profiles")
@click.argument("name", required=False)
def profiles_command(name):
    """List the shipped profiles, or show one (NAME or a path) with every value resolved."""
    from ..profiles import list_profiles, load_profile
    if name:
        click.echo(load_profile(name).describe())
        return
    for n in list_profiles():
        p = load_profile(n)
        click.echo(f"{n:16s} sync={p.sync:9s} {p['profile']['description']}")
