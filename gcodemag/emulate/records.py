"""What the virtual printer records (its logs and counters) and the run state its parts share.

The printer's parts (receive side, firmware, link) run in three threads under one lock; the flags they
all read (killed, booting, blocking, ...) live in one :class:`RunState` rather than on any one part.

Units: times in seconds; ``t_s`` is seconds since the printer started, other times are
``time.monotonic()`` values.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

__all__ = ["Accepted", "Executed", "CoilLogEntry", "EmulatorStats", "QueuedCommand", "RunState", "new_counters"]


@dataclass(frozen=True, slots=True)
class Accepted:
    """A line taken into the command buffer: its number (None if unnumbered) and command."""

    n: int | None
    command: str
    t_s: float


@dataclass(frozen=True, slots=True)
class Executed:
    """A command run by the firmware."""

    n: int | None
    command: str
    t_s: float


@dataclass(frozen=True, slots=True)
class CoilLogEntry:
    """The coil entering a state at ``t_s`` (seconds since start), and why; ``duty_r`` 0-1."""

    t_s: float
    state: str
    n: int | None
    command: str
    reason: Literal["command", "boot"] = "command"
    duty_r: float = 0.0


@dataclass(frozen=True, slots=True)
class EmulatorStats:
    """Counters as the printer saw them.

    ``max_in_flight`` is the most host lines ever held at once: complete lines in the receive buffer
    plus commands in the command buffer not yet answered with ``ok``. ``links`` counts the ptys made
    (more than one after a reconnect).
    """

    max_in_flight: int
    rx_overflow_bytes: int
    lines_accepted: int
    errors: int
    resend_requests: int
    oks_sent: int
    oks_lost: int
    corrupted: int
    flushed_lines: int
    boots: int
    keepalives: int
    links: int


def new_counters() -> dict[str, int]:
    """The mutable counters behind :class:`EmulatorStats`, all zero."""
    return {name: 0 for name in EmulatorStats.__slots__}


@dataclass(slots=True)
class QueuedCommand:
    """A command in the command buffer."""

    n: int | None
    command: str
    index: int  # the line number (Marlin) or the count of lines received from 0 (Klipper): faults use it


@dataclass(slots=True)
class RunState:
    """Flags and timers every part of the printer reads; guarded by the printer's lock.

    Timers (``reboot_at``, ``banner_at``, ``reconnect_at``, ``booting_until``) are monotonic times or
    None. ``epoch`` counts boots: a command run that sees it change was cut short by a reboot.
    ``link_gen`` counts links: output and input queued for an older link are dropped.
    """

    t0: float = 0.0
    stopping: bool = False
    epoch: int = 0
    link_gen: int = 0
    killed: bool = False
    hung: bool = False
    blocking: bool = False        # in a blocking command: Marlin reads no new commands meanwhile
    user_continue: bool = False   # M108 arrived (emergency parser)
    reboot_at: float | None = None
    booting_until: float = 0.0
    banner_at: float | None = None
    reconnect_at: float | None = None

    def elapsed_s(self) -> float:
        """Seconds since the printer started (the logs' ``t_s``)."""
        return time.monotonic() - self.t0

    @property
    def halted(self) -> bool:
        """Killed, hung, or booting (banner not out yet): no commands are taken or run."""
        return self.killed or self.hung or self.banner_at is not None
