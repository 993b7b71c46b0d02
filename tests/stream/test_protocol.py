"""The pure protocol core: checksums, formatting, response parsing and the LinkProtocol state machine."""

from __future__ import annotations

import re
from collections import deque
from functools import reduce

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcodemag.errors import StreamError
from gcodemag.gcode.lexer import command_word
from gcodemag.stream.link import ProtocolConfig, ProtocolFault
from gcodemag.stream.protocol import LinkProtocol
from gcodemag.stream.responses import (
    Busy,
    CommError,
    HeaterReading,
    Idle,
    Info,
    KlipperError,
    Ok,
    Other,
    PrinterError,
    Resend,
    Start,
    TemperatureReport,
    parse_response,
)
from gcodemag.stream.wire import check_line_length, checksum, command_text, format_numbered, format_plain

# -- lines ------------------------------------------------------------------------------------------


def test_checksum_known_values_computed_by_hand():
    # "N0 M110 N0": N=78 ^ '0'=48 -> 126, ^' '=32 -> 94, ^'M'=77 -> 19, ^'1'=49 -> 34, ^'1' -> 19,
    # ^'0' -> 35, ^' ' -> 3, ^'N' -> 77, ^'0' -> 125 (the value every OctoPrint log shows)
    assert checksum(b"N0 M110 N0") == 125
    # "N1 G28": 78 ^ 49 = 127, ^32 = 95, ^'G'=71 -> 24, ^'2'=50 -> 42, ^'8'=56 -> 18
    assert checksum(b"N1 G28") == 18
    assert checksum(b"") == 0


def test_format_numbered_and_plain():
    assert format_numbered(0, "M110 N0") == b"N0 M110 N0*125\n"
    assert format_numbered(1, "G28") == b"N1 G28*18\n"
    assert format_plain("G1 X1") == b"G1 X1\n"


def test_strip_comment_and_command_word():
    assert command_text("  G1 X1 Y2 ; travel\r\n") == "G1 X1 Y2"
    assert command_text("; only a comment") == ""
    assert command_word("g01 x1") == "G1"
    assert command_word("G4 P10") == "G4"
    assert command_word("M0") == "M0"
    assert command_word("SET_PIN PIN=coil VALUE=1") == "SET_PIN"
    assert command_word("") == ""


def _line_of(size: int) -> bytes:
    """A numbered M117 line exactly ``size`` bytes long without its newline."""
    for pad in range(size):
        wire = format_numbered(1, "M117 " + "a" * pad)
        if len(wire) - 1 == size:
            return wire
    raise AssertionError(size)


def test_line_length_limit_is_max_cmd_size_minus_one():
    check_line_length(_line_of(95), 96, "x")  # Marlin keeps MAX_CMD_SIZE - 1 characters
    with pytest.raises(StreamError, match="too long"):
        check_line_length(_line_of(96), 96, "x")


@given(n=st.integers(0, 10**7),
       command=st.text(st.characters(min_codepoint=32, max_codepoint=126, blacklist_characters="*;"),
                       min_size=1, max_size=60).map(str.strip).filter(bool))
def test_formatted_lines_verify_with_an_independent_parser(n, command):
    wire = format_numbered(n, command).decode()
    m = re.fullmatch(r"N(\d+) (.*)\*(\d+)\n", wire, re.S)
    assert m and int(m.group(1)) == n and m.group(2) == command
    body = wire[: wire.rindex("*")]
    assert int(m.group(3)) == reduce(lambda a, c: a ^ ord(c), body, 0)


# -- responses -------------------------------------------------------------------------------------


