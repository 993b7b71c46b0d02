"""A profile's coil commands: render them at any duty, recognise them, rescale their duty.

A profile gives each coil state ("N", "S", "off") a sequence of one or more G-code line templates,
e.g. ``{"N": ["M3 S{duty}"], "S": ["M4 S{duty}"], "off": ["M5"]}`` or
``{"N": ["M400", "M42 P{dir_pin} S255", "M42 P{enable_pin} S{duty}"], ...}``. ``{duty}`` (0-255) and
``{duty_r}`` (0-1) are the duty fields, other fields name ``[variables]``.

- :func:`render_coil` writes the lines for a state at a duty (what the processor inserts, what the
  streamer sends to restore the coil after a pause, what the thermal guard writes).
- :class:`CoilMatcher` recognises them in G-code, wherever they came from (gcodemag or a hand edit):
  the state changes when the whole sequence has been seen, in order; duty fields match any number and
  the matched duty is reported (files written with a lowered duty, the thermal guard's PWM mode, are
  understood too); comments, case and spacing are ignored.
- :class:`CoilTracker` keeps the state the matcher reports, for the streamer (what it sent) and the
  virtual printer (what it ran).
- :func:`rescale_duty` multiplies the duty field of every N/S command line (the thermal guard).

Pure standard library: the streamer imports this without numpy.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .errors import ProfileError, StreamError

if TYPE_CHECKING:
    from .profiles import Profile

__all__ = ["COIL_STATES", "POLARITY_KEYS", "DEFAULT_COIL_COMMANDS", "CoilEvent", "render_coil",
           "render_line", "profile_templates", "CoilMatcher", "CoilTracker", "check_coil_commands",
           "rescale_duty"]

COIL_STATES = ("N", "S", "off")

#: Profile ``[coil]`` keys for each state.
POLARITY_KEYS = {"N": "n", "S": "s", "off": "off"}

#: The default Marlin-based profile (sandraw-s180): spindle direction drives the coil polarity.
DEFAULT_COIL_COMMANDS: Mapping[str, tuple[str, ...]] = {"N": ("M3 S{duty}",), "S": ("M4 S{duty}",),
                                                        "off": ("M5",)}

_DUTY_FIELDS = ("duty", "duty_r")


@dataclass(frozen=True, slots=True)
class CoilEvent:
    """A coil command completed: the state it sets and its duty."""

    polarity: str        # "N", "S" or "off"
    duty_r: float        # 0..1 (1 when the command has no duty field, 0 for off)


# == rendering =====================================================================================

def render_line(template: str, values: Mapping[str, object], source: str | None = None) -> str:
    """One template line with its fields filled in from ``values``.

    Raises
    ------
    ProfileError
        A field that ``values`` does not define, or a malformed field.
    """
    try:
        return template.format_map(values)
    except KeyError as exc:
        raise ProfileError(f"coil command {template!r} uses {{{exc.args[0]}}}, which [variables] does not "
                           "define", file=source) from None
    except (ValueError, IndexError) as exc:
        raise ProfileError(f"coil command {template!r}: {exc}", file=source) from None


def render_coil(templates: Iterable[str], variables: Mapping[str, object], duty_r: float = 1.0,
                source: str | None = None) -> tuple[str, ...]:
    """The lines of ``templates`` at ``duty_r``: ``{duty}`` 0-255, ``{duty_r}`` 0-1 (3 decimals)."""
    values = dict(variables)
    values.setdefault("duty", round(255 * duty_r))
    values.setdefault("duty_r", round(duty_r, 3))
    return tuple(render_line(t, values, source) for t in templates)


def profile_templates(profile: "Profile") -> dict[str, tuple[str, ...]]:
    """A profile's templates by state: ``{"N": (...), "S": (...), "off": (...)}``."""
    return {state: tuple(profile["coil"][key]) for state, key in POLARITY_KEYS.items()}


# == recognising ===================================================================================

def _normalise(code: str) -> str:
    semi = code.find(";")
    if semi >= 0:
        code = code[:semi]
    return " ".join(code.split()).upper()


_LINE_NUMBER = re.compile(r"^\s*[Nn]\d+\s+")
_CHECKSUM = re.compile(r"\*\d+\s*$")


def _strip_line_number(code: str) -> str:
    """A line without its ``N`` word and ``*`` checksum (the host protocol's wrapping)."""
    semi = code.find(";")
    if semi >= 0:
        code = code[:semi]
    return _CHECKSUM.sub("", _LINE_NUMBER.sub("", code))


