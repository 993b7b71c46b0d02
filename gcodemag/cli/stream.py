"""The ``gcodemag stream`` and ``gcodemag emulate`` commands, as thin click wrappers.

:mod:`gcodemag.cli` calls :func:`add_commands` with its group; everything else lives in the Python
API (:mod:`gcodemag.stream.streamer`, :mod:`gcodemag.emulate`); signals and keys are mapped to the
streamer's requests by :mod:`gcodemag.cli.terminal`. Exit codes: 0 the job completed, 2 it stopped
on an error (the message says why and where), 130 it was cancelled (Ctrl-C, SIGTERM, key).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import threading
from collections.abc import Callable, Iterable
from pathlib import Path

import click

from gcodemag.errors import ProfileError, StreamError
from gcodemag.coil import CoilTracker
from gcodemag.stream.profile import DEFAULT_STREAM_PROFILE, StreamProfile, stream_profile_from

from .exitcodes import INTERRUPTED

__all__ = ["add_commands"]


def _default_resolve_profile(name: str | None) -> StreamProfile:
    try:
        from gcodemag.profiles import load_profile
    except ImportError:
        if name is not None:
            raise StreamError("profiles are not available in this installation") from None
        return DEFAULT_STREAM_PROFILE
    return stream_profile_from(load_profile(name))


def add_commands(group: click.Group, *,
                 resolve_profile: Callable[[str | None], StreamProfile] | None = None,
                 process_input: Callable[[str, str, str | None], Iterable[str]] | None = None,
                 estimate_time: Callable[[str, str | None], Callable[[int], float] | None] | None = None,
                 describe_placement: Callable[[str, str | None, str | None], str | None] | None = None
                 ) -> None:
    """Add ``stream`` and ``emulate`` to ``group``.

    Parameters
    ----------
    group : click.Group
    resolve_profile : callable, optional
        ``resolve_profile(name_or_path_or_None) -> StreamProfile``; default: load it with
        :func:`gcodemag.profiles.load_profile` and :func:`stream_profile_from`.
    process_input : callable, optional
        ``process_input(input_path, pole_map_path, profile_name) -> iterable of lines``: the
        ``process`` pipeline as a generator, for ``stream INPUT --pole-map MAP``.
    estimate_time : callable, optional
        ``estimate_time(input_path, profile_name) -> time_remaining_s or None`` where
        ``time_remaining_s(line_index) -> float`` gives the simulated time after a 0-based input line.
    describe_placement : callable, optional
        ``describe_placement(input_path, pole_map_path, profile_name) -> line or None``: where a
        part-frame map is placed (printed before streaming).
    """
    resolve = resolve_profile or _default_resolve_profile
    _add_stream(group, resolve, process_input, estimate_time, describe_placement)
    _add_emulate(group, resolve)


def _add_stream(group, resolve, process_input, estimate_time, describe_placement) -> None:
    @group.command("stream")
    @click.argument("input", metavar="INPUT")
    @click.option("--port", required=True, metavar="PORT",
                  help="Device path or pyserial URL (socket://host:port, rfc2217://host:port, loop://).")
    @click.option("--baud", type=int, default=115200, show_default=True, help="Baud rate.")
    @click.option("--profile", default=None, metavar="NAME|PATH",
                  help="Printer profile [the one named in INPUT's gcodemag-processed header; "
                       "sandraw-s180 without a header, or with --pole-map].")
    @click.option("--pole-map", "pole_map", default=None, metavar="MAP",
                  help="Process INPUT with this pole map first, as `process` does (into a temporary "
                       "file, then streamed with its progress and ETA).")
    @click.option("--dialect", type=click.Choice(["marlin", "klipper"]), default=None,
                  help="Host protocol [from the profile].")
    @click.option("--window", type=click.IntRange(min=1), default=1, show_default=True,
                  help="Lines in flight when the firmware reports no ADVANCED_OK (1 = ping-pong).")
    @click.option("--no-advanced-ok", is_flag=True, help="Do not size the window from ADVANCED_OK's B.")
    @click.option("--ack-timeout", "ack_timeout_s", type=click.FloatRange(min=0.05), default=5.0,
                  show_default=True, metavar="S", help="Poll with M105 after this long without an ok.")
    @click.option("--keepalive", "keepalive_s", type=click.FloatRange(min=0, max=60), default=2.0,
                  show_default=True, metavar="S",
                  help="The firmware's busy keepalive interval (Marlin M113; 0: it sends none). A long "
                       "command (G28, M400, M109, G4...) is polled when no busy line came for this plus "
                       "--keepalive-margin.")
    @click.option("--keepalive-margin", "keepalive_margin_s", type=click.FloatRange(min=0), default=2.0,
                  show_default=True, metavar="S", help="Slack on the keepalive interval.")
    @click.option("--long-command-timeout", "long_command_timeout_s", type=click.FloatRange(min=1),
                  default=120.0, show_default=True, metavar="S",
                  help="Firmware that has sent no busy line: after an unanswered poll, poll a long "
                       "command this often (--max-timeouts of them end the job).")
    @click.option("--allow-no-coil", is_flag=True,
                  help="Send INPUT even though it holds no coil-on command for the profile.")
    @click.option("--max-timeouts", type=click.IntRange(min=1), default=6, show_default=True,
                  help="Unanswered polls before the printer counts as unresponsive.")
    @click.option("--dtr/--no-dtr", default=None, help="Set DTR on open [pyserial's default: on].")
    @click.option("--startup-wait", "startup_wait_s", type=click.FloatRange(min=0), default=3.0,
                  show_default=True, metavar="S", help="Wait this long for the board's 'start' after opening.")
    @click.option("--m112", "emergency_stop", is_flag=True,
                  help="On cancel or error send M112 after the coil-off (the printer then needs a reset).")
    @click.option("--log", "log_path", default=None, metavar="FILE",
                  help="Record everything sent and received, time-stamped.")
    @click.option("--no-keys", is_flag=True, help="Ignore the keyboard (p pause, r resume, c cancel).")
    def stream_command(input, port, baud, profile, pole_map, dialect, window, no_advanced_ok, ack_timeout_s,
                       keepalive_s, keepalive_margin_s, long_command_timeout_s, allow_no_coil,
                       max_timeouts, dtr, startup_wait_s, emergency_stop, log_path, no_keys):
        """Send INPUT to the printer on PORT, keeping the coil safe.

        Ctrl-C, SIGTERM or 'c' stop the job: the coil goes off at once, then the profile's cancel
        script. SIGUSR1 or 'p' pause (coil off), SIGUSR2 or 'r' resume (coil restored).

        Without --profile, a file that `process` wrote is streamed with the profile its header
        names (the coil commands it holds are that profile's).
        """
        from gcodemag.files.inputs import readable_path
        from gcodemag.files.outputs import Outputs
        from gcodemag.stream.config import StreamConfig
        from gcodemag.stream.link import ProtocolConfig
        from gcodemag.stream.source import scan
        from_header = profile is None and pole_map is None and input != "-"
        prof = None if from_header else resolve(profile)
        # the log is written as the job runs: it may not be an input, and its folder must exist
        Outputs({"input": input, "pole map": pole_map, "profile": profile}).probe(log_path, "log")
        # a FIFO or /dev/fd/N is read once into a spool: the stream reads its source more than once
        input = readable_path(input) if input != "-" else input
        if prof is None:
            profile = _header_profile(input)
            prof = _resolve_named(resolve, profile, input)
        dialect = dialect or prof.dialect
        protocol = ProtocolConfig(
            dialect=dialect, window=window, use_advanced_ok=not no_advanced_ok,
            command_buffer=prof.command_buffer, max_line_bytes=prof.max_line_bytes,
            long_commands=prof.long_commands, ack_timeout_s=ack_timeout_s, keepalive_s=keepalive_s,
            keepalive_margin_s=keepalive_margin_s, long_command_timeout_s=long_command_timeout_s,
            max_timeouts=max_timeouts)
        config = StreamConfig(port=port, baud=baud, protocol=protocol, dtr=dtr, startup_wait_s=startup_wait_s,
                              emergency_stop=emergency_stop)
        workdir = contextlib.ExitStack()
        sent = input
        if pole_map is not None:
            if process_input is None:
                raise StreamError("--pole-map needs the processing pipeline, which is not wired in here")
            # Processed into a temporary file first (seconds, before a print of hours): the job is
            # then streamed like any processed file, with its size for the progress, the
            # simulator's ETA and the coil-command check.
            sent = str(Path(workdir.enter_context(tempfile.TemporaryDirectory(prefix="gcodemag-stream-")))
                       / (Path(input).stem + ".mag.gcode"))
            n = _write_lines(sent, process_input(input, pole_map, profile))
            click.echo(f"gcodemag: processed {input} with {pole_map} ({n:,} lines) before sending", err=True)
        with workdir:
            coil = CoilTracker(prof.coil_commands, prof.coil_variables)
            with _open_input(sent) as fh:
                scanned = scan(fh, dialect=dialect, max_line_bytes=prof.max_line_bytes, coil=coil,
                               file=input if sent == input else f"{input} (processed)")
            total_bytes = scanned.total_bytes
            if coil.on_events == 0 and not allow_no_coil:
                raise StreamError(_no_coil_message(input, profile or prof.name, scanned.header))
            lines = _iter_file(sent)
            placed = describe_placement(input, pole_map, profile) if describe_placement is not None else None
            if placed:
                click.echo(f"gcodemag: {placed}", err=True)
            remaining = estimate_time(sent, profile) if estimate_time is not None else None
            _run_job(config, prof, lines, remaining, total_bytes, log_path, no_keys, input)


def _write_lines(path: str, lines: Iterable[str]) -> int:
    """Write the pipeline's lines (with their endings; a bare line gets ``\n``); returns the count."""
    n = 0
    with open(path, "w", encoding="utf-8", newline="") as out:
        for line in lines:
            out.write(line if line.endswith(("\n", "\r")) else line + "\n")
            n += 1
    return n


def _run_job(config, prof, lines, remaining, total_bytes, log_path, no_keys, input) -> None:
    """Stream ``lines`` with the terminal's signals and keys mapped to the job, and report."""
    from gcodemag.stream.progress import ProgressPrinter
    from gcodemag.stream.streamer import Streamer

    from .terminal import job_controls
    bar = ProgressPrinter(sys.stdout)

    def message(text: str) -> None:
        bar.interrupt()
        click.echo(f"gcodemag: {text}", err=True)

    log = open(log_path, "w", encoding="utf-8") if log_path else None
    try:
        streamer = Streamer(config, coil_commands=prof.coil_commands, coil_variables=prof.coil_variables,
                            cancel_script=prof.cancel_script,
                            time_remaining_s=remaining, total_bytes=total_bytes, on_progress=bar,
                            on_message=message, wire_log=log)
        with job_controls(streamer, keys=not no_keys):
            result = streamer.run(lines)
    finally:
        bar.close()
        if log is not None:
            log.close()
    click.echo(f"lines sent {result.lines_sent}, acknowledged {result.lines_acked}, resends "
               f"{result.resends}, timeouts {result.timeouts}, {result.duration_s:.1f} s, "
               f"{result.coil_report}", err=True)
    if result.completed:
        return
    where = "no line" if result.last_acked_line is None else f"line {result.last_acked_line}" + (
        f", layer {result.last_acked_layer + 1}" if result.last_acked_layer is not None else "")
    if result.cancelled:
        click.echo(f"gcodemag: cancelled; last acknowledged: {where}", err=True)
        sys.exit(INTERRUPTED)
    raise StreamError(f"{result.aborted}; last acknowledged: {where}", file=input)


def _add_emulate(group, resolve) -> None:
    @group.command("emulate")
    @click.option("--profile", default=None, metavar="NAME|PATH",
                  help="Printer profile: coil commands, dialect and command buffer to emulate.")
    @click.option("--dialect", type=click.Choice(["marlin", "klipper"]), default=None)
    @click.option("--bufsize", type=click.IntRange(min=1), default=None, help="Command buffer [profile's].")
    @click.option("--planner-blocks", type=click.IntRange(min=1), default=16, show_default=True)
    @click.option("--advanced-ok", is_flag=True, help="Answer ok N<line> P<planner> B<buffer>.")
    @click.option("--no-ok-after-resend", is_flag=True, help="Send no ok after Resend: (Marlin 2.x).")
    @click.option("--time-scale", type=click.FloatRange(min=0), default=1.0, show_default=True,
                  help="Factor on move durations (0: instant).")
    @click.option("--parse-ms", type=click.FloatRange(min=0), default=0.0, show_default=True,
                  help="Firmware time per command, ms.")
    @click.option("--latency-ms", type=click.FloatRange(min=0), default=0.0, show_default=True,
                  help="Delay of each answer (the link's round trip), ms.")
    @click.option("--keepalive-s", type=click.FloatRange(min=0), default=2.0, show_default=True,
                  help="Busy keepalive interval (0: none).")
    @click.option("--no-reset-on-open", is_flag=True, help="Do not reboot when the port is opened.")
    @click.option("--link", "link_path", default=None, metavar="PATH", help="Also symlink the pty here.")
    @click.option("--seed", type=int, default=0, show_default=True, help="Seed for the faults.")
    @click.option("--corrupt-rate", type=click.FloatRange(0, 1), default=0.0, help="Corrupted lines (0-1).")
    @click.option("--lost-ok-rate", type=click.FloatRange(0, 1), default=0.0, help="Lost oks (0-1).")
    @click.option("--resend-without-ok-rate", type=click.FloatRange(0, 1), default=0.0,
                  help="Resend requests without their ok (0-1).")
    @click.option("--reset-at-line", type=int, default=None, help="Reboot when taking this line.")
    @click.option("--disconnect-at-line", type=int, default=None, help="Drop the link at this line.")
    @click.option("--reconnect-after-s", type=click.FloatRange(min=0), default=None,
                  help="After a disconnect, come back at --link after this long.")
    @click.option("--coil-log", "coil_log_path", default=None, metavar="FILE",
                  help="Write the coil-state log (tab-separated) when stopping.")
    @click.option("--run-for-s", type=click.FloatRange(min=0), default=None,
                  help="Stop after this long instead of at Ctrl-C.")
    def emulate_command(profile, dialect, bufsize, planner_blocks, advanced_ok, no_ok_after_resend, time_scale,
                        parse_ms, latency_ms, keepalive_s, no_reset_on_open, link_path, seed, corrupt_rate,
                        lost_ok_rate, resend_without_ok_rate, reset_at_line, disconnect_at_line,
                        reconnect_after_s, coil_log_path, run_for_s):
        """Run a Marlin-like virtual printer on a pseudo-terminal and print its path."""
        from gcodemag.emulate import EmulatorConfig, Faults, VirtualPrinter
        from gcodemag.files.outputs import Outputs

        prof = resolve(profile)
        Outputs({"profile": profile}).probe(coil_log_path, "coil log")
        if link_path is not None:
            if os.path.isdir(link_path) and not os.path.islink(link_path):
                raise StreamError("--link is a directory; give the path of the link to make",
                                  file=link_path)
            if not os.path.isdir(os.path.dirname(os.path.abspath(link_path))):
                raise StreamError("--link: its folder does not exist", file=link_path)
        config = EmulatorConfig(
            dialect=dialect or prof.dialect, bufsize=bufsize or prof.command_buffer,
            planner_blocks=planner_blocks, advanced_ok=advanced_ok, ok_after_resend=not no_ok_after_resend,
            max_cmd_bytes=prof.max_line_bytes, parse_s=parse_ms / 1000.0, link_delay_s=latency_ms / 1000.0,
            time_scale=time_scale, keepalive_s=keepalive_s or None, reset_on_open=not no_reset_on_open,
            coil_commands=prof.coil_commands, coil_variables=prof.coil_variables, link_path=link_path, seed=seed,
            faults=Faults(corrupt_rate=corrupt_rate, lost_ok_rate=lost_ok_rate,
                          resend_without_ok_rate=resend_without_ok_rate, reset_at_line=reset_at_line,
                          disconnect_at_line=disconnect_at_line, reconnect_after_s=reconnect_after_s))
        printer = VirtualPrinter(config)
        try:
            port = printer.start()
        except OSError as exc:  # making the --link symlink (a read-only folder, say)
            try:
                printer.stop()
            except Exception:  # noqa: BLE001 - the first error is the one to report
                pass
            raise StreamError(f"cannot start the virtual printer: {exc.strerror or exc}",
                              file=link_path) from None
        click.echo(port)
        sys.stdout.flush()
        click.echo(f"gcodemag: virtual {config.dialect} printer on {port}"
                   + ("" if run_for_s is not None else "; Ctrl-C stops it"), err=True)
        try:
            threading.Event().wait(run_for_s)  # blocks until Ctrl-C (or --run-for-s)
        except KeyboardInterrupt:
            pass  # the normal way to stop it
        finally:
            printer.stop()
        log = printer.coil_log()
        stats = printer.stats()
        switches = sum(1 for event in log if event.reason == "command")
        click.echo(f"gcodemag: took {stats.lines_accepted} lines, {stats.errors} errors, {stats.boots} boots, "
                   f"coil switched {switches} times, ends {log[-1].state}", err=True)
        if coil_log_path:
            with open(coil_log_path, "w", encoding="utf-8") as fh:
                fh.write("t_s\tstate\tline\tcommand\treason\tduty_r\n")
                for event in log:
                    fh.write(f"{event.t_s:.6f}\t{event.state}\t{'' if event.n is None else event.n}\t"
                             f"{event.command}\t{event.reason}\t{event.duty_r:.4g}\n")


def _header_profile(path: str) -> str | None:
    """The profile named in the header ``process`` wrote into ``path`` (None: no header, or none named)."""
    from gcodemag.gcode.header import find_header
    with _open_input(path) as fh:
        header = find_header(fh)
    return None if header is None else header.profile


def _resolve_named(resolve: Callable[[str | None], StreamProfile], profile: str | None,
                   path: str) -> StreamProfile:
    """``resolve(profile)`` for a profile taken from ``path``'s header; if it cannot be loaded here
    the message says where the name came from and how to choose another."""
    if profile is None:
        return resolve(None)
    try:
        prof = resolve(profile)
    except ProfileError as err:
        raise ProfileError(f"{path}'s header names profile {profile}, which cannot be loaded here "
                           f"({err.message}); choose one with --profile") from None
    click.echo(f"gcodemag: profile {profile} (named in the header of {path})", err=True)
    return prof


def _no_coil_message(path: str, profile: str | None, header) -> str:
    """Why a file with no coil command is refused, and what to do instead."""
    chosen = f"profile {profile}" if profile else "the default profile"
    text = f"{path} has no coil-on command for {chosen}, so nothing would be magnetised"
    if header is not None and header.profile and header.profile != profile:
        return (f"{text}: it was processed for profile {header.profile} (its header, line {header.line}); "
                f"stream it with --profile {header.profile}, or process it again for {chosen} "
                "(or pass --allow-no-coil to send it as it is)")
    if header is not None:
        return (f"{text}, although its header says it was processed; process it again "
                "(or pass --allow-no-coil to send it as it is)")
    p = Path(path)
    processed = p.with_name(p.stem + ".mag" + (p.suffix or ".gcode"))  # where `process` writes it
    return (f"{text}: it is not processed; stream {processed}, or pass --pole-map MAP to process "
            "it on the fly (or --allow-no-coil to send it as it is)")


def _open_input(path: str):
    try:
        return open(path, encoding="utf-8", errors="replace", newline="")
    except OSError as err:
        raise StreamError(f"cannot read {path}: {err.strerror}", file=path) from None


def _iter_file(path: str):
    with _open_input(path) as fh:
        yield from fh