@pytest.mark.parametrize("text, expected", [
    ("ok", Ok(text="ok")),
    ("ok N12 P15 B3", Ok(12, 15, 3, (), "ok N12 P15 B3")),
    ("ok 12", Ok(12, None, None, (), "ok 12")),
    ("ok T:200.0 /210.0 B:60.0 /60.0 @:0 B@:0",
     Ok(None, None, None, (HeaterReading("T", 200.0, 210.0), HeaterReading("B", 60.0, 60.0)),
        "ok T:200.0 /210.0 B:60.0 /60.0 @:0 B@:0")),
    ("ok B:0.0 /0.0 T0:21.5 /0.0",
     Ok(None, None, None, (HeaterReading("B", 0.0, 0.0), HeaterReading("T0", 21.5, 0.0)),
        "ok B:0.0 /0.0 T0:21.5 /0.0")),
    ("Resend: 7", Resend(7, "Resend: 7")),
    ("Resend:7", Resend(7, "Resend:7")),
    ("rs 7", Resend(7, "rs 7")),
    ("rs N7", Resend(7, "rs N7")),
    ("Error:checksum mismatch, Last Line: 6", CommError("checksum", 6, "Error:checksum mismatch, Last Line: 6")),
    ("Error:Line Number is not Last Line Number+1, Last Line: 6",
     CommError("line_number", 6, "Error:Line Number is not Last Line Number+1, Last Line: 6")),
    ("Error:No Checksum with line number, Last Line: 6",
     CommError("no_checksum", 6, "Error:No Checksum with line number, Last Line: 6")),
    ("Error:No Line Number with checksum, Last Line: 6",
     CommError("no_checksum", 6, "Error:No Line Number with checksum, Last Line: 6")),
    ("Error:Printer halted. kill() called!", PrinterError("Error:Printer halted. kill() called!")),
    ("Error:MINTEMP triggered, system stopped! Heater_ID: 0",
     PrinterError("Error:MINTEMP triggered, system stopped! Heater_ID: 0")),
    ("!! Move out of range: 0.0 0.0 500.0 [0.0]", KlipperError("Move out of range: 0.0 0.0 500.0 [0.0]")),
    ("// Klipper state: Ready", Info("// Klipper state: Ready")),
    ("echo:busy: processing", Busy("processing", "echo:busy: processing")),
    ("busy: processing", Busy("processing", "busy: processing")),
    ("echo:busy: paused for user", Busy("paused for user", "echo:busy: paused for user")),
    ("echo:busy: paused for input", Busy("paused for input", "echo:busy: paused for input")),
    (" T:200.0 /200.0 B:60.0 /60.0 @:0 B@:0",
     TemperatureReport((HeaterReading("T", 200.0, 200.0), HeaterReading("B", 60.0, 60.0)),
                       "T:200.0 /200.0 B:60.0 /60.0 @:0 B@:0")),
    ("T:180.5 E:0 W:?", TemperatureReport((HeaterReading("T", 180.5, None),), "T:180.5 E:0 W:?")),
    ("start", Start("start")),
    ("wait", Idle("wait")),
    ('echo:Unknown command: "X1"', Info('echo:Unknown command: "X1"')),
    ("Marlin 2.1.2.1", Other("Marlin 2.1.2.1")),
    ("okay then", Other("okay then")),
])
def test_parse_response(text, expected):
    assert parse_response(text) == expected


@given(st.text(max_size=80))
def test_parse_response_never_raises(text):
    parse_response(text)


# -- the state machine -------------------------------------------------------------------------------


def ready(config=None, first_ok="ok"):
    """A protocol past its handshake; ``first_ok`` is the firmware's answer to the M110."""
    proto = LinkProtocol(config or ProtocolConfig())
    out = proto.begin(0.0)
    assert [o.data for o in out] == [b"N0 M110 N0*125\n"]
    proto.receive(first_ok, 0.0)
    assert proto.state == "handshake", "the M110's own ok must not end the handshake"
    assert [o.data for o in proto.due(0.0)] == [format_numbered(1, "M105")]
    proto.receive("ok T:20.0 /0.0 B:20.0 /0.0", 0.0)
    assert proto.state == "ready"
    return proto


def send(proto, commands, now=0.0):
    for command in commands:
        proto.submit(command, command)
    return proto.due(now)


def acked_tags(received):
    return [a.tag for a in received.acked]


def test_handshake_detects_advanced_ok_and_sizes_the_window():
    proto = ready(first_ok="ok N0 P15 B3")
    assert proto.advanced_ok and proto.window == 4
    plain = ready()
    assert not plain.advanced_ok and plain.window == 1
    no_b = ready(ProtocolConfig(use_advanced_ok=False), first_ok="ok N0 P15 B3")
    assert no_b.window == 1


def test_handshake_retries_then_gives_up():
    proto = LinkProtocol(ProtocolConfig(handshake_timeout_s=1.0, handshake_attempts=2))
    proto.begin(0.0)
    assert proto.due(0.5) == []
    again = proto.due(1.0)
    assert again and again[0].retransmission
    with pytest.raises(ProtocolFault) as fault:
        proto.due(2.0)
    assert fault.value.kind == "handshake"


