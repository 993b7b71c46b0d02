"""A progress bar with ETA for long commands on a terminal (tqdm), fed without touching the readers.

A watcher thread polls :func:`gcodemag.files.read_progress.reading_progress` (the operating
system's position in the input being read) a few times a second and moves a tqdm bar, which appears
only once the command has run for ``GCODEMAG_PROGRESS_DELAY_S`` seconds (2 by default), so short
commands print nothing. Nothing is shown unless stderr is a terminal, nor when a slicer runs
gcodemag as its post-processing script (PrusaSlicer and its forks set ``SLIC3R_PP_OUTPUT_NAME``),
nor with ``GCODEMAG_PROGRESS=0``.
"""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from typing import Iterator

#: Environment variables a slicer sets while it runs post-processing scripts.
_SLICER_ENV = ("SLIC3R_PP_OUTPUT_NAME", "SLIC3R_PP_HOST")
_POLL_S = 0.2


def wanted(stream=None) -> bool:
    stream = stream or sys.stderr
    if os.environ.get("GCODEMAG_PROGRESS", "1") == "0" or any(k in os.environ for k in _SLICER_ENV):
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


@contextlib.contextmanager
def input_progress(label: str, stream=None) -> Iterator[None]:
    """Show a bar for the inputs read inside the block, if :func:`wanted`."""
    stream = stream or sys.stderr
    if not wanted(stream):
        yield
        return
    from tqdm import tqdm

    from ..files.read_progress import reading_progress
    delay_s = float(os.environ.get("GCODEMAG_PROGRESS_DELAY_S", "2"))
    # Polled a few times a second; more often when the bar is due at once (a short delay).
    poll_s = min(_POLL_S, max(delay_s / 10.0, 0.02))
    stop = threading.Event()

    def watch() -> None:
        bar = None
        current = None
        shown: dict[str, int] = {}   # input -> passes over it the user has seen a bar for
        try:
            while not stop.wait(poll_s):
                now = reading_progress()
                if now is None:
                    continue
                name, done, size, n = now
                if (name, n) != current:
                    if bar is not None:
                        _close(bar, shown)
                    seen = shown.get(name, 0)
                    desc = f"{label} {os.path.basename(name)}" + (f" (pass {seen + 1})" if seen else "")
                    bar = tqdm(total=size, unit="B", unit_scale=True, unit_divisor=1024, desc=desc,
                               delay=delay_s, leave=False, file=stream, dynamic_ncols=True)
                    bar.gcodemag_name = name
                    current = (name, n)
                bar.update(done - bar.n)
        finally:
            if bar is not None:
                _close(bar, shown)

    def _close(bar, shown) -> None:
        # A pass shorter than the delay showed nothing: the next pass is not "pass 2" to the user.
        if time.time() - bar.start_t >= delay_s:  # tqdm times with time.time()
            shown[bar.gcodemag_name] = shown.get(bar.gcodemag_name, 0) + 1
        bar.close()

    thread = threading.Thread(target=watch, name="gcodemag-progress", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