def _substitute(template: str, variables: Mapping[str, object]) -> str:
    """The template with its ``[variables]`` filled in (duty fields kept as they are)."""
    return re.sub(r"\{(\w+)\}", lambda m: m.group(0) if m.group(1) in _DUTY_FIELDS
                  else str(variables[m.group(1)]), template)


def _compile(template: str, variables: Mapping[str, object]) -> re.Pattern:
    """A pattern over normalised text (:func:`_normalise`); duty fields are named groups."""
    out = []
    for part in re.split(r"(\{\w+\})", template):
        m = re.fullmatch(r"\{(\w+)\}", part)
        if m is None:
            out.append(re.escape(" ".join(part.split(" ")).upper()))
        elif m.group(1) in _DUTY_FIELDS:
            out.append(r"(?P<%s>[-+]?\d*\.?\d+)" % m.group(1))
        else:
            out.append(re.escape(str(variables[m.group(1)]).upper()))
    text = re.sub(r"(\\ )+", " ", "".join(out)).strip()
    return re.compile(text + r"\Z")


class CoilMatcher:
    """Feed code lines in file order; ``feed`` returns a :class:`CoilEvent` when a command completes."""

    def __init__(self, profile: "Profile") -> None:
        self._setup(profile_templates(profile), dict(profile["variables"]))

    @classmethod
    def from_templates(cls, templates: Mapping[str, Sequence[str]],
                       variables: Mapping[str, object] | None = None) -> "CoilMatcher":
        """A matcher for plain templates: ``{"N": [...], "S": [...], "off": [...]}`` (profile syntax,
        ``{duty}``/``{duty_r}`` and ``[variables]`` names allowed), without a whole profile."""
        self = cls.__new__(cls)
        self._setup({pol: tuple(templates[pol]) for pol in COIL_STATES}, dict(variables or {}))
        return self

    def _setup(self, templates: dict, variables: dict) -> None:
        self.templates = templates
        self.variables = variables
        self._last_fed_matched = False
        self._last_completed = False
        self._seqs: list[tuple[str, list[re.Pattern]]] = [
            (pol, [_compile(t, variables) for t in templates[pol]]) for pol in COIL_STATES]
        self._maxlen = max(len(p) for _, p in self._seqs)
        self._recent: list[tuple[str, dict]] = []
        self.first_words = frozenset(_normalise(t).split(" ", 1)[0] for pol in COIL_STATES
                                     for t in templates[pol])
        # A template line found in the N, S and off commands alike (marlin-m42's M400) does not
        # say anything about the coil; every other template line can change it.
        common = set.intersection(*({p.pattern for p in pats} for _, pats in self._seqs))
        self._active = [p for _, pats in self._seqs for p in pats if p.pattern not in common]
        # Looser, for safety: a line with the head of an active template line and all its address
        # words (all but the last, value word: "M42 P5", "SET_PIN PIN=coil_dir", or just "M3")
        # drives the coil too, whatever its value or extra words ("M3" alone, "M42 P5 S1").
        self._loose: list[tuple[str, frozenset[str]]] = []
        for pol in COIL_STATES:
            for tmpl in templates[pol]:
                if _compile(tmpl, variables).pattern in common:
                    continue
                words = _substitute(tmpl, variables).upper().split()
                if words:
                    self._loose.append((words[0], frozenset(w for w in words[1:-1] if "{" not in w)))
        off_own = [p for p in self._seqs[2][1] if p.pattern not in common]
        self._off_alone = off_own[0] if len(off_own) == 1 else None

    def is_candidate(self, code_text: str) -> bool:
        """Cheap test: could this line be part of a coil command?"""
        s = code_text.lstrip()
        head = s.split(None, 1)[0].upper() if s else ""
        return head in self.first_words

    def render(self, polarity: str, duty_r: float = 1.0) -> tuple[str, ...]:
        """The lines for ``polarity`` at ``duty_r``, as the profile renders them."""
        return render_coil(self.templates[polarity], self.variables, duty_r)

    @property
    def mid_sequence(self) -> bool:
        """True when the last line fed starts a multi-line command that has not completed yet."""
        if not self._last_fed_matched or self._last_completed:
            return False
        for _, pats in self._seqs:
            for k in range(1, len(pats)):
                tail = self._recent[-k:]
                if len(tail) == k and all(p.match(text) for (text, _), p in zip(tail, pats[:k])):
                    return True
        return False

    def affects_coil(self, code_text: str) -> bool:
        """True if this line alone can switch or change the coil: it matches a line of the
        profile's N, S or off command (at any duty) other than one the three share."""
        line = _normalise(_strip_line_number(code_text))
        if any(p.match(line) for p in self._active):
            return True
        words = line.split(" ")
        head, rest = words[0], set(words[1:])
        return any(head == h and address <= rest for h, address in self._loose)

    def note(self, code_text: str) -> None:
        """Feed a line that is not a coil command by itself but may be part of one (M400)."""
        self.feed(_strip_line_number(code_text))

    def state_after(self, code_text: str) -> str:
        """Feed one line that :meth:`affects_coil` and say what the coil is known to do after it:
        "N" or "S" when it completes the profile's command for that polarity at full duty, "off"
        when it completes the off command, at duty 0, or is the one line of the off command that
        the others do not share (``M42 P{enable_pin} S0``), else "?" (on, or not known)."""
        text = _strip_line_number(code_text)
        event = self.feed(text)
        if event is None:
            off = self._off_alone
            return "off" if off is not None and off.match(_normalise(text)) else "?"
        if event.polarity == "off" or event.duty_r == 0.0:
            return "off"
        return event.polarity if event.duty_r == 1.0 else "?"

    def feed(self, code_text: str) -> CoilEvent | None:
        line = _normalise(code_text)
        self._last_completed = False
        self._last_fed_matched = any(p.match(line) for _, pats in self._seqs for p in pats)
        if not self._last_fed_matched:
            return None
        self._recent.append((line, {}))
        del self._recent[:-self._maxlen]
        best = None
        for pol, pats in self._seqs:
            k = len(pats)
            if len(self._recent) < k:
                continue
            groups = {}
            ok = True
            for (text, _), p in zip(self._recent[-k:], pats):
                m = p.match(text)
                if not m:
                    ok = False
                    break
                groups.update({g: v for g, v in m.groupdict().items() if v is not None})
            if ok and (best is None or k > best[0]):
                best = (k, pol, groups)
        if best is None:
            return None
        _, pol, groups = best
        duty = 1.0
        if "duty_r" in groups:
            duty = float(groups["duty_r"])
        elif "duty" in groups:
            duty = float(groups["duty"]) / 255.0
        if pol == "off":
            duty = 0.0
        self._last_completed = True
        return CoilEvent(pol, max(0.0, min(duty, 1.0)))


