"""The options of one streaming job: the link (port, baud), the protocol and the safety settings.

One record per job: :class:`StreamConfig` holds the protocol's own record
(:class:`gcodemag.stream.protocol.ProtocolConfig`) instead of repeating its fields.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gcodemag.stream.link import ProtocolConfig

__all__ = ["StreamConfig", "DEFAULT_CANCEL_SCRIPT"]

#: A cancel script for a Marlin printer: coil off, heaters off, fan off, lift 5 mm, motors off.
DEFAULT_CANCEL_SCRIPT = ("M5", "M104 S0", "M140 S0", "M107", "G91", "G1 Z5 F600", "G90", "M84")


@dataclass(frozen=True, slots=True)
class StreamConfig:
    """Everything the streamer needs besides the G-code: link, protocol and safety settings.

    Parameters
    ----------
    port : str
        Device path or pyserial URL.
    baud : int
        Baud rate (ignored by ``socket://``).
    protocol : ProtocolConfig
        Dialect, window, timeouts and resend limits; see
        :class:`gcodemag.stream.protocol.ProtocolConfig`.
    dtr : bool or None
        Set DTR before opening; None leaves pyserial's default (asserted, which resets many boards).
    startup_wait_s : float
        After opening, wait this long for the board's ``start`` (0: go straight to the handshake).
    boot_quiet_s : float
        After ``start``, the boot banner is over when the printer has been quiet this long.
    safety_timeout_s : float
        How long to wait for the coil-off lines and cancel script to be acknowledged.
    reconnect_timeout_s : float
        After a lost link, how long to keep trying to reopen the port to switch the coil off.
    emergency_stop : bool
        After the coil-off lines, send ``M112`` instead of the cancel script.
    write_timeout_s : float
        A write blocked this long counts as a lost link.
    progress_interval_s : float
        Least time between progress callbacks.

    The streamer installs no signal handlers and reads no terminal: a caller that wants Ctrl-C,
    signals or keys to pause, resume or cancel calls :meth:`Streamer.pause` and the others (the
    ``gcodemag stream`` command does, in :mod:`gcodemag.cli.terminal`).

    Examples
    --------
    >>> StreamConfig("/dev/ttyUSB0", protocol=ProtocolConfig(window=2)).protocol.window
    2
    """

    port: str
    baud: int = 115200
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    dtr: bool | None = None
    startup_wait_s: float = 3.0
    boot_quiet_s: float = 0.3
    safety_timeout_s: float = 10.0
    reconnect_timeout_s: float = 5.0
    emergency_stop: bool = False
    write_timeout_s: float = 5.0
    progress_interval_s: float = 0.5
