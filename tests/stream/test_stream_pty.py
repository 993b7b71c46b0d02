"""Streaming through a real pty (pyserial on one end, the virtual printer on the other)."""

from __future__ import annotations

import os
import re
import signal
import threading

import pytest

from gcodemag.emulate import Faults
from gcodemag.errors import StreamError
from gcodemag.stream.link import ProtocolConfig
from gcodemag.stream.source import scan
from gcodemag.stream.streamer import Streamer

from .conftest import COIL, FAST, commands, delivered, executed_count, job, stream_config, stream_to, when

FAULTS = Faults(corrupt_rate=0.03, lost_ok_rate=0.02, resend_without_ok_rate=0.3)


def coil_states(printer) -> list[str]:
    return [event.state for event in printer.coil_log()]


def _max_unacked_after_handshake(wire: str) -> int:
    """Most lines sent and not yet answered with an ok, from the end of the handshake on."""
    outstanding, worst, started = 0, 0, False
    for line in wire.splitlines():
        fields = re.match(r"^\S+\s+\S+ (.) (.*)$", line)
        if fields is None:
            continue
        arrow, text = fields.groups()
        if not started:
            started = arrow == "<" and text.startswith("ok T:")
            continue
        if arrow == ">":
            outstanding += 1
            worst = max(worst, outstanding)
        elif arrow == "<" and text.startswith("ok"):
            outstanding -= 1
    return worst


def _max_unacked_advanced(wire: str) -> int:
    """From an ADVANCED_OK wire log: most numbered lines sent beyond the last ``ok N``, counted from
    the end of the handshake (whose N1 M105 barrier is answered by ``ok T:``, without a number)."""
    sent, acked, worst, started = 1, 1, 0, False
    for line in wire.splitlines():
        fields = re.match(r"^\S+\s+\S+ (.) (.*)$", line)
        if fields is None:
            continue
        arrow, text = fields.groups()
        if not started:
            started = arrow == "<" and text.startswith("ok T:")
            continue
        if arrow == ">" and text.startswith("N"):
            sent = max(sent, int(text[1:].split(" ", 1)[0]))
            worst = max(worst, sent - acked)
        elif arrow == "<" and text.startswith("ok N"):
            acked = max(acked, int(text[4:].split(" ", 1)[0]))
    return worst


# -- delivery --------------------------------------------------------------------------------------


def test_ping_pong_delivers_every_line_once_in_order(make_printer):
    printer = make_printer()
    lines = job()
    run = stream_to(printer, lines)
    assert run.result.completed and run.result.aborted is None
    assert delivered(printer) == commands(lines)
    assert run.result.lines_acked == len(commands(lines))
    # one line in flight; a poll joins it only if a stall of the loaded test machine set one off
    assert _max_unacked_after_handshake(run.wire) == (1 if run.result.timeouts == 0 else 2)
    assert printer.stats().max_in_flight <= 2  # the handshake sends M110 and its M105 together
    assert printer.coil_state == "off"
    assert {"N", "S"} <= set(coil_states(printer)) and coil_states(printer)[-1] == "off"


@pytest.mark.parametrize("name, emulator, streamer", [
    ("ping-pong, ok after resend", dict(ok_after_resend=True), dict()),
    ("ping-pong, no ok after resend", dict(ok_after_resend=False), dict()),
    ("ADVANCED_OK", dict(advanced_ok=True), dict()),
    ("ADVANCED_OK, lines on the wire at errors", dict(advanced_ok=True, wire_delay_s=0.001,
                                                     link_delay_s=0.0005), dict()),
    ("plain window of 4", dict(wire_delay_s=0.0005), dict(window=4)),
])
@pytest.mark.parametrize("seed", [1, 2])
def test_faults_every_line_exactly_once_in_order(make_printer, name, emulator, streamer, seed):
    printer = make_printer(faults=FAULTS, seed=seed, parse_s=0.0001, **emulator)
    lines = job(layers=6, segments=50)
    run = stream_to(printer, lines, **streamer)
    stats = printer.stats()
    assert run.result.completed, (name, run.result.aborted, run.messages[-5:])
    assert stats.corrupted > 0 and stats.oks_lost > 0, "the faults did not happen"
    assert delivered(printer) == commands(lines), name
    assert stats.rx_overflow_bytes == 0
    assert run.result.resend_requests >= stats.corrupted
    assert printer.coil_state == "off"


