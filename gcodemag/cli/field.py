"""``gcodemag field``: a thin click wrapper over :func:`gcodemag.field` (same option names).

Exit codes: 0 done, 2 bad input (a :class:`~gcodemag.errors.GcodemagError`, turned into a message by
the main group).
"""

from __future__ import annotations

from pathlib import Path

import click

from .options import profile_option

__all__ = ["field_command"]


@click.command("field")
@click.argument("files", nargs=-1, required=True, metavar="FILE [FILE2 ...]")
@click.option("--pole-map", "pole_maps", multiple=True, metavar="MAP",
              help="Pole map for the per-domain moments; once for every file, or once per file in order.")
@profile_option
@click.option("--model", default="coil-axis", show_default=True, metavar="coil-axis|travel|axis=[x,y,z]",
              help="Magnetisation direction: the coil's axis (printer z), the bead's travel, or a fixed "
                   "axis in the part frame.")
@click.option("--tilt-deg", "tilt_deg", type=float, default=0.0, show_default=True, metavar="DEG",
              help="coil-axis: lean the magnetisation this far towards the direction of travel.")
@click.option("--frame", default=None, metavar="x,y,z",
              help="Part axes as signed printer axes, e.g. x,-z,y [x,y,z].")
@click.option("--m0-ka-m", "m0_ka_m", type=float, default=None, metavar="KA_M",
              help="The ink's M0 in kA/m [from the profile's [material]].")
@click.option("--line", "lines", multiple=True, metavar="X0,Y0,Z0:X1,Y1,Z1[:N]",
              help="A line of observers, mm from the part's centre (repeatable) [4-14 mm along x and z].")
@click.option("--plane", default=None, metavar="AXES[:SIDE[:N[:OFFSET]]]",
              help="The plane of observers (e.g. xz:50:25), or 'none' [xz through the centre].")
@click.option("--point", "points", multiple=True, metavar="X,Y,Z", help="An observer point (repeatable).")
@click.option("--skirt", is_flag=True, help="Count skirt, brim and purge lines as part of the part.")
@click.option("--actuation-t", "actuation_t", type=float, default=0.0308, show_default=True, metavar="T",
              help="Actuation field for m B and the natural frequencies, T.")
@click.option("--switch-mm", "switch_mm", type=float, default=None, metavar="MM",
              help="Exact cuboid fields within this distance of an element, dipoles beyond [6].")
@click.option("--min-net-r", "min_net_r", type=float, default=0.05, show_default=True, metavar="R",
              help="Say so when |sum m| / sum |m| is below this.")
@click.option("--json", "json_path", default=None, metavar="FIELD.json", help="Write everything as JSON.")
@click.option("-o", "--picture", default=None, metavar="OUT.{png,svg}",
              help="Field map, line profiles and moments (one picture per file: OUT-1.png, ... for several).")
@click.option("--palette", type=click.Choice(["default", "colorblind"]), default="default",
              help="Colours of N and S in the picture.")
def field_command(files, pole_maps, profile, model, tilt_deg, frame, m0_ka_m, lines, plane, points, skirt, actuation_t,
              switch_mm, min_net_r, json_path, picture, palette):
    """Predict the printed part's magnetic moment, mass, inertia and field from FILE's G-code.

    Two or more files are compared side by side (e.g. two patterns of one part). The profile gives
    the firmware's timing and the ink's [material].
    """
    from ..errors import InputError
    from ..field import compare_text, field
    from ..field.evaluate import SWITCH_MM
    from ..field.render import check_picture_path
    from ..files.inputs import check_input
    from ..files.outputs import Outputs, input_files, json_text
    if len(pole_maps) not in (0, 1, len(files)):
        raise InputError(f"give --pole-map once, or once per file ({len(files)}), not {len(pole_maps)} times")
    maps = list(pole_maps) * len(files) if len(pole_maps) == 1 else (list(pole_maps) or [None] * len(files))
    for f in files:
        check_input(f, "G-code file")
    pictures = _picture_names(picture, len(files))
    inputs: dict[str, list[str]] = {}
    for f, m in zip(files, maps):
        for label, paths in input_files(f, m, profile).items():
            inputs.setdefault(label, []).extend(paths)
    with Outputs(inputs) as outs:
        staged = outs.add(json_path, "JSON report") if json_path else None
        for p in pictures:
            check_picture_path(p)
            outs.probe(p, "picture")
        results = [field(f, m, profile, model=model, tilt_deg=tilt_deg, frame=frame, m0_ka_m=m0_ka_m,
                         lines=list(lines) or None, plane=plane, points=list(points), skirt=skirt,
                         actuation_t=actuation_t, switch_mm=SWITCH_MM if switch_mm is None else switch_mm,
                         min_net_r=min_net_r) for f, m in zip(files, maps)]
        for k, r in enumerate(results):
            if k:
                click.echo()
            click.echo(r.text())
        if len(results) > 1:
            click.echo()
            click.echo(compare_text(results))
        if staged is not None:
            data = results[0].to_dict() if len(results) == 1 else {"files": [r.to_dict() for r in results]}
            staged.write([json_text(data)])
    for r, p in zip(results, pictures):
        r.picture(p, palette=palette)
        click.echo(f"wrote {p}")
    if json_path:
        click.echo(f"wrote {json_path}")


def _picture_names(picture: str | None, n: int) -> list[str]:
    if picture is None:
        return []
    if n == 1:
        return [picture]
    p = Path(picture)
    return [str(p.with_name(f"{p.stem}-{k + 1}{p.suffix}")) for k in range(n)]
