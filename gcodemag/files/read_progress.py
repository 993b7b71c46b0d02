"""How far the inputs being read have got, for a progress bar in another thread.

:func:`registered` wraps every open G-code input (:func:`gcodemag.files.inputs.open_gcode_lines`);
:func:`reading_progress` reads the operating system's position in the file opened last, so the
reader pays nothing for the bar.
"""

from __future__ import annotations

import contextlib
import os
import threading
from typing import Iterator

__all__ = ["reading_progress", "registered"]

#: The inputs being read now, for a progress display in another thread: name -> [fd, size, pass].
#: Only this module adds and removes entries, under the lock, before the file is closed.
_READING: dict[str, list[int]] = {}
_PASSES: dict[str, int] = {}
_READING_LOCK = threading.Lock()


def reading_progress() -> tuple[str, int, int, int] | None:
    """(name, bytes read, size in bytes, pass) of the input opened last that is still open, or None.

    Read from the operating system's file position, so it costs the reader nothing; the position
    runs ahead of the lines handed out by at most one buffer. ``pass`` counts the times the same
    input was opened by this process (``process`` reads a file twice for some maps).
    """
    with _READING_LOCK:
        if not _READING:
            return None
        name, (fd, size, n) = next(reversed(_READING.items()))
        try:
            pos = os.lseek(fd, 0, os.SEEK_CUR)
        except OSError:
            return None
    return name, min(pos, size), size, n


@contextlib.contextmanager
def registered(name: str, raw) -> Iterator[None]:
    """While the block runs, ``raw`` (an open binary file) is the input ``name`` being read."""
    try:
        fd, size = raw.fileno(), os.fstat(raw.fileno()).st_size
    except (OSError, ValueError):
        yield
        return
    with _READING_LOCK:
        _PASSES[name] = _PASSES.get(name, 0) + 1
        _READING[name] = [fd, size, _PASSES[name]]
    try:
        yield
    finally:
        with _READING_LOCK:
            _READING.pop(name, None)