def test_corruption_at_five_percent_advanced_ok(make_printer):
    printer = make_printer(faults=Faults(corrupt_rate=0.05, lost_ok_rate=0.01), advanced_ok=True, seed=7)
    lines = job(layers=8, segments=60)
    run = stream_to(printer, lines)
    assert run.result.completed
    assert delivered(printer) == commands(lines)
    assert run.result.resends >= printer.stats().corrupted


@pytest.mark.parametrize("bufsize, rx_bytes", [(4, 128), (8, 1024)])
def test_advanced_ok_window_is_sized_from_b_and_honoured(make_printer, bufsize, rx_bytes):
    # a 2 ms round trip keeps lines in flight long enough for the window to fill
    printer = make_printer(advanced_ok=True, bufsize=bufsize, rx_buffer_bytes=rx_bytes, link_delay_s=0.002,
                           parse_s=0.0003)
    lines = job(layers=3, segments=60)
    run = stream_to(printer, lines)
    assert run.result.completed and run.result.advanced_ok
    assert run.result.window == bufsize
    seen = printer.stats().max_in_flight
    assert seen <= bufsize, f"the printer held {seen} lines, B allows {bufsize}"
    assert _max_unacked_advanced(run.wire) == bufsize, "the window was not filled"
    assert printer.stats().rx_overflow_bytes == 0
    assert delivered(printer) == commands(lines)


def test_plain_window_is_configurable_and_capped_by_the_command_buffer(make_printer):
    printer = make_printer(link_delay_s=0.002)
    lines = job(layers=2, segments=40)
    run = stream_to(printer, lines, window=3)
    assert run.result.completed and run.result.window == 3
    assert printer.stats().max_in_flight == 3
    with pytest.raises(StreamError, match="window"):
        ProtocolConfig(window=5, command_buffer=4)


def test_lost_ok_recovers_through_the_m105_poll(make_printer):
    printer = make_printer(faults=Faults(lose_ok_lines=frozenset({12, 40})))
    lines = job(layers=2, segments=30)
    run = stream_to(printer, lines)
    assert run.result.completed
    assert run.result.timeouts >= 2
    assert any(a.command == "M105" for a in printer.accepted())
    assert delivered(printer) == commands(lines)


def test_lost_ok_of_the_last_line_under_advanced_ok(make_printer):
    lines = job(layers=1, segments=10)
    last = len(commands(lines)) + 1  # file lines start at N2: N1 is the handshake's M105
    printer = make_printer(advanced_ok=True, faults=Faults(lose_ok_lines=frozenset({last})))
    run = stream_to(printer, lines)
    assert run.result.completed and run.result.timeouts >= 1
    assert delivered(printer) == commands(lines)


# -- timeouts, long commands, keepalive ------------------------------------------------------------


def _polls_while_in_flight(wire: str, marker: str) -> int:
    """M105 polls sent after the line containing ``marker`` and before the next ok (plain mode)."""
    polls, inside = 0, False
    for line in wire.splitlines():
        fields = re.match(r"^\S+\s+\S+ (.) (.*)$", line)
        if fields is None:
            continue
        arrow, text = fields.groups()
        if arrow == ">" and marker in text:
            inside = True
        elif inside and arrow == ">" and " M105*" in text:
            polls += 1
        elif inside and arrow == "<" and text.startswith("ok"):
            return polls
    return polls


def test_long_commands_are_exempt_from_the_ack_timeout(make_printer):
    printer = make_printer(keepalive_s=None, home_s=0.6)
    lines = ["G28", "G4 P600", "M400", "G1 X1 F600"]
    run = stream_to(printer, lines, ack_timeout_s=0.2)
    assert run.result.completed
    assert _polls_while_in_flight(run.wire, " G28*") == 0
    assert _polls_while_in_flight(run.wire, " G4 P600*") == 0
    assert delivered(printer) == commands(lines)


