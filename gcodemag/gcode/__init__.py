"""Reading and writing G-code: a stateless lexer, a modal reader, and writing helpers.

Lazy like the package root: the lexer is plain Python, the reader needs numpy, and a module that
only lexes (the streamer's protocol) should not load numpy through this package.
"""

import importlib

_LAZY = {"lex": "lexer", "Words": "lexer",
         "GcodeReader": "reader", "Chunk": "reader", "Kind": "moves", "MOVE_DTYPE": "moves"}

__all__ = list(_LAZY)


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value
