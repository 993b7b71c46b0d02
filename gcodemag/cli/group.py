"""The main click group: every error a command meets becomes one message and an exit code.

SIGTERM is handled as Ctrl-C is (temporary files removed, nothing written), then the process ends
by SIGTERM as the sender expects.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

import click

from ..errors import GcodemagError
from ..files.inputs import display_name, remove_spools
from . import exitcodes

__all__ = ["MainGroup", "Terminated"]

_MAIN_PID = os.getpid()


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the program is, so that every cleanup runs as for Ctrl-C."""


def _on_sigterm(signum, frame) -> None:
    if os.getpid() != _MAIN_PID:  # a forked worker: just end (its parent cleans up)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        return
    raise Terminated()


def _fail(exc: GcodemagError) -> None:
    if exc.file is not None:
        exc.file = display_name(exc.file)  # a spooled input under the name the user gave
    click.echo(f"gcodemag: error: {exc}", err=True)
    sys.exit(exc.exit_code)


class MainGroup(click.Group):
    """Turns every GcodemagError into a message and exit code 2 (no tracebacks for users)."""

    def invoke(self, ctx):
        previous = None
        if threading.current_thread() is threading.main_thread():  # signals go to the main thread
            previous = signal.signal(signal.SIGTERM, _on_sigterm)
        try:
            return super().invoke(ctx)
        except GcodemagError as exc:
            _fail(exc)
        except Terminated:
            remove_spools()
            click.echo("gcodemag: terminated (SIGTERM); nothing was written", err=True)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)
            os.kill(os.getpid(), signal.SIGTERM)
            sys.exit(exitcodes.TERMINATED)  # not reached unless SIGTERM is blocked
        except KeyboardInterrupt:
            click.echo("gcodemag: interrupted", err=True)
            sys.exit(exitcodes.INTERRUPTED)
        except BrokenPipeError:
            sys.exit(exitcodes.OK)
        except OSError as exc:  # a file error no layer below turned into a message
            where = f"{display_name(exc.filename)}: " if exc.filename else ""
            click.echo(f"gcodemag: error: {where}{exc.strerror or exc}", err=True)
            sys.exit(exitcodes.BAD_INPUT)
        finally:
            remove_spools()
            if previous is not None:  # called from Python (a test, a notebook): leave it as it was
                signal.signal(signal.SIGTERM, previous)