def test_window_fills_and_ok_n_acks_everything_up_to_n():
    proto = ready(first_ok="ok N0 P15 B3")
    for i in range(6):
        if proto.ready_for_new():
            proto.submit(f"G1 X{i}", i)
    out = proto.due(0.0)
    assert [o.n for o in out] == [2, 3, 4, 5]
    assert not proto.ready_for_new()
    got = proto.receive("ok N4 P15 B0", 0.1)  # the oks of 2 and 3 were lost: 4 covers them
    assert acked_tags(got) == [0, 1, 2] and proto.in_flight == 1


def test_out_of_band_lines_jump_a_full_window():
    proto = ready(first_ok="ok N0 P15 B3")
    send(proto, ["G1 X1", "G1 X2", "G1 X3", "G1 X4"])
    assert proto.in_flight == 4 and not proto.ready_for_new()
    proto.submit("M104 S0", "cancel", kind="safety")
    assert proto.due(0.1) == []  # an ordinary line waits for room
    proto.submit("M5", "off", kind="safety", oob=True)
    assert [o.command for o in proto.due(0.1)] == ["M104 S0", "M5"]  # everything up to the oob line goes


def test_plain_oks_are_counted_in_order():
    proto = ready(ProtocolConfig(window=2))
    out = send(proto, ["G1 X1", "G1 X2"])
    assert len(out) == 2
    assert acked_tags(proto.receive("ok", 0.1)) == ["G1 X1"]
    assert acked_tags(proto.receive("ok", 0.1)) == ["G1 X2"]


def test_resend_rewinds_and_retransmits_in_order_then_a_barrier():
    proto = ready(ProtocolConfig(window=3, command_buffer=4))
    send(proto, ["A1", "A2", "A3"])
    proto.receive("Error:checksum mismatch, Last Line: 2", 0.1)
    note = proto.receive("Resend: 3", 0.1).note
    assert "resending from line 3" in note
    out = proto.due(0.1)
    assert [(o.n, o.retransmission) for o in out] == [(3, True), (4, True), (5, False)]
    assert out[-1].command == "M105"  # plain oks carry no number: the count is settled by a barrier


def test_echo_of_a_line_already_in_flight_is_not_resent():
    proto = ready(ProtocolConfig(window=3, command_buffer=4, resend_settle_s=0.5), first_ok="ok N0 P15 B3")
    send(proto, ["A1", "A2", "A3"])
    proto.receive("Error:checksum mismatch, Last Line: 1", 0.1)
    proto.receive("Resend: 2", 0.1)
    assert [o.n for o in proto.due(0.1)] == [2, 3, 4]
    # lines 3 and 4 were still on the wire at the error: each earns a line-number error
    proto.receive("Error:Line Number is not Last Line Number+1, Last Line: 1", 0.2)
    got = proto.receive("Resend: 2", 0.2)
    assert "not repeated" in got.note
    assert proto.due(0.2) == []
    assert acked_tags(proto.receive("ok N4 P15 B3", 0.3)) == ["A1", "A2", "A3"]
    assert proto.suppressed_resends == 1


def test_echo_whose_copy_was_flushed_is_settled_by_a_probe():
    proto = ready(ProtocolConfig(window=3, command_buffer=4, resend_settle_s=0.5), first_ok="ok N0 P15 B3")
    send(proto, ["A1", "A2", "A3"])
    proto.receive("Error:checksum mismatch, Last Line: 1", 0.1)
    proto.receive("Resend: 2", 0.1)
    proto.due(0.1)
    proto.receive("Error:Line Number is not Last Line Number+1, Last Line: 1", 0.2)
    proto.receive("Resend: 2", 0.2)
    assert proto.deadline_s() == pytest.approx(0.7)
    probe = proto.due(0.7)
    assert [o.command for o in probe] == ["M105"] and probe[0].n == 5
    # the copies were flushed: the probe is refused and the printer asks for line 2 again
    proto.receive("Error:Line Number is not Last Line Number+1, Last Line: 1", 0.8)
    assert "resending" in proto.receive("Resend: 2", 0.8).note
    assert [o.n for o in proto.due(0.8)] == [2, 3, 4, 5]


def test_resend_loop_is_a_fault():
    proto = ready(ProtocolConfig(resend_limit=3))
    send(proto, ["A1"])
    with pytest.raises(ProtocolFault) as fault:
        for i in range(3):
            proto.receive("Error:checksum mismatch, Last Line: 1", i)
            proto.receive("Resend: 2", i)
            proto.due(i)
    assert fault.value.kind == "resend_loop" and "line 2" in fault.value.message


