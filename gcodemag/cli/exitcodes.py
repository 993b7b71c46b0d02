"""The exit codes of every ``gcodemag`` command, in one place.

``gcodemag._entry`` cannot import this module (importing anything under ``gcodemag.cli`` loads click
and the commands, the very imports it guards), so it writes :data:`INTERRUPTED` as a literal.
"""

import signal

__all__ = ["OK", "CHECK_FAILED", "BAD_INPUT", "INTERRUPTED", "TERMINATED"]

#: The command did what was asked.
OK = 0
#: ``check``: the file was read and simulated, and a limit of the profile fails.
CHECK_FAILED = 1
#: Bad input, an unwritable output or a job stopped on an error: a one-line message, no traceback
#: (the code every :class:`gcodemag.errors.GcodemagError` carries as ``exit_code``).
BAD_INPUT = 2
#: Ctrl-C (or a cancel key while streaming), as a shell reports SIGINT.
INTERRUPTED = 130
#: SIGTERM when it cannot end the process by the signal itself (it is blocked).
TERMINATED = 128 + signal.SIGTERM
