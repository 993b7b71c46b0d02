"""The click wrappers, run with CliRunner against the virtual printer."""

from __future__ import annotations

import click
from click.testing import CliRunner

from gcodemag.cli.stream import add_commands
from gcodemag.emulate import EmulatorConfig, VirtualPrinter
from gcodemag.errors import StreamError
from gcodemag.stream.profile import DEFAULT_STREAM_PROFILE, StreamProfile, stream_profile_from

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


# -- a file with no coil command for the profile is refused (issue 10, item 5) ----------------------

SAMPLES = __import__("pathlib").Path(__file__).resolve().parents[2] / "samples"


def _real_cli(args):
    from gcodemag.cli import main

    return CliRunner().invoke(main, args)


def _untouched_printer():
    # opening the port would reboot it (DTR): boots stays 0 only if the port was never opened
    return VirtualPrinter(EmulatorConfig(time_scale=0, boot_delay_s=0.01, coil_commands=COIL))


def test_an_unprocessed_file_is_refused_with_a_next_step_and_nothing_sent():
    with _untouched_printer() as printer:
        result = _real_cli(["stream", str(SAMPLES / "prusaslicer_bar.gcode"), "--port", printer.port,
                            "--startup-wait", "0"])
        assert printer.stats().boots == 0 and printer.accepted() == [], "the port was opened"
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1, lines
    assert "has no coil-on command for profile sandraw-s180" in lines[0]  # the default profile
    assert "prusaslicer_bar.mag.gcode" in lines[0] and "--pole-map" in lines[0]
    assert "--allow-no-coil" in lines[0]


def test_a_file_processed_for_another_profile_names_the_header_profile(tmp_path):
    from gcodemag.api import process_iter

    processed = tmp_path / "bar.mag.gcode"
    processed.write_text("".join(process_iter(str(SAMPLES / "prusaslicer_bar.gcode"),
                                              str(SAMPLES / "bar-snns.toml"), profile="sandraw-s180")))
    with _untouched_printer() as printer:
        result = _real_cli(["stream", str(processed), "--profile", "marlin-m42", "--port", printer.port])
        assert printer.stats().boots == 0 and printer.accepted() == []
    assert result.exit_code == 2, result.output
    assert "processed for profile sandraw-s180" in result.output
    assert "--profile sandraw-s180" in result.output


def test_a_file_with_only_coil_off_is_refused_too(tmp_path):
    gcode = tmp_path / "end.gcode"
    gcode.write_text("G28\nG1 X1 E1\nM5\n")
    result = CliRunner().invoke(make_group(), ["stream", str(gcode), "--port", "/nonexistent/tty"])
    assert isinstance(result.exception, StreamError)
    assert "no coil-on command" in str(result.exception)


def test_allow_no_coil_sends_it_anyway(tmp_path):
    gcode = tmp_path / "plain.gcode"
    gcode.write_text("G28\nG1 X1 E1\nG1 X2 E1\n")
    with VirtualPrinter(EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01, coil_commands=COIL)) as printer:
        result = CliRunner().invoke(make_group(), ["stream", str(gcode), "--port", printer.port,
                                                   "--startup-wait", "1", "--allow-no-coil"])
        taken = [a.command for a in printer.accepted() if a.n and a.command != "M105"]
    assert result.exit_code == 0, (result.output, result.exception)
    assert taken == ["G28", "G1 X1 E1", "G1 X2 E1"]


