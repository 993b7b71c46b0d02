"""Lines per second streamed to the virtual printer: ping-pong against the ADVANCED_OK send-ahead window.

The virtual printer answers each line after a USB-like round trip (``--rtt-ms``, 1.5 ms) and spends
``--parse-ms`` (0.3 ms) per command, as a Marlin board does parsing and planning a short segment; moves
take no time (``time_scale`` 0) so that the link, not the motion, is measured. The file is 5,000 short
G1 segments. Ping-pong sends one line per ``ok``; the window keeps the 4-slot command buffer full,
sized from the ``B`` field of ADVANCED_OK. Every run checks that the printer took every line exactly
once, in order.

    python bench/bench_stream.py [--lines 5000] [--rtt-ms 1.5] [--parse-ms 0.3] [--repeat 3]

Target: the window at least 3x ping-pong, no line lost.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcodemag.emulate import EmulatorConfig, VirtualPrinter  # noqa: E402
from gcodemag.stream.config import StreamConfig  # noqa: E402
from gcodemag.stream.link import ProtocolConfig  # noqa: E402
from gcodemag.stream.streamer import Streamer  # noqa: E402

COIL = {"N": ["M3 S255"], "S": ["M4 S255"], "off": ["M5"]}


def segments(count: int) -> list[str]:
    """``count`` short extrusion segments (0.2-0.5 mm) zig-zagging over a 20 mm square."""
    lines, x, y = [], 10.0, 10.0
    for i in range(count):
        x += 0.2 + 0.3 * ((i * 7) % 5) / 4 * (1 if (i // 40) % 2 == 0 else -1)
        y += 0.05 * ((i % 3) - 1)
        lines.append(f"G1 X{x:.3f} Y{y:.3f} E0.01234 F1800")
    return lines


def run_once(lines: list[str], *, window_mode: bool, rtt_s: float, parse_s: float, bufsize: int) -> dict:
    config = EmulatorConfig(advanced_ok=True, bufsize=bufsize, link_delay_s=rtt_s, parse_s=parse_s,
                            time_scale=0.0, reset_on_open=False, coil_commands=COIL)
    with VirtualPrinter(config) as printer:
        connected: list[float] = []

        def on_message(text: str) -> None:
            if text.startswith("connected"):
                connected.append(time.monotonic())

        settings = StreamConfig(port=printer.port, startup_wait_s=0.0,
                                protocol=ProtocolConfig(use_advanced_ok=window_mode, window=1,
                                                        command_buffer=bufsize))
        result = Streamer(settings, coil_commands=COIL, on_message=on_message).run(lines)
        done = time.monotonic()
        taken = [a.command for a in printer.accepted() if a.n and a.command != "M105"]
        stats = printer.stats()
    seconds = done - connected[0]
    return {
        "lines_per_s": len(lines) / seconds,
        "seconds": seconds,
        "window": result.window,
        "exact": taken == lines and result.completed,
        "max_in_flight": stats.max_in_flight,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--lines", type=int, default=5000)
    parser.add_argument("--rtt-ms", type=float, default=1.5, help="link round trip, ms")
    parser.add_argument("--parse-ms", type=float, default=0.3, help="firmware time per command, ms")
    parser.add_argument("--bufsize", type=int, default=4, help="command buffer slots (BUFSIZE)")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args(argv)

    lines = segments(args.lines)
    print(f"{args.lines} short segments; round trip {args.rtt_ms} ms, parse {args.parse_ms} ms per line, "
          f"BUFSIZE {args.bufsize}, moves instantaneous; median of {args.repeat}")
    medians = {}
    all_exact = True
    for name, window_mode in (("ping-pong", False), ("window", True)):
        runs = [run_once(lines, window_mode=window_mode, rtt_s=args.rtt_ms / 1000, parse_s=args.parse_ms / 1000,
                         bufsize=args.bufsize) for _ in range(args.repeat)]
        rates = [r["lines_per_s"] for r in runs]
        exact = all(r["exact"] for r in runs)
        all_exact &= exact
        medians[name] = statistics.median(rates)
        print(f"  {name:9s}  window {runs[0]['window']}  {medians[name]:7.0f} lines/s  "
              f"(runs: {', '.join(f'{r:.0f}' for r in rates)}; printer held at most "
              f"{max(r['max_in_flight'] for r in runs)} lines; every line once, in order: {exact})")
    ratio = medians["window"] / medians["ping-pong"]
    ok = ratio >= 3.0 and all_exact
    print(f"  ratio window / ping-pong: {ratio:.2f}x (target >= 3x, no line lost): {'PASS' if ok else 'FAIL'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
