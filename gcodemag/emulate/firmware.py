"""The virtual printer's firmware: runs commands from the command buffer, as Marlin (or Klipper) would.

A planner of ``planner_blocks`` moves, each taking the time :mod:`gcodemag.emulate.motion` gives it;
commands that wait (homing, heating, user prompts, dwell, planner sync) with busy keepalives; the
replies (``ok``, ``ADVANCED_OK``, temperatures, ``M115``); the coil-state log. Commands are read with
the project's G-code lexer (:func:`gcodemag.gcode.lexer.lex`).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

from gcodemag.emulate.config import EmulatorConfig
from gcodemag.emulate.faults import FaultInjector
from gcodemag.emulate.motion import MotionState
from gcodemag.emulate.receive import CommandQueue
from gcodemag.emulate.records import CoilLogEntry, Executed, QueuedCommand, RunState
from gcodemag.errors import ParseError
from gcodemag.gcode.lexer import lex
from gcodemag.coil import CoilTracker

__all__ = ["Firmware", "read_command"]

_MOTION = frozenset({"G0", "G1", "G2", "G3"})
_LONG_SYNC = frozenset({"G28", "G29", "G33", "G34", "G35", "G76", "M48", "M303"})
_USER_WAIT = frozenset({"M0", "M1", "M600"})
_HEAT_WAIT = frozenset({"M109", "M190", "M191", "M116"})
_SYNC_FIRST = frozenset({"M3", "M4", "M5", "M400", "G4"})  # Marlin's spindle/laser and dwell synchronize the planner
_MODES = frozenset({"G90", "G91", "M82", "M83"})
_USER_BUSY = "paused for user"


def read_command(command: str) -> tuple[str, dict[str, float]]:
    """The command's code (``"G1"``, ``"SET_PIN"``, ``""`` for none) and its numeric words.

    A firmware runs what it can read: a line the lexer refuses keeps its code if that alone reads
    (``G1 X1..2`` is a G1 without words), else it has none.
    """
    try:
        words = lex(command)
    except ParseError:
        head = command.split(None, 1)[0] if command.strip() else ""
        try:
            return lex(head).code or "", {}
        except ParseError:
            return "", {}
    return words.code or "", {letter: float(text) for letter, text in words.words.items() if text}


def _unknown_to_marlin(code: str) -> bool:
    # Marlin answers "Unknown command" for anything but G/M/T and a number (gcode.cpp, process_parsed_command)
    return not code or code[0] not in "GMT" or not code[1:2].isdigit()


class Firmware:
    """Runs commands; every method runs under the printer's lock ``cv``.

    Parameters
    ----------
    emit : callable
        Sends response lines to the host.
    kill : callable
        M112: halt the printer.
    reconnect_due : callable
        Brings the link back up if a reconnect is due (waiting must not hold that up).
    """

    def __init__(self, config: EmulatorConfig, run: RunState, counters: dict[str, int], faults: FaultInjector,
                 queue: CommandQueue, cv: threading.Condition, emit: Callable[..., None],
                 kill: Callable[[], None], reconnect_due: Callable[[], None]) -> None:
        self.config = config
        self._run = run
        self._counters = counters
        self._faults = faults
        self._queue = queue
        self._cv = cv
        self._emit = emit
        self._kill = kill
        self._reconnect_due = reconnect_due
        self._blocks: deque[float] = deque()  # planner blocks: the monotonic time each one ends
        self.motion = MotionState(config.dialect)
        self._temps = {"T": [20.0, 0.0], "B": [20.0, 0.0]}  # heater: [current, target] degC
        self._keepalive_s = config.keepalive_s
        self.coil = CoilTracker(config.coil_commands, config.coil_variables)
        self.executed: list[Executed] = []
        self.lost_oks: list[Executed] = []
        self.coil_log: list[CoilLogEntry] = [CoilLogEntry(0.0, "off", None, "", "boot")]

    def boot(self) -> None:
        """State after a reboot: planner empty, absolute modes, keepalive interval and coil at boot."""
        self._blocks.clear()
        self.motion.reset_modes()
        self._keepalive_s = self.config.keepalive_s
        self.coil = CoilTracker(self.config.coil_commands, self.config.coil_variables)
        self.coil_log.append(CoilLogEntry(self._run.elapsed_s(), "off", None, "", "boot"))

    def halt(self) -> None:
        """M112 or a kill: the planner is dropped."""
        self._blocks.clear()

    # -- waiting -----------------------------------------------------------------------------------

    def wait_until(self, end: float, epoch: int, busy: str | None = "processing") -> bool:
        """Let time pass until ``end`` with keepalives; False if rebooted or stopped meanwhile.

        With ``busy`` set the command blocks (planner full, homing, heating, user prompt): no new
        lines are read meanwhile and keepalives go out every ``keepalive_s`` (Marlin's M113
        host_keepalive, gcode.cpp).
        """
        run = self._run
        next_ka = time.monotonic() + self._keepalive_s if self._keepalive_s else None
        run.blocking = busy is not None
        try:
            while True:
                inbound = self._queue.deliver()
                if run.stopping or epoch != run.epoch or run.killed:
                    return False
                now = time.monotonic()
                if busy == _USER_BUSY and run.user_continue:
                    run.user_continue = False
                    return True
                if now >= end:
                    return True
                if busy and next_ka is not None and now >= next_ka:
                    self._emit(f"echo:busy: {busy}")
                    self._counters["keepalives"] += 1
                    next_ka += self._keepalive_s
                wake = end if next_ka is None or not busy else min(end, next_ka)
                timers = [t for t in (run.reboot_at, run.reconnect_at, inbound) if t is not None]
                if timers:
                    wake = min(wake, min(timers))
                self._cv.wait(max(0.0, wake - now))
                if run.reboot_at is not None and time.monotonic() >= run.reboot_at:
                    return False
                self._reconnect_due()
        finally:
            run.blocking = False

    def _sync(self, epoch: int) -> bool:
        end = self._blocks[-1] if self._blocks else time.monotonic()
        ok = self.wait_until(end, epoch)
        self._expire_blocks()
        return ok

    def _expire_blocks(self) -> None:
        now = time.monotonic()
        while self._blocks and self._blocks[0] <= now:
            self._blocks.popleft()

    def _plan(self, duration_s: float, epoch: int) -> bool:
        self._expire_blocks()
        while len(self._blocks) >= self.config.planner_blocks:
            if not self.wait_until(self._blocks[0], epoch):
                return False
            self._expire_blocks()
        start = max(time.monotonic(), self._blocks[-1] if self._blocks else 0.0)
        self._blocks.append(start + duration_s * self.config.time_scale)
        return True

    # -- running -----------------------------------------------------------------------------------

    def execute(self, cmd: QueuedCommand, epoch: int) -> None:
        """Run one command and answer it (unless a reboot, a kill or a stop cuts it short)."""
        config = self.config
        if config.parse_s > 0:
            if not self.wait_until(time.monotonic() + config.parse_s, epoch, busy=None):
                return
        code, numbers = read_command(cmd.command)
        if code in _SYNC_FIRST and not self._sync(epoch):
            return
        if not self._run_code(cmd, code, numbers, epoch):
            return
        reply_ok = code != "M105"  # the temperature report is the ok
        if code == "M105":
            self._emit(self._temperature_ok())
        self.executed.append(Executed(cmd.n, cmd.command, self._run.elapsed_s()))
        self._log_coil(cmd)
        error = self._faults.error_after(cmd.index, config.dialect)
        if error is not None:
            text, halts = error
            self._emit(text)
            if halts:
                self._run.killed = True
                return
        if reply_ok:
            self._ok(cmd)

    def _run_code(self, cmd: QueuedCommand, code: str, numbers: dict[str, float], epoch: int) -> bool:
        """The command's effect; False when it was cut short (nothing more is to happen)."""
        config = self.config
        if code in _MOTION:
            return self._plan(self.motion.move_time_s(code, numbers), epoch)
        if code == "G4":
            dwell_s = numbers.get("P", 0.0) / 1000.0 + numbers.get("S", 0.0)
            return self.wait_until(time.monotonic() + dwell_s, epoch)
        if code in _LONG_SYNC:
            if not (self._sync(epoch) and self.wait_until(time.monotonic() + config.home_s, epoch)):
                return False
            if code == "G28":
                self.motion.home()
        elif code in _HEAT_WAIT:
            if "S" in numbers or "R" in numbers:
                self._temps["B" if code == "M190" else "T"][1] = numbers.get("S", numbers.get("R", 0.0))
            if not self.wait_until(time.monotonic() + config.heat_s, epoch):
                return False
            for value in self._temps.values():
                value[0] = value[1] if value[1] > 0 else 20.0
        elif code in _USER_WAIT:
            if not self._sync(epoch):
                return False
            self._run.user_continue = False
            return self.wait_until(time.monotonic() + config.user_wait_s, epoch, busy=_USER_BUSY)
        elif code in ("M104", "M140"):
            target = numbers.get("S", 0.0)
            self._temps["T" if code == "M104" else "B"] = [target if target > 0 else 20.0, target]
        elif code in _MODES:
            self.motion.modes.command(code)
        elif code == "G92":
            self.motion.set_position(numbers)
        elif code == "M110" and config.dialect == "marlin":
            if "N" in numbers:
                self._queue.last_n = int(numbers["N"])  # Marlin sets it again when the M110 runs
        elif code == "M113" and "S" in numbers:
            self._keepalive_s = numbers["S"] or None
        elif code == "M112":
            self._kill()
            return False
        elif code == "M115":
            self._emit("FIRMWARE_NAME:gcodemag virtual printer PROTOCOL_VERSION:1.0",
                       f"Cap:ADVANCED_OK:{int(config.advanced_ok)}")
        elif code != "M105" and config.dialect == "marlin" and _unknown_to_marlin(code):
            self._emit(f'echo:Unknown command: "{cmd.command}"')
        return True

    def _log_coil(self, cmd: QueuedCommand) -> None:
        state = self.coil.feed(cmd.command)
        last = self.coil_log[-1]
        if state is not None and (state, self.coil.duty_r) != (last.state, last.duty_r):
            self.coil_log.append(CoilLogEntry(self._run.elapsed_s(), state, cmd.n, cmd.command,
                                           duty_r=self.coil.duty_r))

    def _ok(self, cmd: QueuedCommand) -> None:
        if self._faults.loses_ok(cmd.index):
            self._counters["oks_lost"] += 1
            self.lost_oks.append(Executed(cmd.n, cmd.command, self._run.elapsed_s()))
            return
        self._counters["oks_sent"] += 1
        config = self.config
        if config.dialect == "marlin" and config.advanced_ok:
            self._expire_blocks()
            planner_free = max(0, config.planner_blocks - 1 - len(self._blocks))
            number = f" N{cmd.n}" if cmd.n is not None else ""
            self._emit(f"ok{number} P{planner_free} B{config.bufsize - len(self._queue.commands)}")
        else:
            self._emit("ok")

    def _temperature_ok(self) -> str:
        (t_now, t_set), (b_now, b_set) = self._temps["T"], self._temps["B"]
        if self.config.dialect == "klipper":
            return f"ok B:{b_now:.1f} /{b_set:.1f} T0:{t_now:.1f} /{t_set:.1f}"
        return f"ok T:{t_now:.2f} /{t_set:.2f} B:{b_now:.2f} /{b_set:.2f} @:0 B@:0"
