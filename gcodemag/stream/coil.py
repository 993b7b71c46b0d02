"""Which coil state a stream of commands leaves the printer in.

A profile gives each state ("N", "S", "off") a sequence of one or more G-code lines, e.g.
``{"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]}`` or
``{"N": ["M400", "M42 P5 S255", "M42 P4 S255"], ...}``. A state is entered when the last line of its
sequence is seen right after the others; lines are compared word by word, case-insensitively, without
comments. Both the streamer (what it sent) and the virtual printer (what it ran) use this.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence

from gcodemag.errors import StreamError
from gcodemag.stream.protocol import strip_comment

__all__ = ["COIL_STATES", "DEFAULT_COIL_COMMANDS", "normalize", "CoilTracker", "check_coil_commands"]

COIL_STATES = ("N", "S", "off")

#: The default Marlin-based profile: spindle direction drives the coil polarity.
DEFAULT_COIL_COMMANDS: Mapping[str, tuple[str, ...]] = {"N": ("M3 S255",), "S": ("M4 S255",), "off": ("M5",)}


def normalize(command: str) -> str:
    """Upper case, no comment, single spaces: the form coil commands are compared in."""
    return " ".join(strip_comment(command).upper().split())


def check_coil_commands(coil_commands: Mapping[str, Sequence[str]]) -> dict[str, tuple[str, ...]]:
    """Validate a profile's coil commands and return them normalised.

    Raises
    ------
    StreamError
        When a state is missing, unknown or has no command.
    """
    missing = [k for k in COIL_STATES if k not in coil_commands]
    unknown = [k for k in coil_commands if k not in COIL_STATES]
    if missing or unknown:
        raise StreamError(f"coil_commands needs exactly the keys N, S and off (missing {missing}, "
                          f"unknown {unknown})")
    out: dict[str, tuple[str, ...]] = {}
    for state in COIL_STATES:
        seq = coil_commands[state]
        if isinstance(seq, str):
            raise StreamError(f"coil_commands[{state!r}] must be a list of lines, not the string {seq!r}")
        lines = tuple(normalize(line) for line in seq)
        if not lines or not all(lines):
            raise StreamError(f"coil_commands[{state!r}] needs at least one non-empty command")
        out[state] = lines
    return out


class CoilTracker:
    """Follows the coil state through a stream of commands.

    Parameters
    ----------
    coil_commands : mapping of str to sequence of str
        Keys "N", "S", "off".
    initial : str
        State before any coil command ("off": a booted printer has its outputs off).

    Examples
    --------
    >>> t = CoilTracker({"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]})
    >>> t.feed("G1 X1"), t.feed("m3 s255 ; on"), t.state
    (None, 'N', 'N')
    """

    def __init__(self, coil_commands: Mapping[str, Sequence[str]], initial: str = "off") -> None:
        self.sequences = check_coil_commands(coil_commands)
        self._original = {state: tuple(strip_comment(line) for line in coil_commands[state])
                          for state in COIL_STATES}
        self.state = initial
        self._longest = max(len(seq) for seq in self.sequences.values())
        self._tail: deque[str] = deque(maxlen=self._longest)

    def feed(self, command: str) -> str | None:
        """Take one command; return the state it completes (even if unchanged), else None."""
        self._tail.append(normalize(command))
        tail = list(self._tail)
        best: tuple[int, str] | None = None
        for state, seq in self.sequences.items():
            k = len(seq)
            if k <= len(tail) and tuple(tail[-k:]) == seq and (best is None or k > best[0]):
                best = (k, state)
        if best is None:
            return None
        self.state = best[1]
        return best[1]

    @property
    def mid_sequence(self) -> bool:
        """True when the last commands are the start of a multi-line coil sequence."""
        tail = list(self._tail)
        for seq in self.sequences.values():
            for k in range(1, len(seq)):
                if k <= len(tail) and tuple(tail[-k:]) == seq[:k]:
                    return True
        return False

    def commands_for(self, state: str) -> tuple[str, ...]:
        """The profile's lines for a state, as written in the profile (case kept, comments dropped)."""
        return self._original[state]