def test_a_duty_rendered_coil_command_counts(tmp_path):
    # M3 S153 (thermal guard) is a coil-on command of the templated profile: not refused
    gcode = tmp_path / "guard.gcode"
    gcode.write_text("G28\nM3 S153 ; gcodemag\nG1 X1 E1\nM5 ; gcodemag\n")
    templated = StreamProfile({"N": ["M3 S{duty}"], "S": ["M4 S{duty}"], "off": ["M5"]}, ("M84",))

    @click.group()
    def main() -> None:
        """test group"""

    add_commands(main, resolve_profile=lambda name: templated)
    with VirtualPrinter(EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01,
                                       coil_commands=templated.coil_commands)) as printer:
        result = CliRunner().invoke(main, ["stream", str(gcode), "--port", printer.port, "--startup-wait", "1"])
        log = printer.coil_log()
    assert result.exit_code == 0, (result.output, result.exception)
    assert [(e.state, round(e.duty_r, 2)) for e in log if e.reason == "command"] == [("N", 0.6), ("off", 0.0)]


# -- the summary says what is known about the coil (issue 11, streaming truthfulness) -------------


def test_after_a_firmware_halt_the_summary_does_not_claim_the_coil_is_off(tmp_path):
    from gcodemag.emulate import Faults

    gcode = tmp_path / "part.gcode"
    gcode.write_text("\n".join(job(layers=2, segments=20)) + "\n")
    # "Error:Printer halted. kill() called!" after line 15: the firmware answers nothing any more
    config = EmulatorConfig(time_scale=0, home_s=0.01, boot_delay_s=0.01, coil_commands=COIL,
                            faults=Faults(error_at_line=15))
    with VirtualPrinter(config) as printer:
        result = CliRunner().invoke(make_group(), ["stream", str(gcode), "--port", printer.port,
                                                   "--startup-wait", "1", "--ack-timeout", "0.1",
                                                   "--max-timeouts", "1"])
    assert isinstance(result.exception, StreamError) and "halted" in str(result.exception)
    summary = [line for line in result.output.splitlines() if line.startswith("lines sent")]
    assert summary and summary[0].endswith("coil-off sent, not acknowledged (last acknowledged coil state: N)")
    assert "coil off, acknowledged" not in result.output


# -- without --profile, a processed file streams with the profile its header names --------------


def test_without_profile_the_header_profile_is_used(tmp_path):
    from gcodemag.api import process_iter
    from gcodemag.profiles import load_profile

    processed = tmp_path / "bar.mag.gcode"
    processed.write_text("".join(process_iter(str(SAMPLES / "prusaslicer_bar.gcode"),
                                              str(SAMPLES / "bar-snns.toml"), profile="marlin-m42")))
    m42 = stream_profile_from(load_profile("marlin-m42"))
    config = EmulatorConfig(time_scale=0, home_s=0.01, heat_s=0.01, boot_delay_s=0.01,
                            coil_commands=m42.coil_commands, coil_variables=m42.coil_variables)
    with VirtualPrinter(config) as printer:
        result = _real_cli(["stream", str(processed), "--port", printer.port, "--startup-wait", "1"])
        switched = [e.state for e in printer.coil_log() if e.reason == "command"]
    assert result.exit_code == 0, result.output
    assert f"profile marlin-m42 (named in the header of {processed})" in result.output
    # the M42 pin sequences were recognised as the coil commands they are: both poles, then off
    assert {"N", "S"} <= set(switched) and switched[-1] == "off"


def test_a_header_profile_that_cannot_be_loaded_asks_for_profile(tmp_path):
    gcode = tmp_path / "elsewhere.mag.gcode"
    gcode.write_text("; gcodemag-processed by gcodemag 0.1.0; map m.toml; profile no-such-printer\n"
                     "G28\nM3 S255\nG1 X1 E1\nM5\n")
    with _untouched_printer() as printer:
        result = _real_cli(["stream", str(gcode), "--port", printer.port, "--startup-wait", "0"])
        assert printer.stats().boots == 0, "the port was opened"
    assert result.exit_code == 2, result.output
    assert "header names profile no-such-printer" in result.output and "--profile" in result.output


def test_stream_help_says_where_the_default_profile_comes_from():
    result = _real_cli(["stream", "--help"])
    assert result.exit_code == 0
    assert "header" in " ".join(result.output.split()).split("--profile", 1)[1].split("--pole-map", 1)[0]
