"""The virtual printer's settings: its firmware (:class:`EmulatorConfig`) and the faults it injects
(:class:`Faults`).

Units: times in seconds (``_s``), sizes in bytes (``_bytes``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from gcodemag.coil import DEFAULT_COIL_COMMANDS

__all__ = ["Faults", "EmulatorConfig"]


@dataclass(frozen=True, slots=True)
class Faults:
    """Faults to inject; rates are per line and drawn from the printer's seeded generator.

    Attributes
    ----------
    corrupt_rate : float
        Probability that a received line has one byte changed (as by line noise).
    lost_ok_rate : float
        Probability that the ``ok`` for a command is never sent.
    resend_without_ok_rate : float
        With ``ok_after_resend``, probability that a resend request comes without its ``ok``.
    corrupt_lines : frozenset of int
        Line numbers corrupted every time they arrive (a resend loop).
    lose_ok_lines : frozenset of int
        Line numbers whose ``ok`` is lost (once each).
    corrupt_leading_n : bool
        Let corruption hit the leading ``N`` too; Marlin then runs the line unchecked, as it would.
    reset_at_line, disconnect_at_line, hang_at_line, error_at_line : int or None
        When this line number is taken: reboot (prints ``start``), drop the link, stop answering, or
        report ``error_text`` after running it. With Klipper, which has no line numbers, the count
        of lines received stands in (the host's first line is 0).
    reconnect_after_s : float or None
        After a disconnect, make a new pty at the same ``link_path`` after this long (a USB device
        coming back); None keeps it gone.
    error_text : str or None
        The error to report; default ``Error:Printer halted. kill() called!`` (Marlin) or
        ``!! Move out of range`` (Klipper).
    """

    corrupt_rate: float = 0.0
    lost_ok_rate: float = 0.0
    resend_without_ok_rate: float = 0.0
    corrupt_lines: frozenset[int] = frozenset()
    lose_ok_lines: frozenset[int] = frozenset()
    corrupt_leading_n: bool = False
    reset_at_line: int | None = None
    disconnect_at_line: int | None = None
    hang_at_line: int | None = None
    error_at_line: int | None = None
    reconnect_after_s: float | None = None
    error_text: str | None = None


@dataclass(frozen=True, slots=True)
class EmulatorConfig:
    """The virtual printer's firmware settings.

    Attributes
    ----------
    dialect : {"marlin", "klipper"}
        Klipper: every line acked with ``ok``, no numbers or checksums checked, ``!!`` errors.
    bufsize : int
        Marlin BUFSIZE (command buffer slots).
    planner_blocks : int
        Marlin BLOCK_BUFFER_SIZE.
    advanced_ok : bool
        Answer ``ok N<line> P<planner free> B<buffer free>``.
    ok_after_resend : bool
        Send ``ok`` after ``Resend:`` (Marlin 1.1; Marlin 2.x does not).
    max_cmd_bytes : int
        Marlin MAX_CMD_SIZE: longer lines are cut to ``max_cmd_bytes - 1`` characters.
    rx_buffer_bytes : int
        Receive buffer; bytes arriving when it is full are lost (counted in the stats).
    parse_s : float
        Time to parse and run each command (the firmware's per-line cost).
    link_delay_s : float
        Delay before each response reaches the host (USB: 1-2 ms round trip in all).
    wire_delay_s : float
        Delay before the host's bytes reach the receive buffer: lines sent before an error can then
        still arrive after the buffer was flushed, as on a real link.
    time_scale : float
        Factor on move durations (0: moves take no time).
    keepalive_s : float or None
        Busy keepalive interval (Marlin M113, 2 s); None: no keepalives.
    boot_delay_s : float
        Boot time before ``start``; bytes arriving meanwhile are lost.
    reset_on_open : bool
        Reboot when the host opens the port (as DTR resets most boards).
    home_s, heat_s, user_wait_s : float
        Duration of homing/probing, heater waits, and user prompts (M0/M1/M600, cut short by M108).
    coil_commands : mapping
        The coil line templates to recognise ("N", "S", "off"), at any duty
        (:class:`gcodemag.coil.CoilMatcher` does the matching).
    coil_variables : mapping
        The profile's ``[variables]`` the templates use.
    link_path : str or None
        Also make a symlink to the pty here (like /dev/serial/by-id/...); it survives reconnects.
    seed : int
        Seed for fault injection.
    faults : Faults
    """

    dialect: Literal["marlin", "klipper"] = "marlin"
    bufsize: int = 4
    planner_blocks: int = 16
    advanced_ok: bool = False
    ok_after_resend: bool = True
    max_cmd_bytes: int = 96
    rx_buffer_bytes: int = 128
    parse_s: float = 0.0
    link_delay_s: float = 0.0
    wire_delay_s: float = 0.0
    time_scale: float = 1.0
    keepalive_s: float | None = 2.0
    boot_delay_s: float = 0.05
    reset_on_open: bool = True
    home_s: float = 0.5
    heat_s: float = 0.5
    user_wait_s: float = 1.0
    coil_commands: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(DEFAULT_COIL_COMMANDS))
    coil_variables: Mapping[str, object] = field(default_factory=dict)
    link_path: str | None = None
    seed: int = 0
    faults: Faults = Faults()
