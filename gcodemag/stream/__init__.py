"""Streaming G-code to a printer: the host protocol (pure), the serial streamer and its progress display.

``protocol`` has no I/O and imports nothing outside the standard library; ``source`` and ``coil``
read G-code through :mod:`gcodemag.gcode`; ``host`` adds the transport (pyserial), signals and the
safety sequence. All but the protocol are imported on first use.
"""

from gcodemag.stream.protocol import DEFAULT_LONG_COMMANDS, LinkProtocol, ProtocolConfig, ProtocolFault

__all__ = [
    "DEFAULT_CANCEL_SCRIPT",
    "DEFAULT_LONG_COMMANDS",
    "LinkProtocol",
    "Progress",
    "ProtocolConfig",
    "ProtocolFault",
    "StreamConfig",
    "StreamResult",
    "Streamer",
    "scan",
    "stream",
]

_HOST_NAMES = {"DEFAULT_CANCEL_SCRIPT", "Progress", "StreamConfig", "StreamResult", "Streamer", "stream"}


def __getattr__(name: str):
    # the transport pulls in pyserial; the pure core should not
    if name in _HOST_NAMES:
        from gcodemag.stream import host
        return getattr(host, name)
    if name == "scan":  # reads G-code through gcodemag.gcode (numpy)
        from gcodemag.stream.source import scan
        return scan
    raise AttributeError(f"module 'gcodemag.stream' has no attribute {name!r}")