def test_resend_of_a_line_never_sent_is_a_fault():
    proto = ready()
    send(proto, ["A1"])
    with pytest.raises(ProtocolFault) as fault:
        proto.receive("Resend: 10", 0.1)
    assert fault.value.kind == "protocol"


@pytest.mark.parametrize("text, kind", [
    ("start", "reset"),
    ("Error:Printer halted. kill() called!", "printer_error"),
    ("!! Lost communication with MCU 'mcu'", "printer_error"),
])
def test_fatal_responses(text, kind):
    proto = ready()
    send(proto, ["A1"])
    with pytest.raises(ProtocolFault) as fault:
        proto.receive(text, 0.1)
    assert fault.value.kind == kind


def test_a_failed_handshake_attempt_is_retried_once_the_link_is_quiet():
    proto = LinkProtocol(ProtocolConfig())
    proto.begin(0.0)
    proto.receive("start", 0.1)  # the board rebooted under the first attempt
    proto.receive("echo:Marlin 2.1", 0.15)
    assert proto.due(0.2) == []
    assert proto.deadline_s() == pytest.approx(0.35)
    assert [o.command for o in proto.due(0.35)] == ["M110 N0"]


def test_the_ok_after_a_resend_cannot_end_the_handshake():
    proto = LinkProtocol(ProtocolConfig())
    proto.begin(0.0)
    proto.receive("Error:checksum mismatch, Last Line: 0", 0.1)
    proto.receive("Resend: 1", 0.1)
    proto.receive("ok", 0.1)  # the resend's own: no barrier goes out for it
    assert proto.due(0.1) == []
    assert [o.command for o in proto.due(0.4)] == ["M110 N0"]
    proto.receive("ok", 0.5)
    assert [o.command for o in proto.due(0.5)] == ["M105"]
    proto.receive("ok T:20.0 /0.0", 0.5)
    assert proto.state == "ready"


def test_timeout_polls_with_a_numbered_m105_and_gives_up_after_max_timeouts():
    proto = ready(ProtocolConfig(ack_timeout_s=1.0, max_timeouts=2))
    send(proto, ["A1"], now=0.0)
    assert proto.deadline_s() == pytest.approx(1.0)
    poll = proto.due(1.0)
    assert [(o.n, o.command) for o in poll] == [(3, "M105")]
    assert proto.due(2.0)[0].command == "M105"
    with pytest.raises(ProtocolFault) as fault:
        proto.due(3.0)
    assert fault.value.kind == "timeout"


def test_the_poll_answer_is_a_barrier_for_lines_whose_ok_was_lost():
    proto = ready(ProtocolConfig(ack_timeout_s=1.0))
    send(proto, ["A1"])
    proto.due(1.0)  # the ok for A1 never came
    got = proto.receive("ok T:20.0 /0.0 B:20.0 /0.0 @:0 B@:0", 1.1)
    assert acked_tags(got) == ["A1", None] and proto.in_flight == 0


def test_busy_keepalive_moves_the_deadline():
    proto = ready(ProtocolConfig(ack_timeout_s=1.0))
    send(proto, ["G1 X100 F60"])
    proto.receive("echo:busy: processing", 0.9)
    assert proto.deadline_s() == pytest.approx(1.9)
    assert proto.due(1.5) == []


def test_a_long_command_waits_while_busy_keepalives_come():
    # Marlin (gcode/gcode.cpp host_keepalive) prints busy every M113 interval while a command blocks
    proto = ready(ProtocolConfig(ack_timeout_s=1.0, keepalive_s=2.0, keepalive_margin_s=1.0))
    send(proto, ["G28"])
    assert proto.deadline_s() == pytest.approx(3.0), "interval + margin, not the ack timeout"
    for t in (2.0, 4.0, 6.0, 8.0):
        proto.receive("echo:busy: processing", t)
        assert proto.due(t + 2.9) == [], "a busy line keeps the wait going"
    assert proto.deadline_s() == pytest.approx(11.0)
    assert proto.timeouts == 0


def test_a_long_command_is_polled_when_the_keepalives_stop():
    proto = ready(ProtocolConfig(ack_timeout_s=1.0, keepalive_s=2.0, keepalive_margin_s=1.0))
    send(proto, ["M400"])
    proto.receive("echo:busy: processing", 2.0)
    # the M400 ended, its ok was lost: no busy line after 2.0
    out = proto.due(5.0)
    assert [o.command for o in out] == ["M105"] and proto.timeouts == 1
    got = proto.receive("ok T:20.0 /0.0 B:20.0 /0.0 @:0 B@:0", 5.1)
    assert acked_tags(got) == ["M400", None] and proto.in_flight == 0


