"""Benchmark `gcodemag process` against a bare read-and-split loop over the same file, in one run.

    python bench/make_bench_file.py          # once: ~1.15 M lines from PrusaSlicer
    python bench/bench_process.py [FILE] [--quick]

Each figure is the best of five fresh runs, the sides interleaved: the bare loop, `process` as it runs
by default (two processes where the machine has a second CPU) and `process` with jobs=1 (one process).
Prints lines/s, the ratio to the bare loop (target <= 8x), CPU time, the peak RSS of the process run
(writer + analysis worker, target <= 200 MB) and the peak RSS on the file repeated 4 and 8 times end
to end (memory must not grow with file size: the 8x peak stays at the 4x one).
Each measurement runs in a fresh subprocess so RSS is its own.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT = HERE / "out" / "bench.gcode"

# A checkerboard of 10 mm boxes over the 120 x 120 mm block (bed 40..160), alternating N and S, and
# z stripes across the whole height: many boundaries for every layer.
MAP = ['version = 1', 'frame = "bed"', 'default = "off"']
for i in range(12):
    for j in range(12):
        x0, y0 = 40 + 10 * i, 40 + 10 * j
        MAP += ["[[region]]", f'name = "c{i}_{j}"',
                f"box = {{ min = [{x0}, {y0}, 0], max = [{x0 + 10}, {y0 + 10}, 31] }}",
                f'polarity = "{"N" if (i + j) % 2 else "S"}"']
MAP += ["[[region]]", 'name = "bands"', "box = { min = [40, 40, 10.1], max = [160, 160, 20.1] }",
        'stripes = { axis = "z", from = 10.1, to = 20.1, pattern = "NSNSNSNSNS" }']

CHILD = r"""
import resource, sys, time, json
mode, path, map_path, out = sys.argv[1:5]
if mode != "split":
    import gcodemag  # imports are not part of the measurement
ru = resource.getrusage(resource.RUSAGE_SELF)
cpu0 = ru.ru_utime + ru.ru_stime
t = time.perf_counter()
if mode == "split":
    n = 0
    with open(path, encoding="utf-8", newline="") as f:
        for line in f:
            line.split()
            n += 1
else:
    import gcodemag
    # "process": the default (two processes on a machine with a second CPU); "process1": jobs=1
    s = gcodemag.process(path, map_path, output=out, jobs=1 if mode == "process1" else None)
    n = s.lines_in
dt = time.perf_counter() - t
ru = resource.getrusage(resource.RUSAGE_SELF)
rc = resource.getrusage(resource.RUSAGE_CHILDREN)  # the analysis worker, when process forks one
print(json.dumps({"lines": n, "s": dt, "cpu_s": ru.ru_utime + ru.ru_stime - cpu0,
                  "child_cpu_s": rc.ru_utime + rc.ru_stime,
                  "rss_mb": ru.ru_maxrss / 1024, "child_rss_mb": rc.ru_maxrss / 1024}))
"""


def run(mode, path, map_path, out, repeat=3):
    """Best of `repeat` fresh runs: the machine is shared, the minimum is the least disturbed."""
    best = None
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", CHILD, mode, str(path), str(map_path), str(out)],
                           check=True, capture_output=True, text=True)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        if best is None or res["s"] < best["s"]:
            best = res
    return best


def main() -> None:
    quick = "--quick" in sys.argv  # skip the 4x file (memory growth check)
    args = [a for a in sys.argv[1:] if a != "--quick"]
    path = Path(args[0]) if args else DEFAULT
    if not path.exists():
        sys.exit(f"{path} not found: run python bench/make_bench_file.py first")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        map_path = tmp / "checker.toml"
        map_path.write_text("\n".join(MAP) + "\n")
        out = tmp / "out.gcode"
        # Interleaved, best of five each: a busy moment then hits all sides alike.
        best: dict[str, dict] = {}
        for _ in range(5):
            for mode in ("split", "process", "process1"):
                r = run(mode, path, map_path, out, repeat=1)
                if mode not in best or r["s"] < best[mode]["s"]:
                    best[mode] = r
        base, proc, one = best["split"], best["process"], best["process1"]
        if quick:
            proc4 = proc8 = proc
        else:  # the file 4 and 8 times end to end: the peak must not follow the file's size
            data = path.read_bytes()
            for copies in (4, 8):
                big = tmp / f"x{copies}.gcode"
                with open(big, "wb") as f:
                    for _ in range(copies):
                        f.write(data)
                res = run("process", big, map_path, out, repeat=1)
                big.unlink()
                if copies == 4:
                    proc4 = res
                else:
                    proc8 = res
        ratio = proc["s"] / base["s"]
        print(f"file: {path} ({base['lines']:,} lines, {path.stat().st_size / 1e6:.1f} MB)")
        print(f"bare split loop : {base['s']:.2f} s  {base['lines'] / base['s']:,.0f} lines/s")
        print(f"gcodemag process: {proc['s']:.2f} s  {proc['lines'] / proc['s']:,.0f} lines/s  "
              f"ratio {ratio:.2f}x (target <= 8x)")
        print(f"  in one process (jobs=1): {one['s']:.2f} s, ratio {one['s'] / base['s']:.2f}x")
        cpu = proc["cpu_s"] + proc["child_cpu_s"]
        print(f"CPU time        : split {base['cpu_s']:.2f} s; process {cpu:.2f} s "
              f"({proc['cpu_s']:.2f} s writing + {proc['child_cpu_s']:.2f} s in the analysis worker); "
              f"jobs=1 {one['cpu_s']:.2f} s, ratio {one['cpu_s'] / base['cpu_s']:.2f}x")
        rss = proc["rss_mb"] + proc["child_rss_mb"]
        rss4 = proc4["rss_mb"] + proc4["child_rss_mb"]
        rss8 = proc8["rss_mb"] + proc8["child_rss_mb"]
        print(f"peak RSS process: {proc['rss_mb']:.0f} MB + worker {proc['child_rss_mb']:.0f} MB = "
              f"{rss:.0f} MB (target <= 200 MB; the two count the pages they share twice); "
              f"jobs=1 {one['rss_mb']:.0f} MB")
        print(f"file x4: {rss4:.0f} MB in {proc4['s']:.1f} s; file x8: {rss8:.0f} MB in "
              f"{proc8['s']:.1f} s (memory must not follow the file's size)")
        ok = ratio <= 8 and rss <= 200 and rss4 <= rss * 1.5 and rss8 <= rss4 * 1.1
        print("PASS" if ok else "FAIL")


if __name__ == "__main__":
    main()
