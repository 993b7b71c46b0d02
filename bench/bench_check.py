"""Benchmark `gcodemag check` against a bare read-and-split loop over the same file, in one run.

    python bench/make_bench_file.py          # once: ~1.15 M lines from PrusaSlicer
    python bench/bench_check.py [FILE]

The file is first processed with the checkerboard map of bench_process.py (cached as
bench/out/bench.check.mag.gcode), then checked with that map. Prints the seconds and lines/s of the
bare loop, of the G-code reader alone and of the check, their ratio, the check's peak RSS, and the peak
RSS of the check of the processed file repeated 4 times end to end (memory must not grow with the
file). Targets: check within 12x the bare loop, measured in the same run (issue 10), and <= 10 s on
the 2-core machine, peak RSS <= 200 MB, the 4x file within 1.25x of the 1x file's RSS (issue 3).
Each measurement runs in a fresh subprocess so RSS is its own; times are the best of three runs
(``--quick``: one run, no 4x file). The ratio of CPU times is printed too: on a shared machine it
moves less with the other load than the ratio of wall times does.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent))  # run from the source tree
from bench_process import MAP  # noqa: E402  (the same checkerboard map)

DEFAULT = HERE / "out" / "bench.gcode"

CHILD = r"""
import resource, sys, time, json
mode, path, map_path = sys.argv[1:4]
def cpu():
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime
if mode != "split":
    import gcodemag.sim, gcodemag.gcode.reader  # imports are not part of the measurement
t = time.perf_counter()
c = cpu()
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
print(json.dumps({"lines": n, "s": dt, "cpu_s": cpu() - c, "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  **extra}))
"""


def run(mode, path, map_path, repeat=3):
    """Best of ``repeat`` fresh runs (the machine is shared: the minimum is the least disturbed);
    the RSS reported is that of the best run (it hardly varies)."""
    best = None
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", CHILD, mode, str(path), str(map_path)],
                           check=True, capture_output=True, text=True, cwd=HERE.parent)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        if best is None or res["s"] < best["s"]:
            best = res
    return best


def main() -> None:
    quick = "--quick" in sys.argv
    args = [a for a in sys.argv[1:] if a != "--quick"]
    path = Path(args[0]) if args else DEFAULT
    if not path.exists():
        sys.exit(f"{path} not found: run python bench/make_bench_file.py first")
    map_path = HERE / "out" / "checker.toml"
    map_path.write_text("\n".join(MAP) + "\n")
    processed = path.with_name(path.stem + ".check.mag.gcode")  # own name: others write bench.mag.gcode
    if not processed.exists() or processed.stat().st_mtime < path.stat().st_mtime:
        import gcodemag
        gcodemag.process(str(path), str(map_path), output=str(processed))
    rep = 1 if quick else 3
    base = run("split", processed, map_path, rep)
    read = run("read", processed, map_path, rep)
    chk = run("check", processed, map_path, rep)
    chk4 = None
    if not quick:
        with tempfile.TemporaryDirectory() as tmp:
            big = Path(tmp) / "x4.gcode"
            data = processed.read_bytes()
            with open(big, "wb") as f:
                for _ in range(4):
                    f.write(data)
            del data
            chk4 = run("check", big, map_path, repeat=1)
    print(f"file: {processed} ({base['lines']} lines)" + ("" if quick else "; times best of 3"))
    print(f"bare read+split: {base['s']:.2f} s ({base['lines'] / base['s'] / 1e6:.2f} M lines/s)")
    print(f"check:           {chk['s']:.2f} s ({chk['lines'] / chk['s'] / 1e6:.2f} M lines/s), "
          f"peak RSS {chk['rss_mb']:.0f} MB (target <= 200 MB)")
    if chk4 is not None:
        print(f"check file x4:   {chk4['s']:.2f} s ({chk4['lines']} lines), peak RSS {chk4['rss_mb']:.0f} MB "
              f"({chk4['rss_mb'] / chk['rss_mb']:.2f}x the 1x file; target <= 1.25x)")
    print(f"reader alone:    {read['s']:.2f} s (gcodemag.gcode.reader, the part of check it shares with "
          f"process)")
    ratio = chk["s"] / base["s"]
    print(f"ratio check / bare: {ratio:.1f}x wall, {chk['cpu_s'] / base['cpu_s']:.1f}x CPU (target: <= 12x, "
          f"and check <= 10 s); check beyond the reader: {chk['s'] - read['s']:.2f} s")
    print(f"check result: ok={chk['ok']}, moves {chk['moves']}, toggles {chk['toggles']}, "
          f"fidelity {chk['fidelity_r']:.5f}, estimated time {chk['total_time_s'] / 3600:.2f} h")
    ok = ratio <= 12 and chk["s"] <= 10 and chk["rss_mb"] <= 200 and (chk4 is None or chk4["rss_mb"] <= 1.25 * chk["rss_mb"])
    print("PASS" if ok else "FAIL")


if __name__ == "__main__":
    main()