def test_a_long_command_on_a_firmware_without_keepalive_is_bounded():
    # no busy line ever: one early poll (an idle printer answers at once), then the upper bound
    proto = ready(ProtocolConfig(ack_timeout_s=1.0, keepalive_s=2.0, keepalive_margin_s=1.0,
                                 long_command_timeout_s=60.0, max_timeouts=2))
    send(proto, ["M109 S200"])
    assert proto.deadline_s() == pytest.approx(3.0)
    assert [o.command for o in proto.due(3.0)] == ["M105"]
    assert proto.deadline_s() == pytest.approx(63.0), "the poll is queued behind the heater wait"
    assert proto.due(62.0) == []
    proto.due(63.0)
    with pytest.raises(ProtocolFault) as fault:
        proto.due(123.0)
    assert fault.value.kind == "timeout"


def test_keepalive_zero_means_the_upper_bound_only():
    proto = ready(ProtocolConfig(ack_timeout_s=1.0, keepalive_s=0.0, long_command_timeout_s=30.0))
    send(proto, ["G4 S10"])
    assert proto.deadline_s() == pytest.approx(30.0)


def test_m113_sent_through_the_link_sets_the_keepalive_interval():
    proto = ready(ProtocolConfig(ack_timeout_s=1.0, keepalive_s=2.0, keepalive_margin_s=1.0))
    send(proto, ["M113 S5"])
    proto.receive("ok", 0.1)
    send(proto, ["G28"], now=0.2)
    assert proto.deadline_s() == pytest.approx(0.2 + 6.0)
    proto.receive("ok", 0.3)
    send(proto, ["M113 S200"], now=0.4)  # Marlin caps it at 60 (gcode/host/M113.cpp)
    proto.receive("ok", 0.5)
    send(proto, ["M400"], now=0.6)
    assert proto.deadline_s() == pytest.approx(0.6 + 61.0)


def test_a_short_command_keeps_the_ack_timeout():
    proto = ready(ProtocolConfig(ack_timeout_s=1.0, keepalive_s=2.0, keepalive_margin_s=1.0))
    send(proto, ["G1 X1"])
    assert proto.deadline_s() == pytest.approx(1.0)


def test_wait_means_poll_now():
    proto = ready()
    send(proto, ["A1"])
    proto.receive("wait", 0.2)
    assert proto.due(0.2)[0].command == "M105"


def _resend_line_1(proto):
    send(proto, ["A1"])
    proto.receive("Error:checksum mismatch, Last Line: 1", 0.1)
    proto.receive("Resend: 2", 0.1)


def test_marlin_1_ok_after_resend_is_not_counted():
    proto = ready()
    _resend_line_1(proto)
    got = proto.receive("ok", 0.1)  # Marlin 1.1 answers the resend request itself
    assert got.acked == () and "after the resend" in got.note
    assert [o.command for o in proto.due(0.1)] == ["A1", "M105"]
    assert acked_tags(proto.receive("ok", 0.2)) == ["A1"]
    assert acked_tags(proto.receive("ok T:20.0 /0.0", 0.2)) == [None]


def test_marlin_2_no_ok_after_resend_the_barrier_settles_the_count():
    proto = ready()
    _resend_line_1(proto)
    assert [o.command for o in proto.due(0.1)] == ["A1", "M105"]
    assert proto.receive("ok", 0.2).acked == ()  # really A1's, taken for the resend's: one too few
    assert acked_tags(proto.receive("ok T:20.0 /0.0", 0.2)) == ["A1", None]  # and settled
    assert proto.idle


def test_ok_after_resend_false_counts_every_ok():
    proto = ready(ProtocolConfig(ok_after_resend=False))
    _resend_line_1(proto)
    proto.due(0.1)
    assert acked_tags(proto.receive("ok", 0.2)) == ["A1"]


def test_advanced_ok_ignores_bare_oks():
    proto = ready(first_ok="ok N0 P15 B3")
    _resend_line_1(proto)
    assert proto.receive("ok", 0.1).acked == ()
    assert [o.command for o in proto.due(0.1)] == ["A1"]  # no barrier needed: oks name their line
    assert acked_tags(proto.receive("ok N2 P15 B3", 0.2)) == ["A1"]