def test_busy_keepalive_extends_the_deadline(make_printer):
    # moves of 0.5 s each on a 1-block planner: every G1 blocks longer than the ack timeout
    printer = make_printer(time_scale=1.0, planner_blocks=1, keepalive_s=0.05)
    lines = [f"G1 X{20 * (i % 2)} F2400" for i in range(4)]
    run = stream_to(printer, lines, ack_timeout_s=0.3)
    assert run.result.completed
    assert printer.stats().keepalives >= 6
    assert run.result.timeouts == 0


def test_without_keepalive_a_blocking_move_is_polled_but_the_job_goes_on(make_printer):
    printer = make_printer(time_scale=1.0, planner_blocks=1, keepalive_s=None)
    lines = [f"G1 X{10 * (i % 2)} F2400" for i in range(4)]
    run = stream_to(printer, lines, ack_timeout_s=0.15)
    assert run.result.completed
    assert run.result.timeouts > 0
    assert delivered(printer) == commands(lines)


def test_unresponsive_printer_aborts_after_the_polls(make_printer):
    printer = make_printer(faults=Faults(hang_at_line=20))
    lines = job(layers=2, segments=30)
    run = stream_to(printer, lines, ack_timeout_s=0.1, max_timeouts=3, safety_timeout_s=0.5)
    assert not run.result.completed
    assert "stopped answering" in run.result.aborted
    assert run.result.coil_off_confirmed is False
    assert any("NOT acknowledged" in m for m in run.messages)


# -- safety ---------------------------------------------------------------------------------------


SAFETY_TAIL = ["M5", "M5", "M104 S0", "M140 S0", "M107", "G91", "G1 Z5 F600", "G90", "M84"]  # coil off, script


def _assert_stopped_safely(printer, run, lines):
    log = printer.coil_log()
    assert any(e.state in ("N", "S") for e in log), "the coil was never on: the test proves nothing"
    assert log[-1].state == "off"
    assert run.result.coil_off_confirmed is True
    assert run.result.coil_state == "off"
    assert run.result.last_acked_line is not None and run.result.last_acked_layer is not None
    taken = delivered(printer)
    assert taken[-len(SAFETY_TAIL):] == SAFETY_TAIL
    file_part = taken[:-len(SAFETY_TAIL)]
    expected = commands(lines)
    assert file_part == expected[:len(file_part)], "file lines out of order or repeated"
    assert len(file_part) < len(expected), "the job was not stopped early"


def test_cancel_from_another_thread_leaves_the_coil_off(make_printer):
    printer = make_printer(advanced_ok=True)
    lines = job(layers=8, segments=60)
    run = stream_to(printer, lines,
                    on_start=lambda s: when(printer, executed_count(120), lambda: s.cancel("user cancel")))
    assert run.result.aborted == "user cancel"
    _assert_stopped_safely(printer, run, lines)
    assert any("last acknowledged: line" in m and "layer" in m for m in run.messages)


def test_sigint_cancels_safely(make_printer):
    printer = make_printer()
    lines = job(layers=8, segments=60)
    run = stream_to(printer, lines, in_thread=False, install_signal_handlers=True,
                    on_start=lambda s: when(printer, executed_count(100),
                                            lambda: os.kill(os.getpid(), signal.SIGINT)))
    assert run.result.aborted == "interrupted by SIGINT"
    _assert_stopped_safely(printer, run, lines)


def test_sigterm_cancels_safely(make_printer):
    printer = make_printer(advanced_ok=True)
    lines = job(layers=8, segments=60)
    run = stream_to(printer, lines, in_thread=False, install_signal_handlers=True,
                    on_start=lambda s: when(printer, executed_count(100),
                                            lambda: os.kill(os.getpid(), signal.SIGTERM)))
    assert run.result.aborted == "interrupted by SIGTERM"
    _assert_stopped_safely(printer, run, lines)


def test_keyboard_interrupt_without_handlers_still_stops_safely(make_printer):
    # no handler installed: Python raises KeyboardInterrupt wherever the main thread is
    printer = make_printer()
    lines = job(layers=8, segments=60)
    run = stream_to(printer, lines, in_thread=False, install_signal_handlers=False,
                    on_start=lambda s: when(printer, executed_count(100),
                                            lambda: os.kill(os.getpid(), signal.SIGINT)))
    assert run.result.aborted == "interrupted (KeyboardInterrupt)"
    _assert_stopped_safely(printer, run, lines)


