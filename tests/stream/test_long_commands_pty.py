"""Long commands (M400, G28, G4, M109...) through a real pty: a lost ``ok`` is found through the busy
keepalive, never waited for forever, and the coil ends off.

Marlin prints ``echo:busy: processing`` every M113 interval while a command blocks (gcode/gcode.cpp,
``GcodeSuite::host_keepalive``); the streamer polls with M105 once none has come for an interval plus a
margin. The timings here are scaled down (keepalive 0.05 s) so that each run stays short; none is
measured, they only bound the runs.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gcodemag.emulate import Faults
from gcodemag.profiles import load_profile
from gcodemag.stream.profile import stream_profile_from

from .conftest import commands, delivered, stream_to

SAMPLES = Path(__file__).resolve().parents[2] / "samples"
M42 = stream_profile_from(load_profile("marlin-m42"))
#: Scaled-down keepalive: the emulator's busy interval and the streamer's idea of it. The upper bound
#: for a firmware without keepalive stays at its default (120 s) unless a test says otherwise: a lost
#: ok must be found through the keepalive rule, not through that bound.
KEEPALIVE = dict(keepalive_s=0.05, keepalive_margin_s=0.15)


def m42_printer(make_printer, **overrides):
    base = dict(coil_commands=M42.coil_commands, coil_variables=M42.coil_variables, keepalive_s=0.05)
    base.update(overrides)
    return make_printer(**base)


def m42_stream(printer, lines, **config):
    return stream_to(printer, lines, coil=M42.coil_commands, cancel_script=M42.cancel_script,
                     streamer_options=dict(coil_variables=M42.coil_variables), **{**KEEPALIVE, **config})


def m42_job(layers: int = 4, segments: int = 12) -> list[str]:
    """Every switch starts with M400, as the marlin-m42 profile writes it."""
    prof = load_profile("marlin-m42")
    lines = ["G28", "G90", "M83"]
    for layer in range(layers):
        lines.append(f"G1 Z{0.2 * (layer + 1):.2f} F600")
        for i in range(segments):
            if i % 4 == 0:
                lines += [f"{c} ; gcodemag" for c in prof.coil_commands("N" if (i // 4 + layer) % 2 else "S")]
            lines.append(f"G1 X{10 + i * 0.5:.2f} Y10 E0.02 F1800")
        lines += list(prof.coil_commands("off"))
    return lines


def _assert_complete_and_off(printer, run, lines):
    assert run.result.completed, (run.result.aborted, run.messages[-5:])
    assert delivered(printer) == commands(lines), "every line delivered once, in order"
    log = printer.coil_log()
    assert any(e.state in ("N", "S") for e in log), "the coil was never on: the test proves nothing"
    assert log[-1].state == "off" and run.result.coil_state == "off"


def test_issue_11_reproducer_lost_ok_after_m400_on_marlin_m42(make_printer):
    # issue 11 item 2: the bar sample processed for marlin-m42, lost-ok rate 0.02, seed 3; before the
    # fix the stream hung for ever on an M400 whose ok was lost, with the coil on
    from gcodemag.api import process_iter

    lines = list(process_iter(str(SAMPLES / "prusaslicer_bar.gcode"), str(SAMPLES / "bar-snns.toml"),
                              profile="marlin-m42"))
    printer = m42_printer(make_printer, faults=Faults(lost_ok_rate=0.02), seed=3)
    run = m42_stream(printer, lines, deadline_s=120.0)
    lost_long = [c.command for c in printer.lost_oks() if c.command.split()[0] == "M400"]
    assert lost_long, "no M400 lost its ok: the reproducer does not reproduce"
    _assert_complete_and_off(printer, run, lines)
    assert run.result.timeouts >= len(printer.lost_oks())
    assert run.result.coil_report == "coil off, acknowledged"


def test_lost_ok_of_one_m400_is_recovered_by_a_poll(make_printer):
    lines = m42_job(layers=2)
    m400 = [i for i, c in enumerate(commands(lines)) if c == "M400"][2] + 2  # N2 is the first file line
    printer = m42_printer(make_printer, faults=Faults(lose_ok_lines=frozenset({m400})))
    run = m42_stream(printer, lines)
    assert [c.n for c in printer.lost_oks()] == [m400]
    _assert_complete_and_off(printer, run, lines)
    assert run.result.timeouts == 1


def test_busy_lines_keep_a_long_command_waiting(make_printer):
    # a 0.6 s dwell with busy lines every 0.05 s: far longer than keepalive + margin, never polled
    printer = make_printer(keepalive_s=0.05)
    lines = ["G4 P600", "G1 X1 F600"]
    run = stream_to(printer, lines, **KEEPALIVE)
    assert run.result.completed
    assert printer.stats().keepalives >= 6
    assert run.result.timeouts == 0, "polled although busy lines came"


def test_lost_ok_after_busy_lines_is_polled(make_printer):
    printer = make_printer(keepalive_s=0.05, faults=Faults(lose_ok_lines=frozenset({2})))
    lines = ["G4 P300", "G1 X1 F600"]
    run = stream_to(printer, lines, **KEEPALIVE)
    assert run.result.completed and run.result.timeouts == 1
    assert printer.stats().keepalives >= 2
    assert delivered(printer) == commands(lines)


def test_firmware_without_keepalive_long_dwell_is_not_aborted(make_printer):
    # no busy line at all: one early poll goes unanswered (it waits behind the dwell), then the
    # upper bound applies and the dwell ends well within it
    printer = make_printer(keepalive_s=None)
    lines = ["G4 P500", "G1 X1 F600"]
    run = stream_to(printer, lines, **{**KEEPALIVE, "max_timeouts": 1, "long_command_timeout_s": 1.0})
    assert run.result.completed, run.result.aborted
    assert run.result.timeouts == 1
    assert delivered(printer) == commands(lines)


def test_hung_firmware_without_keepalive_is_given_up_with_the_coil_off_unconfirmed(make_printer):
    # the printer stops answering while an M400 is in flight and never sends busy: the wait is
    # bounded, and the summary does not claim the coil is off
    lines = m42_job(layers=2)
    m400 = [i for i, c in enumerate(commands(lines)) if c == "M400"][2] + 2
    printer = m42_printer(make_printer, keepalive_s=None, faults=Faults(hang_at_line=m400))
    run = m42_stream(printer, lines, max_timeouts=2, long_command_timeout_s=0.3, safety_timeout_s=0.5)
    assert not run.result.completed and "stopped answering" in run.result.aborted
    assert run.result.coil_off_confirmed is False
    assert run.result.coil_report.startswith("coil-off sent, not acknowledged")
    assert "coil off, acknowledged" not in run.result.coil_report


@settings(max_examples=8, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rate=st.sampled_from([0.02, 0.05, 0.1, 0.2]), seed=st.integers(0, 10_000),
       advanced_ok=st.booleans(), window=st.sampled_from([1, 4]))
def test_any_lost_oks_complete_once_in_order_with_the_coil_off(make_printer, rate, seed, advanced_ok, window):
    # seeded and derandomized: the same 8 cases on every run
    lines = m42_job(layers=3)
    printer = m42_printer(make_printer, faults=Faults(lost_ok_rate=rate), seed=seed, advanced_ok=advanced_ok)
    try:
        run = m42_stream(printer, lines, deadline_s=30.0, window=window)
        _assert_complete_and_off(printer, run, lines)
        if not advanced_ok and window == 1:  # otherwise a later ok or one poll covers several
            assert run.result.timeouts >= len(printer.lost_oks())
    finally:
        printer.stop()


@pytest.mark.parametrize("seed", [3, 11])
def test_lost_oks_with_corruption_on_marlin_m42(make_printer, seed):
    lines = m42_job(layers=3)
    printer = m42_printer(make_printer, faults=Faults(lost_ok_rate=0.05, corrupt_rate=0.03), seed=seed)
    run = m42_stream(printer, lines, deadline_s=30.0)
    _assert_complete_and_off(printer, run, lines)
