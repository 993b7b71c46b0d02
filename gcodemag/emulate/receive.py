"""The receive side: bytes from the host -> receive buffer -> checked lines -> command buffer.

Modelled on Marlin's ``GCodeQueue`` (Marlin/src/gcode/queue.cpp): a receive buffer of finite size
(bytes that do not fit are lost), the emergency parser acting on M112/M108 as they arrive, line-number
and checksum checks that answer ``Error:`` + ``Resend:`` and flush the receive buffer, and a command
buffer of ``bufsize`` commands. Klipper checks nothing and buffers without bound.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from gcodemag.emulate.config import EmulatorConfig
from gcodemag.emulate.faults import FaultInjector
from gcodemag.emulate.framing import check_numbered, emergency_command, unframe
from gcodemag.emulate.records import Accepted, QueuedCommand, RunState

__all__ = ["CommandQueue"]


class CommandQueue:
    """Receive buffer and command buffer; every method runs under the printer's lock ``cv``.

    Parameters
    ----------
    emit : callable
        Sends response lines to the host.
    kill : callable
        M112 arrived (the emergency parser acts at once).
    on_fault : callable
        Called with ``"reset"``, ``"disconnect"`` or ``"hang"`` when taking a line injects that fault.
    """

    def __init__(self, config: EmulatorConfig, run: RunState, counters: dict[str, int], faults: FaultInjector,
                 cv: threading.Condition, emit: Callable[..., None], kill: Callable[[], None],
                 on_fault: Callable[[str], None]) -> None:
        self.config = config
        self._run = run
        self._counters = counters
        self._faults = faults
        self._cv = cv
        self._emit = emit
        self._kill = kill
        self._on_fault = on_fault
        self._rx = bytearray()
        self._rx_lines = 0
        self._inbound: deque[tuple[float, int, bytes]] = deque()  # on the wire (wire_delay_s)
        #: the command buffer; the firmware runs ``commands[0]`` and removes it when done
        self.commands: deque[QueuedCommand] = deque()
        self.last_n = 0
        self._klipper_lines = 0
        self.accepted: list[Accepted] = []

    # -- bytes in ----------------------------------------------------------------------------------

    def receive(self, data: bytes, gen: int) -> None:
        """Bytes read from link ``gen``; they reach the receive buffer after ``wire_delay_s``."""
        if self.config.wire_delay_s > 0:
            self._inbound.append((time.monotonic() + self.config.wire_delay_s, gen, data))
            self._cv.notify_all()
        else:
            self._on_bytes(data)

    def deliver(self) -> float | None:
        """Move bytes that have crossed the wire into the receive buffer; return the next due time."""
        now = time.monotonic()
        while self._inbound and self._inbound[0][0] <= now:
            _, gen, data = self._inbound.popleft()
            if gen == self._run.link_gen:
                self._on_bytes(data)
        return self._inbound[0][0] if self._inbound else None

    @property
    def next_inbound(self) -> float | None:
        return self._inbound[0][0] if self._inbound else None

    def flush_rx(self) -> None:
        """Empty the receive buffer (an error, a kill)."""
        self._rx.clear()
        self._rx_lines = 0

    def drop_input(self) -> None:
        """Empty the receive buffer and what is still on the wire (a lost link)."""
        self.flush_rx()
        self._inbound.clear()

    def clear(self) -> None:
        """Forget everything received (a reboot): the buffers and the line number."""
        self.drop_input()
        self.commands.clear()
        self.last_n = 0

    def _on_bytes(self, data: bytes) -> None:
        run = self._run
        if time.monotonic() < run.booting_until or run.reboot_at is not None:
            return  # the bootloader does not listen
        # bytes come in one by one on a real UART and the firmware drains complete lines as they
        # arrive, so a chunk is taken line by line rather than dumped into the buffer at once
        for piece in data.splitlines(keepends=True):
            room = self.config.rx_buffer_bytes - len(self._rx)
            if len(piece) > room:
                self._counters["rx_overflow_bytes"] += len(piece) - max(room, 0)
                piece = piece[:max(room, 0)]
            if not piece:
                continue
            start = len(self._rx)
            self._rx += piece
            if not piece.endswith(b"\n"):
                continue
            self._rx_lines += 1
            if self.config.dialect == "marlin":
                line_start = self._rx.rfind(b"\n", 0, start) + 1
                self._emergency_parse(bytes(self._rx[line_start:]))
            self._note_in_flight()
            if not (run.blocking or run.halted):
                # a command's parse time is short next to a line's arrival, so the firmware moves
                # lines into its command buffer as they come, except while a command blocks
                self.intake()
        self._cv.notify_all()

    def _note_in_flight(self) -> None:
        in_flight = self._rx_lines + len(self.commands)
        if in_flight > self._counters["max_in_flight"]:
            self._counters["max_in_flight"] = in_flight

    def _emergency_parse(self, chunk: bytes) -> None:
        # Marlin's EMERGENCY_PARSER (Marlin/src/feature/e_parser.h) acts on M112/M108 as they
        # arrive, ahead of the queue
        for raw in chunk.split(b"\n")[:-1]:
            text = emergency_command(raw)
            if text == "M112":
                self._kill()
            elif text == "M108":
                self._run.user_continue = True

    # -- lines in ----------------------------------------------------------------------------------

    def intake(self) -> None:
        """Move complete lines from the receive buffer into the command buffer while it has room."""
        cap = self.config.bufsize if self.config.dialect == "marlin" else 1 << 30
        while len(self.commands) < cap and self._rx_lines:
            raw, _, rest = bytes(self._rx).partition(b"\n")
            self._rx[:] = rest
            self._rx_lines -= 1
            raw = raw.rstrip(b"\r")[: self.config.max_cmd_bytes - 1]
            text = raw.decode("latin-1").lstrip(" ")
            if not text:
                continue
            if self.config.dialect == "klipper":
                index = self._klipper_lines
                self._klipper_lines += 1
                self._accept(None, unframe(text), index)
                if not self._take_faults(index):
                    break
                continue
            if not self._check_marlin(self._faults.corrupt(text)):
                break

    def _check_marlin(self, text: str) -> bool:
        """Take one Marlin line; False when reading must stop (an error or a fault)."""
        if not text.startswith("N"):
            self._accept(None, text.split("*", 1)[0].strip(), -1)
            return True
        framed = check_numbered(text, self.last_n)
        if framed.error is not None:
            self._line_error(framed.error)
            return False
        self.last_n = framed.last_n
        self._accept(framed.n, framed.body, framed.n if framed.n is not None else -1)
        return self._take_faults(framed.n)

    def _take_faults(self, index: int | None) -> bool:
        """Faults tied to taking a line; False when reading must stop."""
        fault = self._faults.on_take(index)
        if fault is None:
            return True
        self._on_fault(fault)
        return False

    def _line_error(self, message: str) -> None:
        self._counters["errors"] += 1
        self._counters["resend_requests"] += 1
        self._counters["flushed_lines"] += self._rx.count(b"\n")
        self.flush_rx()
        lines = [f"Error:{message}{self.last_n}", f"Resend: {self.last_n + 1}"]
        if self.config.ok_after_resend and not self._faults.drops_resend_ok():
            lines.append("ok")
        self._emit(*lines)

    def _accept(self, n: int | None, command: str, index: int) -> None:
        self.commands.append(QueuedCommand(n, command, index))
        self.accepted.append(Accepted(n, command, self._run.elapsed_s()))
        self._counters["lines_accepted"] += 1
        self._cv.notify_all()
