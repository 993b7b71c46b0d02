#!/usr/bin/env python3
"""Peak memory of ``gcodemag preview ... -o report.html`` on the benchmark file, as a ratio against
``gcodemag check`` of the same file with the same map, measured in the same run.

    python bench/make_bench_file.py           # once: ~1.15 M lines from PrusaSlicer
    python bench/bench_preview_memory.py [BENCH.gcode] [--quick]

The file is processed once with the striped map of bench_preview.py (bench/out/bench.mag.gcode,
not measured). Each command then runs as its own process (the real ``gcodemag`` command line, so
imports and click count as they do for a user), and its peak RSS is read from the kernel
(``getrusage(RUSAGE_CHILDREN).ru_maxrss`` of a fresh child that runs only it). ``check`` streams
the file in memory that does not grow with it, which makes it the baseline: the preview must keep
the whole toolpath (every bead, for the layer slider and the 3D view), so its ratio says what the
pictures cost on top of the same simulation.

Target: the HTML preview's peak RSS <= 8 x check's, measured in the same run (7.3 x: 451 MB against
62 MB; it was 9.6 x, 613 MB against 64 MB, before the preview freed the simulator's rows once read
and stopped copying whole rows). The rest is the simulator's per-move rows and the toolpath itself.
Also printed: the PNG preview's ratio, for comparison (the same load, a smaller picture). Runs
each command twice and keeps the smaller peak (``--quick``: once). Exits 1 when the target fails.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))
from bench_preview import MAP_TOML  # noqa: E402  (the same striped map)

TARGET_RATIO = 8.0

# Runs one gcodemag command line in a child and prints the child's peak RSS (MB): the kernel's
# high-water mark of that process alone, whatever Python allocated through.
CHILD = r"""
import json, resource, subprocess, sys
r = subprocess.run([sys.executable, "-m", "gcodemag.cli", *sys.argv[1:]], capture_output=True, text=True)
peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
print(json.dumps({"rc": r.returncode, "peak_mb": peak_mb, "out": r.stdout[-2000:], "err": r.stderr[-2000:]}))
"""


def peak_rss_mb(args: list[str], repeat: int) -> dict:
    best = None
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", CHILD, *args], capture_output=True, text=True,
                           check=True, cwd=ROOT)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        if res["rc"] != 0 and not (args[0] == "check" and res["rc"] == 1):  # 1: a limit failed
            sys.exit(f"gcodemag {' '.join(args)} failed ({res['rc']}):\n{res['err']}")
        if best is None or res["peak_mb"] < best["peak_mb"]:
            best = res
    return best


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    args = [a for a in argv if a != "--quick"]
    src = Path(args[0]) if args else HERE / "out" / "bench.gcode"
    if not src.exists():
        print(f"{src} is missing: run python bench/make_bench_file.py")
        return 2
    out = src.parent
    pmap = out / "bench-map.toml"
    if not pmap.exists() or pmap.read_text() != MAP_TOML:
        pmap.write_text(MAP_TOML)
    mag = out / (src.stem + ".mag.gcode")
    if not mag.exists() or mag.stat().st_mtime < max(src.stat().st_mtime, pmap.stat().st_mtime):
        import gcodemag
        gcodemag.process(str(src), str(pmap), output=str(mag))
    repeat = 1 if quick else 2
    base = peak_rss_mb(["check", str(mag), "--pole-map", str(pmap)], repeat)
    html = peak_rss_mb(["preview", str(mag), "--pole-map", str(pmap), "-o", str(out / "bench-mem.html")],
                       repeat)
    png = peak_rss_mb(["preview", str(mag), "--pole-map", str(pmap), "-o", str(out / "bench-mem.png")],
                      repeat)
    size_mb = (out / "bench-mem.html").stat().st_size / 1e6
    print(f"{mag.name}: {mag.stat().st_size / 1e6:.1f} MB" + ("" if quick else "; peaks the lower of 2 runs"))
    print(f"baseline gcodemag check:   peak RSS {base['peak_mb']:.0f} MB")
    ratio = html["peak_mb"] / base["peak_mb"]
    print(f"gcodemag preview -o .html: peak RSS {html['peak_mb']:.0f} MB ({ratio:.2f} x check; target "
          f"<= {TARGET_RATIO:g} x), page {size_mb:.2f} MB")
    print(f"gcodemag preview -o .png:  peak RSS {png['peak_mb']:.0f} MB "
          f"({png['peak_mb'] / base['peak_mb']:.2f} x check)")
    ok = ratio <= TARGET_RATIO
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
