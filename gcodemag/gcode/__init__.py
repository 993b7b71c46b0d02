"""Reading and writing G-code: a stateless lexer, a modal reader, and writing helpers."""

from .lexer import Words, lex
from .reader import MOVE_DTYPE, Chunk, GcodeReader, Kind

__all__ = ["lex", "Words", "GcodeReader", "Chunk", "Kind", "MOVE_DTYPE"]