def test_the_library_streamer_leaves_signals_and_the_terminal_alone(make_printer):
    # a notebook's Streamer: run on the main thread, it installs no handler of its own (the
    # command's are in gcodemag.cli.terminal)
    printer = make_printer()
    lines = job(layers=3, segments=40)
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1, signal.SIGHUP)}
    during: dict = {}

    def look(streamer):
        when(printer, executed_count(40), lambda: during.update({s: signal.getsignal(s) for s in before}))

    run = stream_to(printer, lines, in_thread=False, on_start=look)
    assert run.result.completed
    assert during == before


def test_cancel_with_a_full_buffer_sends_the_coil_off_at_once(make_printer):
    # slow moves keep the 4-slot buffer full: the coil-off must not wait for the window
    printer = make_printer(advanced_ok=True, time_scale=1.0, planner_blocks=2, keepalive_s=0.05)
    lines = ["M3 S255"] + [f"G1 X{5 * (i % 2)} F3000" for i in range(40)]
    holder = {}

    def cancel_when_full(streamer):
        holder["s"] = streamer
        when(printer, executed_count(10), lambda: streamer.cancel("stop now"))

    run = stream_to(printer, lines, on_start=cancel_when_full)
    assert run.result.aborted == "stop now"
    assert printer.coil_log()[-1].state == "off" and run.result.coil_off_confirmed
    # the coil-off went out with the window (4) full or all but full (an ok may have been read in
    # the same wake-up as the cancel), without waiting for room
    assert _in_flight_when_sent(run.wire, " M5*") >= 3


def _in_flight_when_sent(wire: str, marker: str) -> int:
    """From an ADVANCED_OK wire log: lines unacknowledged when the line containing marker was sent."""
    sent, acked = 1, 1  # N1 is the handshake's barrier, answered before the job starts
    for line in wire.splitlines():
        fields = re.match(r"^\S+\s+\S+ (.) (.*)$", line)
        if fields is None:
            continue
        arrow, text = fields.groups()
        if arrow == ">" and text.startswith("N") and not text.startswith(("N0 ", "N1 ")):
            number = int(text[1:].split(" ", 1)[0])
            if marker in text:
                return sent - acked
            sent = max(sent, number)
        elif arrow == "<" and text.startswith("ok N"):
            acked = max(acked, int(text[4:].split(" ", 1)[0]))
    raise AssertionError(f"{marker!r} was never sent")


def test_emergency_stop_sends_m112_after_the_coil_off(make_printer):
    printer = make_printer(advanced_ok=True)
    lines = job(layers=6, segments=60)
    run = stream_to(printer, lines, emergency_stop=True,
                    on_start=lambda s: when(printer, executed_count(80), lambda: s.cancel("emergency")))
    assert run.result.coil_off_confirmed
    assert printer.coil_log()[-1].state == "off"
    assert "> M112" in run.wire
    assert "M104 S0" not in delivered(printer), "the cancel script is replaced by M112"


def test_resend_loop_aborts_safely_with_the_coil_off(make_printer):
    printer = make_printer(faults=Faults(corrupt_lines=frozenset({30})))
    lines = job(layers=3, segments=40)
    run = stream_to(printer, lines)
    assert "resend loop" in run.result.aborted
    assert printer.coil_log()[-1].state == "off"
    assert run.result.coil_off_confirmed
    # the numbering was moved past the poisoned line with M110 before the coil-off went out
    numbers = [a for a in printer.accepted() if a.command.startswith("M110 N") and a.n and a.n > 0]
    assert numbers, "no M110 resync"
    taken = delivered(printer)
    file_part = taken[:-len(SAFETY_TAIL)]
    assert taken[-len(SAFETY_TAIL):] == SAFETY_TAIL
    # N30 is the 29th file line (N1 is the handshake's); a poll, if load set one off, comes earlier
    assert file_part == commands(lines)[:len(file_part)] and len(file_part) <= 28
    assert len(file_part) == 28 or run.result.timeouts > 0


