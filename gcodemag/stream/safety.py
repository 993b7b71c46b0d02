"""Making the printer safe whenever a job stops: the coil off first, then the cancel script.

On cancel, a printer error, a resend loop, an unresponsive printer or a lost link, sending stops; the
profile's coil-off lines go out at once, ahead of the window (numbered as the next lines, or after an
``M110`` resync when the numbering is broken, or unnumbered after a reset or a reconnect), then the
cancel script (or ``M112`` if asked). A lost link is reopened to send them. Only an acknowledgement
counts as proof that the coil is off; :func:`gcodemag.stream.status.coil_report` says no more
than is known.

:class:`SafetySequence` is the part of :class:`gcodemag.stream.streamer.Streamer` that does this;
it uses the streamer's link (``_link``, ``_proto``), coil tracker (``_coil``), tally (``_status``)
and its waiting and submitting steps (``_wait``, ``_flush_due``, ``_submit_coil``, ``_await_boot``,
``_open``).
"""

from __future__ import annotations

import queue
from typing import Literal

from gcodemag.errors import StreamError
from gcodemag.stream.link import ProtocolFault
from gcodemag.stream.status import Sent

__all__ = ["Abort", "SafetySequence", "mode_for"]


class Abort(Exception):
    """The job must stop. ``mode`` says how safety lines can reach the printer; ``kind`` why
    (``"cancel"``, ``"disconnect"``, ``"input"``, a :class:`ProtocolFault` kind, ``"error"``)."""

    def __init__(self, reason: str, mode: Literal["inband", "resync", "reset", "reconnect", "raw"],
                 kind: str = "error") -> None:
        super().__init__(reason)
        self.reason = reason
        self.mode = mode
        self.kind = kind


def mode_for(fault: ProtocolFault) -> Literal["inband", "resync", "reset"]:
    """How the safety lines go out after ``fault``: a reset loses the numbering, a resend loop or a
    confused printer needs a fresh one (resync), anything else keeps it."""
    if fault.kind == "reset":
        return "reset"
    if fault.kind in ("resend_loop", "protocol"):
        return "resync"
    return "inband"


class SafetySequence:
    """The streamer's stopping steps (a base class of the streamer; see the module's notes)."""

    def _make_safe(self, stop: Abort) -> bool:
        """Coil off, then cancel script (or M112). Returns whether the coil-off was acknowledged."""
        self._state = "stopping"
        self._log("#", f"stopping: {stop.reason}")
        self._message(f"stopping: {stop.reason}; last acknowledged: {self._status.where()}")
        mode = stop.mode
        if mode == "reconnect":
            if not self._reconnect():
                self._message(f"could not reach the printer again within {self.config.reconnect_timeout_s:g} s; "
                              f"the coil may still be {self._coil.state}")
                self._status.coil_lost = self._coil.state != "off"
                return False
            mode = "raw"
        elif mode == "reset":
            try:
                self._await_boot(min(3.0, self.config.safety_timeout_s), need_start=False)
            except Abort:
                pass  # a link lost or a second cancel here: the raw lines below are still tried
            mode = "raw"
        confirmed = self._safety_sequence(mode)
        if not confirmed and mode != "raw" and not self._hurry and self._link.is_open:
            self._message("coil-off not acknowledged; sending it again unnumbered")
            confirmed = self._safety_sequence("raw")
        if self._hurry and not confirmed:
            self._raw_coil_off()
        self._state = "aborted"
        self._message(("coil off acknowledged" if confirmed else "coil off NOT acknowledged by the printer")
                      + f"; stopped after {self._status.where()}")
        return confirmed

    def _raw_coil_off(self) -> None:
        for line in self._coil.commands_for("off"):
            try:
                self._write(self._proto.raw(line))
            except Abort:
                return

    def _safety_sequence(self, mode: str) -> bool:
        """Submit coil-off and cancel lines and wait for them; True once the coil-off is acknowledged."""
        proto = self._proto
        now = self._now()
        if mode == "raw":
            proto.to_raw(now)
        elif mode == "resync":
            proto.resync(now)
        else:
            proto.begin_abort()
        wanted = self._status.acked_count("coil_off") + len(self._coil.commands_for("off"))
        self._submit_coil("off", "coil_off")
        if not self.config.emergency_stop:
            for line in self.cancel_script:
                self._coil.feed(line)
                try:
                    # only the coil-off jumps the window; the rest may wait for room like any line
                    proto.submit(line, Sent("cancel", self._coil.state), kind="safety")
                except StreamError as err:
                    self._message(f"cancel script line skipped: {err.message}")

        def coil_off_acked() -> bool:
            return self._status.acked_count("coil_off") >= wanted

        deadline = self._now() + self.config.safety_timeout_s
        while self._now() < deadline:
            try:
                self._flush_due()
            except Abort as again:
                self._log("#", f"during the safety sequence: {again.reason}")
                break
            if coil_off_acked() and self.config.emergency_stop:
                break
            if coil_off_acked() and (proto.idle or self._hurry):
                return True
            if self._hurry:
                return False
            wake = proto.deadline_s()
            try:
                self._wait(deadline if wake is None else min(deadline, wake))
            except Abort as again:
                self._log("#", f"during the safety sequence: {again.reason}")
                if again.mode == "reconnect":
                    self._status.coil_lost = not coil_off_acked()
                    return coil_off_acked()
        if self.config.emergency_stop and self._link.is_open:
            try:
                self._write(proto.raw("M112"))
                self._message("M112 sent")
            except Abort:
                self._message("M112 could not be sent: the link is gone")
        return coil_off_acked()

    def _reconnect(self) -> bool:
        self._link.close()
        deadline = self._now() + self.config.reconnect_timeout_s
        while self._now() < deadline and not self._hurry:
            try:
                self._open()
            except StreamError:
                try:
                    event = self._events.get(timeout=0.1)  # also the pause between attempts
                except queue.Empty:
                    continue
                if event[0] == "cancel":
                    self._hurry = True
                continue
            self._message(f"reconnected to {self.config.port}")
            try:
                self._await_boot(min(self.config.startup_wait_s, 3.0), need_start=True)
            except Abort:
                return False
            return True
        return False
