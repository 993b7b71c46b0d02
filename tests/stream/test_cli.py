"""The click wrappers, run with CliRunner against the virtual printer."""

from __future__ import annotations

import click
from click.testing import CliRunner

from gcodemag.emulate import EmulatorConfig, VirtualPrinter
from gcodemag.errors import StreamError
from gcodemag.stream.cli_commands import DEFAULT_STREAM_PROFILE, StreamProfile, add_commands, stream_profile_from

from .conftest import COIL, job


def make_group(**hooks) -> click.Group:
    @click.group()
    def main() -> None:
        """test group"""

    add_commands(main, resolve_profile=lambda name: StreamProfile(COIL, ("M104 S0", "M84")), **hooks)
    return main


def test_stream_command_sends_a_file_and_logs_the_wire(tmp_path):
    gcode = tmp_path / "part.gcode"
    gcode.write_text("\n".join(job(layers=2, segments=20)) + "\n")
    log = tmp_path / "wire.log"
    with VirtualPrinter(EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01, coil_commands=COIL)) as printer:
        result = CliRunner().invoke(make_group(), ["stream", str(gcode), "--port", printer.port,
                                                   "--startup-wait", "1", "--log", str(log)])
        taken = [a.command for a in printer.accepted() if a.n and a.command != "M105"]
    assert result.exit_code == 0, (result.output, result.exception)
    assert "coil off" in result.output  # the summary (CliRunner mixes stderr in)
    assert "progress 100.0%" in result.output  # not a terminal: plain progress lines
    assert taken[0] == "G28" and taken[-1] == "M5"
    text = log.read_text()
    assert " > N2 G28*" in text and " < ok" in text  # N1 is the handshake's M105


def test_stream_command_rejects_a_too_long_line_before_opening_the_port(tmp_path):
    gcode = tmp_path / "long.gcode"
    gcode.write_text("G28\nM117 " + "x" * 120 + "\n")
    result = CliRunner().invoke(make_group(), ["stream", str(gcode), "--port", "/nonexistent/tty"])
    assert isinstance(result.exception, StreamError)
    assert result.exception.line == 2 and "too long" in str(result.exception)


def test_stream_command_pole_map_needs_the_pipeline(tmp_path):
    gcode = tmp_path / "part.gcode"
    gcode.write_text("G28\n")
    result = CliRunner().invoke(make_group(), ["stream", str(gcode), "--port", "loop://", "--pole-map", "m.toml"])
    assert isinstance(result.exception, StreamError) and "pole-map" in str(result.exception)


def test_stream_command_streams_what_the_pipeline_yields(tmp_path):
    calls = []

    def process_input(path, pole_map, profile):
        calls.append((path, pole_map, profile))
        yield from ["G28", "M3 S255", "G1 X1 E1", "M5"]

    with VirtualPrinter(EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01, coil_commands=COIL)) as printer:
        result = CliRunner().invoke(make_group(process_input=process_input),
                                    ["stream", "in.gcode", "--pole-map", "map.toml", "--port", printer.port,
                                     "--startup-wait", "1"])
        taken = [a.command for a in printer.accepted() if a.n and a.command != "M105"]
    assert result.exit_code == 0, (result.output, result.exception)
    assert calls == [("in.gcode", "map.toml", None)]
    assert taken[:4] == ["G28", "M3 S255", "G1 X1 E1", "M5"]


def test_stream_command_reports_an_abort_with_exit_2_semantics(tmp_path):
    from gcodemag.emulate import Faults

    gcode = tmp_path / "part.gcode"
    gcode.write_text("\n".join(job(layers=2, segments=20)) + "\n")
    config = EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01, coil_commands=COIL,
                            faults=Faults(reset_at_line=20))
    with VirtualPrinter(config) as printer:
        result = CliRunner().invoke(make_group(), ["stream", str(gcode), "--port", printer.port,
                                                   "--startup-wait", "1"])
    assert isinstance(result.exception, StreamError)
    assert "reset" in str(result.exception) and "last acknowledged: line" in str(result.exception)


def test_emulate_command_prints_its_port_and_writes_the_coil_log(tmp_path):
    coil_log = tmp_path / "coil.tsv"
    result = CliRunner().invoke(make_group(), ["emulate", "--run-for-s", "0.1", "--coil-log", str(coil_log),
                                               "--advanced-ok"])
    assert result.exit_code == 0, (result.output, result.exception)
    assert result.output.splitlines()[0].startswith("/dev/pts/")
    assert coil_log.read_text().splitlines()[0] == "t_s\tstate\tline\tcommand\treason\tduty_r"


def test_profile_adapter_reads_the_stream_section_and_the_coil_templates():
    from gcodemag.profiles import load_profile

    prof = stream_profile_from(load_profile("klipper"))
    assert prof.coil_commands["off"] == ("SET_PIN PIN=coil_enable VALUE=0",)
    assert prof.coil_commands["N"][-1] == "SET_PIN PIN=coil_enable VALUE={duty_r}", "templates, not rendered"
    assert (prof.dialect, prof.command_buffer, prof.max_line_bytes, prof.name) == ("klipper", 8, 4096, "klipper")
    m42 = stream_profile_from(load_profile("marlin-m42"))
    assert m42.coil_variables == {"dir_pin": 5, "enable_pin": 4}
    assert DEFAULT_STREAM_PROFILE.coil_commands["off"] == ("M5",)