def test_resend_loop_advanced_ok(make_printer):
    printer = make_printer(advanced_ok=True, faults=Faults(corrupt_lines=frozenset({50})))
    lines = job(layers=3, segments=40)
    run = stream_to(printer, lines)
    assert "resend loop" in run.result.aborted
    assert run.result.coil_off_confirmed and printer.coil_log()[-1].state == "off"
    assert delivered(printer)[-len(SAFETY_TAIL):] == SAFETY_TAIL


def test_printer_reset_mid_print_aborts_the_job(make_printer):
    printer = make_printer(faults=Faults(reset_at_line=60))
    lines = job(layers=4, segments=40)
    run = stream_to(printer, lines)
    assert "reset" in run.result.aborted
    assert printer.stats().boots == 2  # once for the open, once mid-print
    assert printer.coil_log()[-1].state == "off"
    # after the reboot the coil-off and cancel script go out unnumbered
    raw = [a.command for a in printer.accepted() if a.n is None and a.command != "M105"]
    assert raw[: len(SAFETY_TAIL)] == SAFETY_TAIL
    assert run.result.coil_off_confirmed
    assert run.result.last_acked_line is not None and run.result.last_acked_line < 80


def test_disconnect_then_reconnect_switches_the_coil_off(make_printer, tmp_path):
    # a USB device coming back at its by-id path; the board does not reset on open here, so the
    # coil can only be off because the streamer switched it off
    link = str(tmp_path / "ttyVirtual")
    printer = make_printer(link_path=link, reset_on_open=False,
                           faults=Faults(disconnect_at_line=70, reconnect_after_s=0.2))
    lines = job(layers=4, segments=40)
    run = stream_to(printer, lines, startup_wait_s=0)
    assert "link lost" in run.result.aborted
    assert any(m.startswith("reconnected") for m in run.messages)
    log = printer.coil_log()
    assert log[-1].state == "off" and log[-1].reason == "command"
    assert printer.stats().boots == 0
    assert run.result.coil_off_confirmed


def test_permanent_disconnect_is_reported_honestly(make_printer):
    printer = make_printer(faults=Faults(disconnect_at_line=70))
    lines = job(layers=4, segments=40)
    run = stream_to(printer, lines, reconnect_timeout_s=0.3)
    assert "link lost" in run.result.aborted
    assert run.result.coil_off_confirmed is False
    assert run.result.coil_state == "unknown"
    assert any("could not reach the printer" in m for m in run.messages)


def test_printer_error_aborts_safely(make_printer):
    printer = make_printer(faults=Faults(error_at_line=50, error_text="Error:MINTEMP triggered, heater 0"))
    lines = job(layers=4, segments=40)
    run = stream_to(printer, lines)
    assert "MINTEMP" in run.result.aborted
    _assert_stopped_safely(printer, run, lines)


def _assert_paused_once_in_layer_0(printer, run, lines):
    assert run.result.completed
    assert any(m.startswith("paused after line") for m in run.messages)
    assert any(m.startswith("resumed; coil N restored") for m in run.messages)
    states = coil_states(printer)
    # boot, boot on open, N (layer 0), off (pause), N (resume), off (end of layer 0), S, ...
    assert states[2:6] == ["N", "off", "N", "off"]
    file_lines = delivered(printer)
    paused = file_lines.index("M5")
    assert file_lines[paused + 1] == "M3 S255"  # restored before the file goes on
    assert file_lines[:paused] + file_lines[paused + 2:] == commands(lines)


def test_pause_and_resume_by_signal_switch_the_coil_off_and_back(make_printer):
    printer = make_printer(advanced_ok=True)
    lines = job(layers=4, segments=60)

    def pause_then_resume(streamer):
        def act():
            os.kill(os.getpid(), signal.SIGUSR1)
            # resume once the printer has switched the coil off for the pause
            printer.wait_for(lambda p: p.coil_log()[-1].state == "off", 5.0)
            os.kill(os.getpid(), signal.SIGUSR2)

        when(printer, executed_count(30), act)

    run = stream_to(printer, lines, in_thread=False, install_signal_handlers=True, on_start=pause_then_resume)
    _assert_paused_once_in_layer_0(printer, run, lines)


