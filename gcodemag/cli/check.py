"""``gcodemag check`` and ``gcodemag coil fit``: thin wrappers over :func:`gcodemag.sim.check` and
:func:`gcodemag.sim.fit.fit_coil`.

Exit codes (:mod:`.exitcodes`): 0 every limit passes, 1 a limit fails (``check``), 2 bad input
(raised as :class:`~gcodemag.errors.GcodemagError` and turned into a message by the main group).
"""

from __future__ import annotations

import sys

import click

from . import exitcodes
from .options import pole_map_option, profile_option

__all__ = ["check_command", "coil_group"]


@click.command("check")
@click.argument("file", metavar="FILE")
@pole_map_option
@profile_option
@click.option("--json", "json_path", default=None, metavar="REPORT.json",
              help="Write everything (incl. per-layer and per-line-range times) as JSON.")
@click.option("--min-fidelity", type=click.FloatRange(0.0, 1.0), default=None, metavar="R",
              help="Least fraction of material (by E) with the right polarity [profile's].")
@click.option("--line-range", "every_lines", type=click.IntRange(min=1), default=1000, show_default=True,
              metavar="N", help="Lines per range in the JSON's line_ranges.")
@click.option("--explain", is_flag=True, help="Say what each figure of the summary means.")
def check_command(file, pole_map, profile, json_path, min_fidelity, every_lines, explain):
    """Simulate FILE on the printer: time, where the domains land, coil duty and temperature.

    The placement is judged against the --pole-map. Exit 0 when every limit of the profile passes,
    1 when one fails, 2 on bad input.
    """
    from ..files.inputs import check_input
    from ..files.outputs import Outputs, input_files, json_text
    from ..sim import check as run
    check_input(file, "G-code file")
    # the JSON is staged before the file is read (its folder proven writable, not an input)
    with Outputs(input_files(file, pole_map, profile)) as outs:
        staged = outs.add(json_path, "JSON report") if json_path else None
        report = run(file, pole_map, profile, min_fidelity=min_fidelity, line_range=every_lines)
        click.echo(report.text(explain=explain))
        if staged is not None:
            staged.write([json_text(report.to_dict(every_lines=every_lines))])
    if json_path:
        click.echo(f"wrote {json_path}")
    if not report.ok:
        sys.exit(exitcodes.CHECK_FAILED)


@click.group("coil")
def coil_group():
    """Coil tools."""


@coil_group.command("fit")
@click.argument("csv_path", metavar="HEATING.csv")
@profile_option
@click.option("--fan", type=click.Choice(["on", "off"]), default="on", show_default=True,
              help="Was the coil fan on during the measurement (which R_th the fit gives)?")
def coil_fit(csv_path, profile, fan):
    """Fit the coil's thermal resistance and heat capacity (and R20) to a measured curve.

    HEATING.csv has a header and columns time_s, temp_c and optionally current_a and voltage_v
    (or resistance_ohm); the --profile gives the figures the file lacks (current, R20, alpha).
    Prints the profile lines to paste.
    """
    from ..files.inputs import check_input
    from ..profiles import resolve_profile
    from ..sim.fit import fit_coil, read_heating_csv
    check_input(csv_path, "CSV file")
    data = read_heating_csv(csv_path)
    fit = fit_coil(data, resolve_profile(profile))
    click.echo(fit.text())
    click.echo()
    click.echo(fit.profile_lines(fan_on=fan == "on"))
