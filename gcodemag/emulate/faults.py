"""Fault injection: which line gets corrupted, which ``ok`` is lost, when the printer resets, hangs,
drops the link or reports an error.

Every random choice comes from one seeded generator, drawn only when a rate is set and in the order
the firmware meets the lines, so a run with a fixed seed and a stop-and-wait host repeats exactly.
"""

from __future__ import annotations

import random
from typing import Literal

from gcodemag.emulate.config import Faults
from gcodemag.emulate.framing import leading_n

__all__ = ["FaultInjector", "LineFault"]

#: What taking a line makes the printer do (see :attr:`Faults.reset_at_line` and the like).
LineFault = Literal["reset", "disconnect", "hang"]

_NOISE = "0123456789GMNXYZEF *"  # what a corrupted byte becomes


class FaultInjector:
    """Decides the faults of :class:`Faults`; counts corrupted lines in ``counters``."""

    def __init__(self, faults: Faults, seed: int, counters: dict[str, int]) -> None:
        self.faults = faults
        self._rng = random.Random(seed)
        self._counters = counters
        self._lost_once: set[int] = set()

    def corrupt(self, text: str) -> str:
        """The line as it arrives: one byte changed (line noise), or as sent."""
        faults = self.faults
        n = leading_n(text)
        listed = n is not None and n in faults.corrupt_lines
        if not listed and not (faults.corrupt_rate and self._rng.random() < faults.corrupt_rate):
            return text
        first = 0 if faults.corrupt_leading_n else 1
        if len(text) <= first:
            return text
        pos = self._rng.randrange(first, len(text))
        choices = [c for c in _NOISE if c != text[pos]]
        self._counters["corrupted"] += 1
        return text[:pos] + self._rng.choice(choices) + text[pos + 1:]

    def drops_resend_ok(self) -> bool:
        """True when the ``ok`` after a ``Resend:`` is to be left out."""
        rate = self.faults.resend_without_ok_rate
        return bool(rate and self._rng.random() < rate)

    def loses_ok(self, index: int) -> bool:
        """True when the ``ok`` for the command with this index is to be lost."""
        faults = self.faults
        lost = index in faults.lose_ok_lines and index not in self._lost_once
        if lost:
            self._lost_once.add(index)
        return lost or bool(faults.lost_ok_rate and self._rng.random() < faults.lost_ok_rate)

    def on_take(self, index: int | None) -> LineFault | None:
        """The fault tied to taking this line, if any."""
        faults = self.faults
        if index is None:
            return None
        if index == faults.reset_at_line:
            return "reset"
        if index == faults.disconnect_at_line:
            return "disconnect"
        if index == faults.hang_at_line:
            return "hang"
        return None

    def error_after(self, index: int, dialect: str) -> tuple[str, bool] | None:
        """The error to report after running this command and whether it halts the printer, or None.

        Marlin halts on its kill() message (or any text saying "halted"); Klipper's ``!!`` errors
        refuse the command but leave the printer running.
        """
        faults = self.faults
        if index != faults.error_at_line:
            return None
        text = faults.error_text
        if dialect == "klipper":
            return text or "!! Move out of range: 0.000 0.000 500.000 [0.000]", False
        return text or "Error:Printer halted. kill() called!", text is None or "halted" in text.lower()