def test_pause_and_resume_from_another_thread(make_printer):
    printer = make_printer()
    lines = job(layers=3, segments=60)

    def control(streamer):
        def act():
            streamer.pause()
            printer.wait_for(lambda p: p.coil_log()[-1].state == "off", 5.0)
            streamer.resume()

        when(printer, executed_count(30), act)

    run = stream_to(printer, lines, on_start=control)
    _assert_paused_once_in_layer_0(printer, run, lines)


def test_a_file_ending_with_the_coil_on_is_switched_off(make_printer):
    printer = make_printer()
    lines = job(layers=1, segments=5, end_off=False)
    run = stream_to(printer, lines)
    assert run.result.completed and run.result.coil_state == "off"
    assert printer.coil_log()[-1].state == "off"
    assert any("ends with the coil N" in m for m in run.messages)


def test_parenthesis_comments_stay_on_the_host(make_printer):
    # "( )" comments are comments: nothing of them reaches the printer, and the coil lines they
    # annotate still switch the coil
    printer = make_printer()
    lines = ["(part: bar)", "G28 (home)", "M3 S255 (coil N)", "G1 X1 (edge) Y2 E0.1 F1800", "M5 (coil off)"]
    run = stream_to(printer, lines)
    assert run.result.completed
    assert delivered(printer) == ["G28", "M3 S255", "G1 X1 Y2 E0.1 F1800", "M5"]
    assert [e.state for e in printer.coil_log() if e.reason == "command"] == ["N", "off"]


# -- dialects, input errors, handshake -------------------------------------------------------------


def test_klipper_dialect(make_printer):
    coil = {"N": ["SET_PIN PIN=coil_dir VALUE=1", "SET_PIN PIN=coil VALUE=1"],
            "S": ["SET_PIN PIN=coil_dir VALUE=0", "SET_PIN PIN=coil VALUE=1"],
            "off": ["SET_PIN PIN=coil VALUE=0"]}
    printer = make_printer(dialect="klipper", coil_commands=coil)
    lines = ["G28", "SET_PIN PIN=coil_dir VALUE=1", "SET_PIN PIN=coil VALUE=1"] + \
        [f"G1 X{i % 9} F3000" for i in range(60)] + ["SET_PIN PIN=coil VALUE=0"]
    run = stream_to(printer, lines, dialect="klipper", coil=coil, cancel_script=["M104 S0"])
    assert run.result.completed
    taken = [a.command for a in printer.accepted() if a.command != "M105"]
    assert taken == ["M110 N0"] + lines
    assert all(a.n is None for a in printer.accepted()), "Klipper lines go out bare"
    assert [e.state for e in printer.coil_log()][-2:] == ["N", "off"]


def test_klipper_error_aborts_with_the_coil_off(make_printer):
    coil = {"N": ["SET_PIN PIN=coil VALUE=1"], "S": ["SET_PIN PIN=coil VALUE=-1"],
            "off": ["SET_PIN PIN=coil VALUE=0"]}
    # Klipper refuses the 32nd file line with "!! Move out of range" and acks it anyway
    printer = make_printer(dialect="klipper", coil_commands=coil, faults=Faults(error_at_line=32))
    lines = ["SET_PIN PIN=coil VALUE=1"] + [f"G1 X{i % 9} F3000" for i in range(60)]
    run = stream_to(printer, lines, dialect="klipper", coil=coil, cancel_script=["M104 S0"])
    assert "Move out of range" in run.result.aborted
    assert printer.coil_log()[-1].state == "off"
    assert run.result.coil_off_confirmed
    assert [a.command for a in printer.accepted()][-2:] == ["SET_PIN PIN=coil VALUE=0", "M104 S0"]


def test_too_long_line_is_found_before_streaming():
    lines = ["G1 X1", "M117 " + "x" * 100, "G1 X2"]
    with pytest.raises(StreamError) as err:
        scan(lines, max_line_bytes=96, file="part.gcode")
    assert err.value.line == 2 and err.value.file == "part.gcode"
    assert "too long" in str(err.value)


