"""Progress rendering: a bar on a terminal, log lines elsewhere."""

from __future__ import annotations

import io

from gcodemag.stream.progress import Progress, ProgressPrinter, format_bar, format_duration, format_status
from gcodemag.stream.responses import HeaterReading


def snapshot(**overrides) -> Progress:
    values = dict(state="streaming", lines_sent=500, lines_acked=480, bytes_done=4200, total_bytes=10000,
                  percent=42.0, line=1234, layer=12, z_mm=2.4, coil="N", eta_s=754.0, eta_source="simulator",
                  elapsed_s=62.0, resend_requests=0, timeouts=0)
    values.update(overrides)
    return Progress(**values)


def test_format_duration():
    assert format_duration(0) == "0:00:00"
    assert format_duration(3725.4) == "1:02:05"
    assert format_duration(None) == "--:--"


def test_bar_shows_percent_layer_coil_and_labelled_eta():
    """(layer=12 is the 0-based index: shown as layer 13, numbered from 1 as in the slicer)"""
    bar = format_bar(snapshot(), width=10)
    assert bar.startswith("[####------]   42.0%")
    assert "layer 13 (Z 2.4)" in bar and "coil N" in bar and "ETA 0:12:34 (simulated)" in bar
    assert "ETA 0:12:34 (by bytes)" in format_bar(snapshot(eta_source="bytes"))
    assert "?" in format_bar(snapshot(percent=None))
    assert "PAUSED" in format_bar(snapshot(state="paused", coil="off"))
    assert "T 200/210" in format_bar(snapshot(temperatures=(HeaterReading("T", 200.0, 210.0),)))


def test_status_line_for_logs():
    line = format_status(snapshot(resend_requests=3, timeouts=1))
    assert line.startswith("progress 42.0%") and "resends 3 timeouts 1" in line and "elapsed 0:01:02" in line


def test_printer_draws_in_place_on_a_terminal():
    out = io.StringIO()
    printer = ProgressPrinter(out, tty=True)
    printer(snapshot())
    printer(snapshot(percent=43.0))
    printer(snapshot(state="done", percent=100.0))
    text = out.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and "100.0%" in text


def test_printer_writes_spaced_lines_without_a_terminal():
    out = io.StringIO()
    printer = ProgressPrinter(out, tty=False, log_interval_s=3600)
    printer(snapshot())
    printer(snapshot(percent=43.0))  # too soon: skipped
    printer(snapshot(state="paused"))  # a state change always prints
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and "PAUSED" in lines[1] and "\r" not in out.getvalue()