def test_resync_moves_past_a_poisoned_line_with_m110_and_a_numbered_barrier():
    proto = ready()
    send(proto, ["A1", "A2"])
    proto.resync(1.0)
    proto.submit("M5", "off", kind="safety", oob=True)
    out = proto.due(1.0)
    assert [o.text for o in out] == [f"N4 M110 N4*{checksum(b'N4 M110 N4')}", f"N5 M105*{checksum(b'N5 M105')}"]
    proto.receive("ok", 1.1)  # an ok for something before the resync: ignored
    assert proto.due(1.1) == []
    proto.receive("ok T:20.0 /0.0", 1.2)
    assert [o.text.split("*")[0] for o in proto.due(1.2)] == ["N6 M5"]


def test_after_a_resync_marlin_may_ask_for_the_barrier_again():
    # the M110 ran after the barrier was read and set the number back: N6 is refused, N5 wanted
    proto = ready(first_ok="ok N0 P15 B3")
    send(proto, ["A1", "A2"])
    proto.resync(1.0)
    proto.submit("M5", "off", kind="safety", oob=True)
    proto.due(1.0)
    proto.receive("ok N4 P15 B3", 1.1)
    proto.receive("ok T:20.0 /0.0", 1.1)
    assert [o.n for o in proto.due(1.1)] == [6]
    proto.receive("Error:Line Number is not Last Line Number+1, Last Line: 4", 1.2)
    proto.receive("Resend: 5", 1.2)
    assert [o.n for o in proto.due(1.2)] == [5, 6]


def test_asking_again_for_the_handshake_barrier_is_harmless():
    # the M110 ran only after N1 M105 had been read: Marlin wants line 1 again, a poll
    proto = ready(first_ok="ok N0 P15 B3")
    send(proto, ["A1"])
    proto.receive("Error:Line Number is not Last Line Number+1, Last Line: 0", 0.1)
    proto.receive("Resend: 1", 0.1)
    assert [o.command for o in proto.due(0.1)] == ["M105", "A1"]


def test_asking_again_for_an_acknowledged_command_is_a_fault():
    proto = ready(first_ok="ok N0 P15 B3")
    send(proto, ["A1", "A2"])
    proto.receive("ok N3 P15 B3", 0.1)
    with pytest.raises(ProtocolFault, match="was it reset"):
        proto.receive("Resend: 2", 0.2)


def test_resync_resends_the_m110_when_the_old_numbering_comes_back():
    proto = ready()
    send(proto, ["A1"])
    proto.resync(1.0)
    proto.due(1.0)
    proto.receive("Error:checksum mismatch, Last Line: 1", 1.1)
    proto.receive("Resend: 2", 1.1)  # below the M110: the M110 (and barrier) go again
    assert [o.command for o in proto.due(1.1)] == ["M110 N3", "M105"]


def test_klipper_lines_go_out_bare_and_resends_are_ignored():
    proto = LinkProtocol(ProtocolConfig(dialect="klipper"))
    assert [o.data for o in proto.begin(0.0)] == [b"M110 N0\n"]
    proto.receive("ok", 0.0)
    assert [o.data for o in proto.due(0.0)] == [b"M105\n"]
    proto.receive("ok B:20.0 /0.0 T0:20.0 /0.0", 0.0)
    out = send(proto, ["G1 X1"])
    assert out[0].data == b"G1 X1\n" and out[0].n is None
    assert "ignored" in proto.receive("Resend: 1", 0.1).note
    assert acked_tags(proto.receive("ok", 0.1)) == ["G1 X1"]


def test_raw_mode_is_unnumbered_and_counted():
    proto = ready()
    proto.to_raw(0.0)
    proto.submit("M5", "off")
    out = proto.due(0.0)
    assert out[0].data == b"M5\n"
    assert acked_tags(proto.receive("ok", 0.1)) == ["off"]


def test_config_is_validated():
    with pytest.raises(StreamError, match="dialect"):
        ProtocolConfig(dialect="reprap")
    with pytest.raises(StreamError, match="window"):
        ProtocolConfig(window=0)
    with pytest.raises(StreamError, match="ack_timeout_s"):
        ProtocolConfig(ack_timeout_s=0)


def test_submit_rejects_a_line_too_long_for_its_number():
    proto = ready(ProtocolConfig(max_line_bytes=20))
    with pytest.raises(StreamError, match="too long"):
        proto.submit("G1 X1.23456 Y7.891011", None)


