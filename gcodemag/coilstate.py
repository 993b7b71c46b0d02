"""Recognise a profile's coil commands in G-code, wherever they came from (gcodemag or a hand edit).

A profile's command for a polarity may be several lines (``M400``, ``M42 P5 S255``, ``M42 P4 S255``);
the state changes when the whole sequence has been seen, in order. Template fields (``{duty}``,
``{duty_r}``) match any number, and the matched duty is reported, so files written with a lowered duty
(the thermal guard's PWM mode) are understood too. Comments and spacing are ignored.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from .profiles import Profile

__all__ = ["CoilMatcher", "CoilEvent", "render_coil", "POLARITY_KEYS"]

#: Profile ``[coil]`` keys for each polarity.
POLARITY_KEYS = {"N": "n", "S": "s", "off": "off"}


@dataclass(frozen=True, slots=True)
class CoilEvent:
    polarity: str        # "N", "S" or "off"
    duty_r: float        # 0..1 (1 when the command has no duty field)


def _normalise(code: str) -> str:
    semi = code.find(";")
    if semi >= 0:
        code = code[:semi]
    return " ".join(code.split()).upper()


class CoilMatcher:
    """Feed code lines in file order; ``feed`` returns a :class:`CoilEvent` when a command completes."""

    def __init__(self, profile: Profile) -> None:
        self._setup({pol: tuple(profile["coil"][key]) for pol, key in POLARITY_KEYS.items()},
                    dict(profile["variables"]))

    @classmethod
    def from_templates(cls, templates, variables=None) -> "CoilMatcher":
        """A matcher for plain templates: ``{"N": [...], "S": [...], "off": [...]}`` (profile syntax,
        ``{duty}``/``{duty_r}`` and ``[variables]`` names allowed), without a whole profile."""
        self = cls.__new__(cls)
        self._setup({pol: tuple(templates[pol]) for pol in POLARITY_KEYS}, dict(variables or {}))
        return self

    def _setup(self, templates: dict, variables: dict) -> None:
        self.templates = templates
        self.variables = variables
        self._last_fed_matched = False
        self._last_completed = False
        coil = {key: templates[pol] for pol, key in POLARITY_KEYS.items()}
        self._seqs: list[tuple[str, list[re.Pattern]]] = []
        for pol, key in (("N", "n"), ("S", "s"), ("off", "off")):
            pats = []
            for tmpl in coil[key]:
                pats.append(_compile(tmpl, variables))
            self._seqs.append((pol, pats))
        self._maxlen = max(len(p) for _, p in self._seqs)
        self._recent: list[tuple[str, dict]] = []
        self.first_words = frozenset(_normalise(t).split(" ", 1)[0] for key in ("n", "s", "off")
                                     for t in coil[key])
        # A template line found in the N, S and off commands alike (marlin-m42's M400) does not
        # say anything about the coil; every other template line can change it.
        common = set.intersection(*({p.pattern for p in pats} for _, pats in self._seqs))
        self._active = [p for _, pats in self._seqs for p in pats if p.pattern not in common]
        # Looser, for safety: a line with the head of an active template line and all its address
        # words (all but the last, value word: "M42 P5", "SET_PIN PIN=coil_dir", or just "M3")
        # drives the coil too, whatever its value or extra words ("M3" alone, "M42 P5 S1").
        self._loose: list[tuple[str, frozenset[str]]] = []
        for key in ("n", "s", "off"):
            for tmpl in coil[key]:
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
            tail = self._recent[-k:]
            groups = {}
            ok = True
            for (text, _), p in zip(tail, pats):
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


def render_coil(templates, variables, duty_r: float = 1.0) -> tuple[str, ...]:
    """Substitute ``{duty}`` (0-255), ``{duty_r}`` (0-1) and the variables, as
    :meth:`gcodemag.profiles.Profile.coil_commands` does."""
    values = dict(variables)
    values.setdefault("duty", round(255 * duty_r))
    values.setdefault("duty_r", round(duty_r, 3))
    return tuple(t.format_map(values) for t in templates)
_LINE_NUMBER = re.compile(r"^\s*[Nn]\d+\s+")
_CHECKSUM = re.compile(r"\*\d+\s*$")


def _strip_line_number(code: str) -> str:
    """A line without its ``N`` word and ``*`` checksum (the host protocol's wrapping)."""
    semi = code.find(";")
    if semi >= 0:
        code = code[:semi]
    return _CHECKSUM.sub("", _LINE_NUMBER.sub("", code))


def _substitute(template: str, variables: dict) -> str:
    """The template with its ``[variables]`` filled in (duty fields kept as they are)."""
    return re.sub(r"\{(\w+)\}", lambda m: m.group(0) if m.group(1) in ("duty", "duty_r")
                  else str(variables[m.group(1)]), template)


def _compile(template: str, variables: dict) -> re.Pattern:
    parts = re.split(r"(\{\w+\})", template)
    out = []
    for part in parts:
        m = re.fullmatch(r"\{(\w+)\}", part)
        if m is None:
            out.append(re.escape(" ".join(part.split(" ")).upper()))
        elif m.group(1) in ("duty", "duty_r"):
            out.append(r"(?P<%s>[-+]?\d*\.?\d+)" % m.group(1))
        else:
            out.append(re.escape(str(variables[m.group(1)]).upper()))
    text = "".join(out)
    text = re.sub(r"(\\ )+", " ", text).strip()
    return re.compile(text + r"\Z")
