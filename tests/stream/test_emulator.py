"""The virtual printer seen through a bare pyserial connection, as a host sees it."""

from __future__ import annotations

import re
import time

import pytest
import serial

from gcodemag.emulate import EmulatorConfig, VirtualPrinter
from gcodemag.stream.wire import format_numbered

from .conftest import COIL, emulator_config


class Link:
    """A raw connection: write lines, read answers until a deadline (no sleeps)."""

    def __init__(self, printer: VirtualPrinter) -> None:
        self.ser = serial.serial_for_url(printer.port, 115200, timeout=0.05)
        self.buf = b""

    def send(self, *lines: bytes | str) -> None:
        for line in lines:
            self.ser.write(line if isinstance(line, bytes) else line.encode() + b"\n")

    def read_until(self, predicate, timeout_s: float = 2.0) -> list[str]:
        got: list[str] = []
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.buf += self.ser.read(256)
            *lines, self.buf = self.buf.split(b"\n")
            got += [line.decode() for line in lines]
            if any(predicate(line) for line in got):
                return got
        raise AssertionError(f"timed out; got {got}")

    def close(self) -> None:
        self.ser.close()


@pytest.fixture
def link_to():
    made: list[tuple[VirtualPrinter, Link]] = []

    def connect(**overrides) -> tuple[VirtualPrinter, Link]:
        printer = VirtualPrinter(emulator_config(**overrides))
        printer.start()
        link = Link(printer)
        made.append((printer, link))
        if printer.config.reset_on_open and printer.config.dialect == "marlin":
            link.read_until(lambda line: line.startswith("echo:BUFSIZE"))
        return printer, link

    yield connect
    for printer, link in made:
        link.close()
        printer.stop()


def test_opening_the_port_reboots_it(link_to):
    printer, link = link_to()
    assert printer.stats().boots == 1


def test_checksum_error_asks_for_a_resend_and_flushes(link_to):
    printer, link = link_to()
    link.send(format_numbered(0, "M110 N0"), b"N1 G28*99\n")  # wrong checksum (18 is right)
    got = link.read_until(lambda line: line.startswith("Resend"))
    at = got.index("Error:checksum mismatch, Last Line: 0")
    assert got[at + 1:at + 3] == ["Resend: 1", "ok"]  # written together, as Marlin 1.1 does


def test_marlin_2_sends_no_ok_after_a_resend(link_to):
    printer, link = link_to(ok_after_resend=False)
    link.send(format_numbered(0, "M110 N0"))
    link.read_until(lambda line: line == "ok")
    link.send(format_numbered(2, "G28"))  # line 1 skipped
    got = link.read_until(lambda line: line.startswith("Resend"))
    assert "Error:Line Number is not Last Line Number+1, Last Line: 0" in got
    link.send("M105")
    after = link.read_until(lambda line: line.startswith("ok"))
    assert after[0].startswith("ok T:"), "an ok came after the resend request"


def test_advanced_ok_and_m105_formats(link_to):
    printer, link = link_to(advanced_ok=True)
    link.send(format_numbered(0, "M110 N0"), format_numbered(1, "G1 X1"), "M105")
    got = link.read_until(lambda line: line.startswith("ok T:"))
    # B counts the command being acked as taken, and whatever was already read behind it
    assert re.fullmatch(r"ok N0 P15 B[123]", got[0]) and re.fullmatch(r"ok N1 P15 B[23]", got[1])
    assert got[-1].startswith("ok T:20.00 /0.00 B:20.00 /0.00")


def test_a_line_longer_than_the_command_buffer_is_cut_and_refused(link_to):
    printer, link = link_to()
    link.send(format_numbered(0, "M110 N0"), format_numbered(1, "M117 " + "x" * 100))
    got = link.read_until(lambda line: line.startswith("Resend"))
    assert any("Checksum" in line or "checksum" in line for line in got)


def test_busy_keepalive_while_a_command_blocks(link_to):
    printer, link = link_to(keepalive_s=0.05)
    link.send("G4 P300")
    got = link.read_until(lambda line: line == "ok")
    assert got.count("echo:busy: processing") >= 3


def test_m42_switches_at_once_but_m3_waits_for_the_moves(link_to):
    coil = {"N": ["M42 P4 S255"], "S": ["M42 P4 S128"], "off": ["M42 P4 S0"]}
    printer, link = link_to(time_scale=1.0, coil_commands=coil)
    link.send("G1 X20 F6000", "M42 P4 S255", "M400")  # a 0.2 s move, then the pin
    printer.wait_for(lambda p: len(p.executed()) >= 3, 2.0)
    log = printer.coil_log()
    executed = {e.command: e.t_s for e in printer.executed()}
    assert log[-1].state == "N" and log[-1].t_s < executed["M400"] - 0.1  # switched while moving

    synced = {"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]}
    printer2, link2 = link_to(time_scale=1.0, coil_commands=synced)
    link2.send("G1 X20 F6000", "M3 S255")
    printer2.wait_for(lambda p: p.coil_state == "N", 2.0)
    moves = printer2.executed()
    assert printer2.coil_log()[-1].t_s >= moves[0].t_s + 0.19  # after the move had finished


def test_emergency_parser_acts_on_m112_at_once(link_to):
    printer, link = link_to(time_scale=1.0)
    link.send("G1 X100 F600", "G1 X0", "M112")  # a 10 s move ahead of it
    got = link.read_until(lambda line: "kill" in line, 1.0)
    assert "Error:Printer halted. kill() called!" in got


def test_klipper_mode_acks_every_line_and_ignores_numbers(link_to):
    printer, link = link_to(dialect="klipper", coil_commands=COIL)
    link.send(b"N5 G1 X1*77\n", "G1 X2", "M105")
    got = link.read_until(lambda line: line.startswith("ok B:"))
    assert got.count("ok") == 2 and [a.command for a in printer.accepted()] == ["G1 X1", "G1 X2", "M105"]


def test_receive_buffer_overflow_is_counted(link_to):
    printer, link = link_to(time_scale=1.0, rx_buffer_bytes=64, bufsize=1)
    link.send("G4 P300", *[f"G1 X{i} F6000 ; padding padding" for i in range(6)])
    printer.wait_for(lambda p: p.stats().rx_overflow_bytes > 0, 2.0)
    assert printer.stats().rx_overflow_bytes > 0


def test_coil_log_starts_off_and_records_changes(link_to):
    printer, link = link_to()
    link.send("M3 S255", "M3 S255", "M4 S255", "M5")
    printer.wait_for(lambda p: len(p.executed()) >= 4, 2.0)
    assert [(e.state, e.reason) for e in printer.coil_log()] == [
        ("off", "boot"), ("off", "boot"), ("N", "command"), ("S", "command"), ("off", "command")]


def test_link_path_survives_a_reconnect(tmp_path):
    link_path = str(tmp_path / "ttyV")
    with VirtualPrinter(EmulatorConfig(link_path=link_path, reset_on_open=False)) as printer:
        printer.disconnect(reconnect_after_s=0.0)
        assert printer.wait_for(lambda p: p.stats().links == 2, 2.0)
        ser = serial.serial_for_url(link_path, 115200, timeout=1.0)
        ser.write(b"M105\n")
        assert ser.readline().startswith(b"ok T:")
        ser.close()