def test_too_long_line_from_a_generator_aborts_safely(make_printer):
    printer = make_printer()
    lines = ["M3 S255"] + [f"G1 X{i}" for i in range(10)] + ["M117 " + "y" * 100] + ["G1 X0"]
    run = stream_to(printer, (line for line in lines))
    assert "too long" in run.result.aborted and "line 12" in run.result.aborted
    assert printer.coil_log()[-1].state == "off" and run.result.coil_off_confirmed


def test_no_answer_to_the_handshake_raises(make_printer):
    printer = make_printer(faults=Faults(hang_at_line=0))
    streamer = Streamer(stream_config(printer.port, **{**FAST, "handshake_attempts": 2}),
                        coil_commands=COIL)
    with pytest.raises(StreamError, match="does not answer"):
        streamer.run(["G1 X1"])


def test_unopenable_port_raises():
    with pytest.raises(StreamError, match="cannot open"):
        Streamer(stream_config("/nonexistent/ttyUSB9", **FAST), coil_commands=COIL).run(["G1 X1"])


def test_opening_the_port_waits_for_the_boot_banner(make_printer):
    printer = make_printer(boot_delay_s=0.15)
    run = stream_to(printer, ["G1 X1"])
    assert run.result.completed
    assert printer.stats().boots == 1
    # the handshake went out after "start", so nothing was lost to the bootloader
    assert run.wire.index("< start") < run.wire.index("> N0 M110 N0*125")
    assert run.wire.count("> N0 M110") == 1


def test_wire_log_has_timestamps_both_directions_and_events(make_printer):
    printer = make_printer(faults=Faults(corrupt_lines=frozenset()), advanced_ok=True)
    run = stream_to(printer, ["G28", "G1 X1 ; c", "M5"])
    first = run.wire.splitlines()[0].split()
    assert first[0][:4].isdigit() and "T" in first[0] and float(first[1]) >= 0
    assert "> N2 G28*" in run.wire and "< ok N2 P" in run.wire and " # " in run.wire


