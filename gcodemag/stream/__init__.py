"""Streaming G-code to a printer: the host protocol (pure), the serial streamer and its progress display.

* ``wire`` (line framing), ``responses`` (what the firmware says), ``link`` (settings and records)
  and the link state machine (``protocol``, with its parts ``handshake``, ``acks``, ``resend`` and
  ``timeouts``) have no I/O and import nothing beyond the standard library and the G-code lexer;
* ``config`` holds a job's options, ``source`` reads the input through :mod:`gcodemag.gcode` (layers,
  comments), ``coil`` follows the coil state;
* ``transport`` is the serial port (pyserial) and its reader thread; ``streamer`` the scheduling
  loop, with its parts ``connection`` (opening, boot banner, handshake), ``pausing`` and ``safety``
  (the coil-off and cancel sequence); ``status`` its tally and result; ``progress`` the progress
  snapshot and display.

No module here installs signal handlers, reads the terminal, prints or exits: the ``gcodemag stream``
command does that (:mod:`gcodemag.cli.stream`, :mod:`gcodemag.cli.terminal`). All but the protocol
are imported on first use.
"""

from gcodemag.stream.link import DEFAULT_LONG_COMMANDS, ProtocolConfig, ProtocolFault
from gcodemag.stream.protocol import LinkProtocol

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

_LAZY = {"DEFAULT_CANCEL_SCRIPT": "config", "StreamConfig": "config", "Progress": "progress",
         "StreamResult": "status", "Streamer": "streamer", "stream": "streamer", "scan": "source"}


def __getattr__(name: str):
    # the transport pulls in pyserial; the pure core should not
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'gcodemag.stream' has no attribute {name!r}")
    import importlib
    return getattr(importlib.import_module(f"gcodemag.stream.{module}"), name)
