"""Pictures of the magnetisation layout: layer maps (PNG/SVG), side views, 3D (GLB), HTML report.

>>> from gcodemag.preview import preview
>>> preview("bar.mag.gcode", "bar.png", pole_map="bar-snns.toml")  # doctest: +SKIP

Plotting libraries are imported inside the functions that use them, so ``import gcodemag.preview``
stays light.
"""

from .load import load_toolpath
from .pictures import FORMATS, PreviewResult, parse_layers, preview

__all__ = ["preview", "load_toolpath", "parse_layers", "PreviewResult", "FORMATS"]
