"""gcodemag: program the magnetisation of 3D-printed magnetic soft robots from slicer G-code.

The library is the product; the ``gcodemag`` command is a thin wrapper over it with the same names:

>>> import gcodemag
>>> summary = gcodemag.process("part.gcode", pole_map="bar-snns.toml", output="part.mag.gcode")  # doctest: +SKIP

See the README for the pole-map and profile references.

The package root is lazy (PEP 562): ``import gcodemag`` loads nothing but the error classes, and a
name below is imported on first use, so ``import gcodemag.stream.protocol`` (pure standard library)
does not pay for numpy, the pole map and the processor.
"""

from __future__ import annotations

import importlib
import sys
import types

__version__ = "0.1.0"

from .errors import (CheckError, GcodemagError, InputError, MapError, ParseError,  # noqa: E402
                     ProfileError, StreamError)

#: Public name -> module that defines it (imported on first access).
_LAZY = {
    "process": "api", "process_iter": "api",
    "process_lines": "process", "ProcessOptions": "process_options", "ProcessJob": "process_options", "ProcessSummary": "process_summary",
    "load_pole_map": "polemap", "parse_pole_map": "polemap", "PoleMap": "polemap",
    "load_profile": "profiles", "list_profiles": "profiles", "Profile": "profiles",
    "check": "sim", "simulate": "sim", "CheckReport": "sim",
    "preview": "preview",
    "info": "info", "FileInfo": "info", "new_map": "newmap",
    "field": "field",
}

__all__ = ["__version__", *_LAZY,
           "GcodemagError", "InputError", "ParseError", "MapError", "ProfileError", "CheckError",
           "StreamError"]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'gcodemag' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


class _Root(types.ModuleType):
    """``gcodemag.process`` (and ``gcodemag.preview``, ``gcodemag.info``) name both a function of the API and the
    submodule that holds its machinery. The import system binds a submodule onto its package when
    it is first imported; here that binding is skipped for those names, so the attribute stays the
    function (the submodule is still ``sys.modules["gcodemag.process"]``, which every
    ``from gcodemag.process import ...`` uses)."""

    def __setattr__(self, name, value):
        if name in _LAZY and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Root