# -- a property: exactly once, in order, whatever the link does -------------------------------------


class MarlinModel:
    """Marlin's GCodeQueue in a few lines: RX queue, sequence and checksum checks, flush on error,
    a command buffer, oks in order (optionally ADVANCED_OK, optionally an ok after each resend)."""

    def __init__(self, bufsize: int, advanced: bool, ok_after_resend: bool) -> None:
        self.bufsize, self.advanced, self.ok_after_resend = bufsize, advanced, ok_after_resend
        self.last_n = 0
        self.rx: deque[str] = deque()
        self.ring: deque[tuple[int | None, str]] = deque()
        self.out: deque[str] = deque()
        self.accepted: list[tuple[int, str]] = []

    def intake(self) -> None:
        while self.rx and len(self.ring) < self.bufsize:
            line = self.rx.popleft()
            if not line.startswith("N"):
                self.ring.append((None, line))
                continue
            m110 = "M110" in line
            number = re.match(r"N(\d+)", line[line.find("N", line.find("M110") + 4):] if m110 else line)
            n = int(number.group(1)) if number else -1
            star = line.rfind("*")
            if n != self.last_n + 1 and not m110:
                self.error("Line Number is not Last Line Number+1")
                return
            if star < 0 or not line[star + 1:].isdigit() or \
                    int(line[star + 1:]) != checksum(line[:star].encode()):
                self.error("checksum mismatch")
                return
            self.last_n = n
            body = re.sub(r"^N\d+ ", "", line[:star])
            self.accepted.append((n, body))
            self.ring.append((int(re.match(r"N(\d+)", line).group(1)), body))

    def error(self, text: str) -> None:
        self.out.append(f"Error:{text}, Last Line: {self.last_n}")
        self.out.append(f"Resend: {self.last_n + 1}")
        if self.ok_after_resend:
            self.out.append("ok")
        self.rx.clear()

    def execute(self, lose_ok: bool) -> None:
        if not self.ring:
            return
        n, body = self.ring[0]
        if body.startswith("M110"):
            self.last_n = int(body.split("N")[1])  # set again when it runs
        if body == "M105":
            self.out.append("ok T:20.0 /0.0 B:20.0 /0.0")
        elif not lose_ok:
            if self.advanced and n is not None:
                self.out.append(f"ok N{n} P15 B{self.bufsize - len(self.ring)}")
            else:
                self.out.append("ok")
        self.ring.popleft()


def corrupt(line: str, position: int) -> str:
    position = 1 + position % (len(line) - 1)
    return line[:position] + ("5" if line[position] != "5" else "7") + line[position + 1:]


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.large_base_example, HealthCheck.data_too_large])
@given(data=st.data(), advanced=st.booleans(), ok_after_resend=st.booleans(), window=st.sampled_from([1, 3]),
       fair=st.booleans())
def test_every_line_is_taken_exactly_once_in_order(data, advanced, ok_after_resend, window, fair):
    """Whatever the link does, the printer takes an in-order, duplicate-free prefix of the file;
    when the link is fair (it does not hold data back for ever) it takes all of it."""
    lines = [f"G1 X{i}" for i in range(40)]
    proto = LinkProtocol(ProtocolConfig(window=window, ack_timeout_s=1.0, resend_settle_s=0.2,
                                        resend_limit=50, max_timeouts=50))
    printer = MarlinModel(4, advanced, ok_after_resend)
    wire: deque[str] = deque(o.data.decode().rstrip("\n") for o in proto.begin(0.0))
    back: deque[str] = deque()
    clock = 0.0
    source = iter(lines)
    draw = data.draw
    held = 0  # steps in a row the link delivered nothing while it had something
    fault = None
    acked: list[str] = []
    try:
        for _ in range(4000):
            # the wire delivers some lines, a few corrupted
            count = draw(st.integers(0, len(wire)), label="deliver")
            if fair and held >= 20:
                count = len(wire)
            held = held + 1 if (wire or back) and count == 0 else 0
            for _ in range(count):
                line = wire.popleft()
                if draw(st.integers(0, 24), label="noise") == 0:
                    line = corrupt(line, draw(st.integers(0, 200), label="where"))
                printer.rx.append(line)
            printer.intake()
            for _ in range(draw(st.integers(0, 2), label="execute")):
                printer.execute(lose_ok=draw(st.integers(0, 29), label="lose") == 0)
                printer.intake()
            if fair and held >= 20:
                while printer.ring:
                    printer.execute(lose_ok=False)
                    printer.intake()
            back.extend(printer.out)
            printer.out.clear()
            answers = len(back) if fair and held >= 20 else draw(st.integers(0, len(back)), label="answers")
            for _ in range(answers):
                acked += [a.tag for a in proto.receive(back.popleft(), clock).acked if a.tag]
            while proto.ready_for_new():
                command = next(source, None)
                if command is None:
                    break
                proto.submit(command, command)
            wire.extend(o.data.decode().rstrip("\n") for o in proto.due(clock))
            assert proto.in_flight <= proto.window + 2  # a barrier and a probe at most
            quiet = not wire and not back and not printer.rx and not printer.ring
            if quiet and proto.idle and proto.acked_n >= len(lines) and next(source, None) is None:
                break
            deadline = proto.deadline_s()
            clock = max(clock + 0.01, deadline) if quiet and deadline is not None else clock + 0.01
    except ProtocolFault as stop:
        fault = stop
    taken = [body for _, body in printer.accepted if body != "M105" and not body.startswith("M110")]
    assert taken == lines[: len(taken)], "a line was taken twice or out of order"
    if fault is None:
        assert set(acked) <= set(taken), "a line the printer never took was reported acknowledged"
    if fair:
        assert fault is None, fault
        assert taken == lines


