"""Benchmark `gcodemag check` against a bare read-and-split loop over the same file, in one run.

    python bench/make_bench_file.py          # once: ~1.15 M lines from PrusaSlicer
    python bench/bench_check.py [FILE]

The file is first processed with the checkerboard map of bench_process.py (cached as
bench/out/bench.check.mag.gcode), then checked with that map. Prints the seconds and lines/s of the
bare loop, of the G-code reader alone and of the check, their ratio, and the check's peak RSS.
Target: check <= 10 s on the 2-core machine. Each measurement runs in a fresh subprocess so RSS is its
own.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))  # run from the source tree
from bench_process import MAP  # noqa: E402  (the same checkerboard map)

DEFAULT = HERE / "out" / "bench.gcode"

CHILD = r"""
import resource, sys, time, json
mode, path, map_path = sys.argv[1:4]
t = time.perf_counter()
if mode == "split":
    n = 0
    with open(path, encoding="utf-8", newline="") as f:
        for line in f:
            line.split()
            n += 1
    extra = {}
elif mode == "read":
    from itertools import islice
    from gcodemag.gcode.reader import GcodeReader
    r = GcodeReader()
    n = 0
    with open(path, encoding="utf-8", newline="") as f:
        while True:
            chunk = list(islice(f, 16384))
            r.read_chunk(chunk)
            n += len(chunk)
            if len(chunk) < 16384:
                break
    extra = {}
else:
    from gcodemag.sim import check
    r = check(path, map_path)
    n = r.summary["lines"]
    s = r.summary
    extra = {"ok": r.ok, "total_time_s": s["total_time_s"], "toggles": s["toggles"],
             "fidelity_r": s["fidelity_r"], "moves": s["moves"]}
dt = time.perf_counter() - t
print(json.dumps({"lines": n, "s": dt, "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  **extra}))
"""


def run(mode, path, map_path):
    r = subprocess.run([sys.executable, "-c", CHILD, mode, str(path), str(map_path)],
                       check=True, capture_output=True, text=True, cwd=HERE.parent)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    path = Path(sys.argv[1]) if len(sys.argv) > 1 else DEFAULT
    if not path.exists():
        sys.exit(f"{path} not found: run python bench/make_bench_file.py first")
    map_path = HERE / "out" / "checker.toml"
    map_path.write_text("\n".join(MAP) + "\n")
    processed = path.with_name(path.stem + ".check.mag.gcode")  # own name: others write bench.mag.gcode
    if not processed.exists() or processed.stat().st_mtime < path.stat().st_mtime:
        import gcodemag
        gcodemag.process(str(path), str(map_path), output=str(processed))
    base = run("split", processed, map_path)
    read = run("read", processed, map_path)
    chk = run("check", processed, map_path)
    print(f"file: {processed} ({base['lines']} lines)")
    print(f"bare read+split: {base['s']:.2f} s ({base['lines'] / base['s'] / 1e6:.2f} M lines/s)")
    print(f"check:           {chk['s']:.2f} s ({chk['lines'] / chk['s'] / 1e6:.2f} M lines/s), "
          f"peak RSS {chk['rss_mb']:.0f} MB")
    print(f"reader alone:    {read['s']:.2f} s (gcodemag.gcode.reader, the part of check it shares with "
          f"process)")
    print(f"ratio check / bare: {chk['s'] / base['s']:.1f}x (target: check <= 10 s); check beyond the "
          f"reader: {chk['s'] - read['s']:.2f} s")
    print(f"check result: ok={chk['ok']}, moves {chk['moves']}, toggles {chk['toggles']}, "
          f"fidelity {chk['fidelity_r']:.5f}, estimated time {chk['total_time_s'] / 3600:.2f} h")


if __name__ == "__main__":
    main()
