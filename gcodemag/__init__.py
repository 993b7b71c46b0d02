"""gcodemag: program the magnetisation of 3D-printed magnetic soft robots from slicer G-code.

The library is the product; the ``gcodemag`` command is a thin wrapper over it with the same names:

>>> import gcodemag
>>> summary = gcodemag.process("part.gcode", pole_map="bar-snns.toml", output="part.mag.gcode")  # doctest: +SKIP

See the README for the pole-map and profile references.
"""

__version__ = "0.1.0"

from .errors import (CheckError, GcodemagError, InputError, MapError, ParseError, ProfileError,  # noqa: E402
                     StreamError)
from .polemap import PoleMap, load_pole_map, parse_pole_map  # noqa: E402
from .profiles import Profile, list_profiles, load_profile  # noqa: E402
from .process import ProcessOptions, ProcessSummary, process_lines  # noqa: E402
from .api import process  # noqa: E402

__all__ = [
    "__version__", "process", "process_lines", "ProcessOptions", "ProcessSummary",
    "load_pole_map", "parse_pole_map", "PoleMap", "load_profile", "list_profiles", "Profile",
    "GcodemagError", "InputError", "ParseError", "MapError", "ProfileError", "CheckError", "StreamError",
]