SAFETY = ["M5", "M104 S0", "G91", "G1 Z5", "G90", "M84"]


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.large_base_example, HealthCheck.data_too_large])
@given(data=st.data(), advanced=st.booleans(), ok_after_resend=st.booleans(), window=st.sampled_from([1, 3]))
def test_after_a_resend_loop_the_safety_lines_are_taken_once_in_order(data, advanced, ok_after_resend, window):
    """The 12th file line is corrupted every time: the resend loop ends the job, the numbering is
    moved past it with M110, and the coil-off and cancel lines reach the printer once each, in order;
    no refused line is reported as acknowledged."""
    lines = [f"G1 X{i}" for i in range(30)]
    proto = LinkProtocol(ProtocolConfig(window=window, ack_timeout_s=1.0, resend_settle_s=0.2, resend_limit=4,
                                        max_timeouts=50))
    printer = MarlinModel(4, advanced, ok_after_resend)
    wire: deque[str] = deque(o.data.decode().rstrip("\n") for o in proto.begin(0.0))
    back: deque[str] = deque()
    clock, source, aborted, lost, acked = 0.0, iter(lines), False, 0, []
    draw = data.draw
    for step in range(4000):
        force = step % 20 == 19  # fairness: now and then the link and the printer catch up fully
        for _ in range(len(wire) if force else draw(st.integers(0, len(wire)), label="deliver")):
            line = wire.popleft()
            if " G1 X11*" in line:
                line = corrupt(line, draw(st.integers(0, 200), label="where"))
            printer.rx.append(line)
        printer.intake()
        for _ in range(len(printer.ring) if force else draw(st.integers(0, 2), label="execute")):
            lose = not force and lost < 3 and draw(st.integers(0, 39), label="lose") == 0
            lost += lose
            printer.execute(lose_ok=lose)
            printer.intake()
        back.extend(printer.out)
        printer.out.clear()
        try:
            for _ in range(len(back) if force else draw(st.integers(0, len(back)), label="answers")):
                acked += [a.tag for a in proto.receive(back.popleft(), clock).acked if a.tag]
            while not aborted and proto.ready_for_new():
                command = next(source, None)
                if command is None:
                    break
                proto.submit(command, command)
            outs = proto.due(clock)
        except ProtocolFault as fault:
            assert fault.kind == "resend_loop" and not aborted, fault
            aborted = True
            proto.resync(clock)
            for command in SAFETY:
                proto.submit(command, command, kind="safety", oob=command == "M5")
            outs = proto.due(clock)
        wire.extend(o.data.decode().rstrip("\n") for o in outs)
        quiet = not wire and not back and not printer.rx and not printer.ring
        if aborted and quiet and proto.idle:
            break
        deadline = proto.deadline_s()
        clock = max(clock + 0.01, deadline) if quiet and deadline is not None else clock + 0.01
    taken = [body for _, body in printer.accepted if body != "M105" and not body.startswith("M110")]
    assert aborted
    assert taken == lines[:11] + SAFETY
    assert "G1 X11" not in acked and set(acked) <= set(taken)
