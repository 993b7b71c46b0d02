"""``gcodemag preview``: a thin click wrapper over :func:`gcodemag.preview.preview`."""

from __future__ import annotations

import click

from .options import pole_map_option, profile_option

__all__ = ["preview_command"]


@click.command("preview")
@click.argument("file", metavar="FILE")
@pole_map_option
@profile_option
@click.option("-o", "--output", required=True, metavar="OUT.{png,svg,html,glb}",
              help="Picture to write; the extension picks the kind.")
@click.option("--layer", type=int, default=None, metavar="N",
              help="Layer number, from 1 at the bottom as in the slicer's layer slider; -1 is the "
                   "top [middle layer].")
@click.option("--z", "z_mm", type=float, default=None, metavar="Z", help="Layer nearest to Z (mm).")
@click.option("--layers", default=None, metavar="LIST",
              help="A grid of layers, numbered from 1 as in the slicer's layer slider: 1,5,10 or "
                   "1:20:5 (from 1 to 20, every 5th) or all or auto (up to 9 evenly spaced, and "
                   "each layer where the map's domains change).")
@click.option("--side-axis", type=click.Choice(["x", "y"]), default=None,
              help="PNG/SVG: draw the side view (section through the part's centre, moved off a "
                   "domain boundary if it lies on one) along this axis instead of the layer map; "
                   "HTML: the side view's axis [x].")
@click.option("--section", default=None, metavar="AXIS=MM",
              help="Where the side view cuts: y=100 (bed mm; the picture runs along X), x=12.5 "
                   "(along Y), part:y=2.5 (a part-frame map's coordinates). PNG/SVG: draws the "
                   "side view.")
@click.option("--palette", type=click.Choice(["default", "colorblind"]), default="default",
              help="Colours: red/blue/grey, or Okabe-Ito orange/blue/grey.")
@click.option("--travel", is_flag=True, help="Draw travel moves as thin dashed lines.")
def preview_command(file, pole_map, profile, output, layer, z_mm, layers, side_axis, section, palette,
                    travel):
    """Draw FILE's magnetisation: layer map, side view, 3D (GLB) or an HTML report.

    With --pole-map the map's domains are drawn and beads that disagree with it highlighted.
    """
    from ..files.inputs import check_input, readable_path
    from ..files.outputs import Outputs, input_files
    from ..preview import preview as run
    check_input(file, "G-code file")
    # refuse an output that names an input, or that cannot be written, before any work
    Outputs(input_files(file, pole_map, profile)).probe(output, "picture")
    # a FIFO or /dev/fd/N is read once into a spool: the preview reads the file more than once
    res = run(readable_path(file) if file != "-" else file, output, pole_map=pole_map, profile=profile,
              layer=layer, z_mm=z_mm, layers=layers, side_axis=side_axis, section=section,
              palette=palette, travel=travel)
    tp = res.toolpath
    what = {"layer-map": "layer map", "side-view": "side view", "glb": "3D toolpath",
            "html": "HTML report"}[res.view]
    click.echo(f"wrote {output} ({what}, {res.bytes / 1e6:.2f} MB)")
    if res.view == "layer-map":
        zs = ", ".join(f"{k} (Z {tp.layers_z_mm[k - 1]:.2f})" for k in res.layers)
        click.echo(f"{'layer' if len(res.layers) == 1 else 'layers'} {zs} of {len(tp.layers_z_mm)}")
    click.echo(f"polarity from {tp.source}")
    if tp.placement is not None:
        click.echo(f"frame part: map {tp.placement.text()}")
    if tp.fidelity_r is not None:
        click.echo(f"fidelity {tp.fidelity_r:.4f} of the extruded length has the map's polarity")
    for note in res.notes:
        click.echo(f"note: {note}", err=True)
