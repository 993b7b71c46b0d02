"""Which coil state a stream of commands leaves the printer in.

A profile gives each state ("N", "S", "off") a sequence of one or more G-code line templates, e.g.
``{"N": ["M3 S{duty}"], "S": ["M4 S{duty}"], "off": ["M5"]}`` or
``{"N": ["M400", "M42 P{dir_pin} S255", "M42 P{enable_pin} S{duty}"], ...}``. Recognising them is
:class:`gcodemag.coilstate.CoilMatcher`'s job (any duty, any template, comments and case ignored); this
module only keeps the state it reports, for the streamer (what it sent) and the virtual printer (what it
ran), and renders the lines that set a state again (at the duty it had).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from gcodemag.coilstate import CoilMatcher
from gcodemag.errors import StreamError
from gcodemag.stream.wire import command_text as strip_comment

__all__ = ["COIL_STATES", "DEFAULT_COIL_COMMANDS", "normalize", "CoilTracker", "check_coil_commands"]

COIL_STATES = ("N", "S", "off")

#: The default Marlin-based profile (sandraw-s180): spindle direction drives the coil polarity.
DEFAULT_COIL_COMMANDS: Mapping[str, tuple[str, ...]] = {"N": ("M3 S{duty}",), "S": ("M4 S{duty}",),
                                                        "off": ("M5",)}


def normalize(command: str) -> str:
    """Upper case, no comment, single spaces."""
    return " ".join(strip_comment(command).upper().split())


def check_coil_commands(coil_commands: Mapping[str, Sequence[str]]) -> dict[str, tuple[str, ...]]:
    """Validate a profile's coil commands and return them without comments.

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
        lines = tuple(strip_comment(line) for line in seq)
        if not lines or not all(lines):
            raise StreamError(f"coil_commands[{state!r}] needs at least one non-empty command")
        out[state] = lines
    return out


class CoilTracker:
    """Follows the coil state (and duty) through a stream of commands.

    Parameters
    ----------
    coil_commands : mapping of str to sequence of str
        Keys "N", "S", "off": the profile's templates (``{duty}``, ``{duty_r}``, variables) or plain lines.
    variables : mapping, optional
        The profile's ``[variables]`` (pins, ports) used in the templates.
    initial : str
        State before any coil command ("off": a booted printer has its outputs off).

    Examples
    --------
    >>> t = CoilTracker({"N": ["M3 S{duty}"], "S": ["M4 S{duty}"], "off": ["M5"]})
    >>> t.feed("G1 X1"), t.feed("m3 s153 ; on"), t.state, t.duty_r
    (None, 'N', 'N', 0.6)
    >>> t.commands_for("N", t.duty_r)
    ('M3 S153',)
    """

    def __init__(self, coil_commands: Mapping[str, Sequence[str]], variables: Mapping[str, object] | None = None,
                 initial: str = "off") -> None:
        self.sequences = check_coil_commands(coil_commands)
        self._matcher = CoilMatcher.from_templates(self.sequences, variables)
        self.variables = dict(variables or {})
        self.state = initial
        self.duty_r = 0.0 if initial == "off" else 1.0
        #: coil commands completed so far, and those that switched the coil on (N or S at a duty > 0):
        #: a file without any of the latter was not processed for this profile
        self.events = 0
        self.on_events = 0

    def feed(self, command: str) -> str | None:
        """Take one command; return the state it completes (even if unchanged), else None.

        A polarity at duty 0 is reported as "off": the coil carries no current.
        """
        event = self._matcher.feed(strip_comment(command))
        if event is None:
            return None
        self.events += 1
        state = "off" if event.polarity == "off" or event.duty_r <= 0.0 else event.polarity
        self.state = state
        self.duty_r = 0.0 if state == "off" else event.duty_r
        if state != "off":
            self.on_events += 1
        return state

    @property
    def mid_sequence(self) -> bool:
        """True when the last command starts a multi-line coil sequence that is not complete yet."""
        return self._matcher.mid_sequence

    def commands_for(self, state: str, duty_r: float = 1.0) -> tuple[str, ...]:
        """The profile's lines for a state at ``duty_r``, rendered from its templates."""
        return self._matcher.render(state, duty_r)
