"""Pausing and resuming a job: the coil off while paused, restored at the duty it had.

A pause switches the coil off with out-of-band lines (ahead of the window), but only between coil
commands: a multi-line coil sequence (``M400``, direction pin, enable pin) is finished first, so
that its pins end consistent. Resuming sends the coil state the printer had when it paused, rendered
at the duty it had (a thermal-guard file's ``M3 S153`` comes back as ``M3 S153``, not at full duty).

:class:`Pausing` is the part of :class:`gcodemag.stream.streamer.Streamer` that does this; it uses
the streamer's state (``_state``, ``_paused``, ``_pause_requested``, ...), coil tracker (``_coil``)
and steps (``_submit_coil``, ``_message``, ``_progress``).
"""

from __future__ import annotations

__all__ = ["Pausing"]


class Pausing:
    """Pause requests, pausing and resuming (a base class of the streamer)."""

    def _request_pause(self) -> None:
        if self._state == "streaming" and not self._paused:
            self._pause_requested = True

    def _apply_pause_requests(self) -> None:
        if self._pause_requested and not self._paused:
            # a multi-line coil command is finished first, so that its pins end consistent
            if self._coil.mid_sequence and self._pause_deferred < 8 and not self._source_done:
                self._pause_deferred += 1
                return
            self._pause_requested = False
            self._pause_deferred = 0
            self._paused = True
            self._state = "paused"
            self._coil_at_pause = self._coil.state
            self._duty_at_pause = self._coil.duty_r
            self._submit_coil("off", "pause")
            where = self._status.where()
            self._message(f"paused after {where}; coil off (was {self._coil_at_pause})")
            self._progress(force=True)

    def _resume(self) -> None:
        if self._pause_requested and not self._paused:
            self._pause_requested = False
            return
        if not self._paused:
            return
        self._paused = False
        self._state = "streaming"
        if self._coil_at_pause in ("N", "S"):
            self._submit_coil(self._coil_at_pause, "resume", self._duty_at_pause)
            self._message(f"resumed; coil {self._coil_at_pause} restored at duty {self._duty_at_pause:.3g}")
        else:
            self._message("resumed")
        self._progress(force=True)