# == following the state ===========================================================================

def _command_part(line: str) -> str:
    cut = line.find(";")
    return (line if cut < 0 else line[:cut]).strip()


def check_coil_commands(coil_commands: Mapping[str, Sequence[str]]) -> dict[str, tuple[str, ...]]:
    """Validate coil commands given by state and return them without comments.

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
        lines = tuple(_command_part(line) for line in seq)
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
        event = self._matcher.feed(_command_part(command))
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


# == rescaling =====================================================================================

def _loose(text: str) -> str:
    """``text`` as a pattern with any spacing (none included) between its words."""
    return r"\s*".join(re.escape(part) for part in text.split()) + (r"\s*" if text.endswith(" ") else "")


def _duty_line_patterns(templates: Mapping[str, Sequence[str]],
                        variables: Mapping[str, object]) -> list[tuple[re.Pattern, str]]:
    """For every N/S template line with a duty field: a pattern over the raw line (any case and
    spacing, a comment allowed) whose group 2 is the written duty, and the field's name."""
    pats = []
    for state in ("N", "S"):
        for tmpl in templates[state]:
            m = re.search(r"\{(duty|duty_r)\}", tmpl)
            if m is None:
                continue
            head = _substitute(tmpl[:m.start()], variables)
            tail = _substitute(tmpl[m.end():], variables)
            rx = re.compile(r"^(\s*" + _loose(head) + r")([-+]?\d*\.?\d+)(" + _loose(tail) + r"\s*(?:;.*)?)$",
                            re.IGNORECASE | re.DOTALL)
            pats.append((rx, m.group(1)))
    return pats


def rescale_duty(lines: Iterable[str], profile: "Profile", scale: float) -> list[str]:
    """The lines with the duty field of every N/S coil command line multiplied by ``scale`` (capped
    at full duty); the rest of each line (comment, spacing, line ending) is kept as it is."""
    pats = _duty_line_patterns(profile_templates(profile), profile["variables"])
    out = []
    for raw in lines:
        new = raw
        for rx, kind in pats:
            mm = rx.match(raw)
            if mm:
                v = float(mm.group(2))
                nv = f"{min(round(v * scale), 255):d}" if kind == "duty" else f"{min(v * scale, 1.0):.3f}"
                new = mm.group(1) + nv + mm.group(3)
                break
        out.append(new)
    return out