def test_progress_reports_layer_coil_and_an_eta(make_printer):
    printer = make_printer(link_delay_s=0.001)
    lines = job(layers=4, segments=40)
    total = sum(len(line) + 1 for line in lines)
    remaining = lambda index: float(len(lines) - index)  # noqa: E731 - a stand-in for the simulator
    run = stream_to(printer, lines, streamer_options=dict(total_bytes=total, time_remaining_s=remaining),
                    progress_interval_s=0.01)
    reports = [p for p in run.progress if p.line is not None]
    assert reports and reports[-1].state == "done" and reports[-1].percent == pytest.approx(100.0)
    assert {p.layer for p in reports} >= {1, 2, 3}
    assert {p.coil for p in reports} >= {"N", "S"}
    assert all(p.eta_source == "simulator" for p in reports)
    mid = reports[len(reports) // 2]
    assert mid.eta_s == pytest.approx(len(lines) - (mid.line - 1))


def test_byte_proportional_eta_is_labelled(make_printer):
    printer = make_printer(link_delay_s=0.001)
    lines = job(layers=2, segments=40)
    run = stream_to(printer, lines, streamer_options=dict(total_bytes=sum(len(x) + 1 for x in lines)),
                    progress_interval_s=0.01)
    reports = [p for p in run.progress if p.line is not None and p.state == "streaming"]
    assert reports and all(p.eta_source == "bytes" for p in reports)


def test_streamer_runs_once():
    streamer = Streamer(stream_config("/nonexistent", **FAST), coil_commands=COIL)
    with pytest.raises(StreamError):
        streamer.run([])
    with pytest.raises(StreamError, match="runs once"):
        streamer.run([])


def test_threads_are_gone_after_a_run(make_printer):
    before = {t.name for t in threading.enumerate()}
    printer = make_printer()
    stream_to(printer, ["G1 X1"])
    lingering = [t.name for t in threading.enumerate() if t.name.startswith("gcodemag-")]
    assert not lingering, lingering
    del before


# -- other transports and controls ------------------------------------------------------------------


def test_keys_on_a_terminal_pause_resume_and_cancel(make_printer, monkeypatch):
    # stdin is a real pty here: the streamer puts it in cbreak mode and reads single keys
    import io as _io
    import sys
    import termios

    master, slave = os.openpty()
    saved = termios.tcgetattr(slave)
    monkeypatch.setattr(sys, "stdin", _io.TextIOWrapper(_io.FileIO(slave, "rb", closefd=False)))
    printer = make_printer(advanced_ok=True)
    lines = job(layers=6, segments=60)

    def keys(streamer):
        def act():
            os.write(master, b"p")
            printer.wait_for(lambda p: p.coil_log()[-1].state == "off", 5.0)
            os.write(master, b"r")
            printer.wait_for(lambda p: len(p.executed()) > 200, 5.0)
            os.write(master, b"c")

        when(printer, executed_count(30), act)

    try:
        run = stream_to(printer, lines, keyboard=True, on_start=keys)
        assert termios.tcgetattr(slave) == saved, "the terminal mode was not restored"
    finally:
        os.close(master)
        os.close(slave)
    assert run.result.aborted == "cancelled from the keyboard" and run.result.cancelled
    paused = [m for m in run.messages if m.startswith("paused after")]
    assert len(paused) == 1
    # the key lands wherever the job is by then (under load, later): the resume restores what the
    # pause found, N or S at its duty, or nothing when the coil was off
    was = paused[0].rsplit("(was ", 1)[1].rstrip(")")
    restored = [m for m in run.messages if m.startswith("resumed")]
    assert restored == (["resumed"] if was == "off" else [m for m in restored
                                                          if m.startswith(f"resumed; coil {was} restored at duty ")])
    assert len(restored) == 1
    assert printer.coil_log()[-1].state == "off" and run.result.coil_off_confirmed


def test_second_cancel_hurries_the_safety_sequence(make_printer):
    # the printer stops answering at line 40, so the coil-off is never acknowledged
    printer = make_printer(advanced_ok=True, faults=Faults(hang_at_line=40))
    lines = job(layers=4, segments=60)

    def cancel_twice(streamer):
        when(printer, lambda p: any(a.n == 40 for a in p.accepted()),
             lambda: (streamer.cancel("first"), streamer.cancel("second")))

    run = stream_to(printer, lines, safety_timeout_s=5.0, on_start=cancel_twice)
    assert run.result.aborted == "first"
    assert run.result.duration_s < 3.0, "the second cancel did not cut the wait short"
    assert any("second cancel" in m for m in run.messages)
    assert run.wire.count("> M5\n") >= 1  # the raw coil-off went out before leaving
    assert run.result.coil_off_confirmed is False


def test_socket_url_through_a_tcp_bridge_to_the_pty(make_printer):
    # a network serial bridge (ser2net-like): pyserial's socket:// on one side, the pty on the other
    import selectors
    import socket

    printer = make_printer(advanced_ok=True, reset_on_open=False)
    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    stop_r, stop_w = os.pipe()

    def bridge():
        conn, _ = server.accept()
        pty = os.open(printer.port, os.O_RDWR | os.O_NOCTTY)
        import tty as _tty
        _tty.setraw(pty)
        sel = selectors.DefaultSelector()
        sel.register(conn, selectors.EVENT_READ)
        sel.register(pty, selectors.EVENT_READ)
        sel.register(stop_r, selectors.EVENT_READ)
        try:
            while True:
                for key, _ in sel.select():
                    if key.fileobj == stop_r:
                        return
                    if key.fileobj is conn:
                        data = conn.recv(4096)
                        if not data:
                            return
                        os.write(pty, data)
                    else:
                        conn.sendall(os.read(pty, 4096))
        finally:
            conn.close()
            os.close(pty)

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    lines = job(layers=2, segments=40)
    try:
        run = stream_to(printer, lines, startup_wait_s=0, port=f"socket://127.0.0.1:{port}")
    finally:
        os.write(stop_w, b"x")
        thread.join(2.0)
        server.close()
        os.close(stop_r)
        os.close(stop_w)
    assert run.result.completed and run.result.advanced_ok
    assert "socket://" in run.wire.splitlines()[0]
    assert delivered(printer) == commands(lines)


def test_dtr_can_be_set_before_opening(make_printer):
    printer = make_printer()
    run = stream_to(printer, ["G1 X1"], dtr=False)
    assert run.result.completed
