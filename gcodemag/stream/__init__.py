"""Streaming G-code to a printer: the host protocol (pure), the serial streamer and its progress display.

``protocol``, ``source`` and ``coil`` have no I/O and import nothing outside the standard library;
``host`` adds the transport (pyserial), signals and the safety sequence and is imported on first use.
"""

from gcodemag.stream.protocol import DEFAULT_LONG_COMMANDS, LinkProtocol, ProtocolConfig, ProtocolFault
from gcodemag.stream.source import scan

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
    raise AttributeError(f"module 'gcodemag.stream' has no attribute {name!r}")
