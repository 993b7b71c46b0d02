"""Benchmark `gcodemag process` on maps of many regions and many stripes, against a one-region map.

    python bench/bench_maps.py [--gcode FILE] [--runs 3] [--timeout 600] [--sizes 1000,10000,100000]

Every map is placed on the same real sample (default `samples/prusaslicer_bar.gcode`, the 20 x 5 x 2 mm
bar) in part coordinates, and the part touches about as many regions whatever the map's size, so
the work a move needs stays the same and only the map grows:

- `1 region`: one box over the bar, N (the baseline every ratio is against);
- `N regions`: a lattice of N regions at a 2 mm pitch centred on the part, 1.5 mm boxes with every
  7th a vertical cylinder and every 11th a triangular prism, N and S alternating (the bar meets ~30);
- `100k stripes`: one `everywhere` region with 100,000 stripes of 1 mm along x (the bar meets 20).

Each child process loads the map file (`gcodemag.load_pole_map`, timed apart: TOML parsing and
checking) and then runs `gcodemag.process` on the loaded map (placing it, building its index,
splitting, writing). Figures are the best of `--runs` fresh children, and the largest peak RSS among
them (`ru_maxrss` of the child, loading included). A run that exceeds `--timeout` is `>TIMEOUT`.

Targets: `process` on every map within 5x the one-region baseline, peak RSS at most 300 MB.
Loading is reported apart because it is the loader's cost (it grows with the map's text); the
ratio column is `process` only.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_GCODE = HERE.parent / "samples" / "prusaslicer_bar.gcode"
TARGET_RATIO = 5.0
TARGET_RSS_MB = 300.0

HEADER = ['version = 1', 'frame = "part"', 'default = "off"',
          'extent = { min = [0, 0, 0], max = [20, 5, 2] }']

CHILD = r"""
import json, resource, sys, time
import gcodemag
path, map_path, out = sys.argv[1:4]
t = time.perf_counter()
pmap = gcodemag.load_pole_map(map_path)
load_s = time.perf_counter() - t
t = time.perf_counter()
gcodemag.process(path, pmap, output=out, jobs=1, allow_unmagnetised=True)
dt_s = time.perf_counter() - t
rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
print(json.dumps({"load_s": load_s, "dt_s": dt_s, "rss_mb": rss_mb}))
"""


def one_region_map() -> str:
    return "\n".join(HEADER + ["[[region]]", 'name = "bar"',
                               "box = { min = [0, 0, 0], max = [20, 5, 2] }", 'polarity = "N"']) + "\n"


def lattice_map(n_regions: int) -> str:
    """n regions on a square lattice of 2 mm pitch centred on the bar (centre 10, 2.5)."""
    side = math.ceil(math.sqrt(n_regions))
    x_start, y_start = 10.0 - side, 2.5 - side
    lines = list(HEADER)
    for k in range(n_regions):
        i, j = divmod(k, side)
        x0, y0 = x_start + 2.0 * i, y_start + 2.0 * j
        pol = "N" if (i + j) % 2 else "S"
        lines += ["[[region]]", f'name = "r{k}"']
        if k % 7 == 3:
            lines.append(f"cylinder = {{ base = [{x0 + 0.75}, {y0 + 0.75}, 0], axis = [0, 0, 1], "
                         f"radius = 0.7, length = 2 }}")
        elif k % 11 == 5:
            lines.append(f"polygon = {{ points = [[{x0}, {y0}], [{x0 + 1.5}, {y0}], "
                         f"[{x0}, {y0 + 1.5}]], z = [0, 2] }}")
        else:
            lines.append(f"box = {{ min = [{x0}, {y0}, 0], max = [{x0 + 1.5}, {y0 + 1.5}, 2] }}")
        lines.append(f'polarity = "{pol}"')
    return "\n".join(lines) + "\n"


def stripes_map(n_stripes: int) -> str:
    half = n_stripes // 2
    pattern = "NS" * half + "N" * (n_stripes - 2 * half)
    return "\n".join(HEADER + ["[[region]]", 'name = "bands"', "everywhere = true",
                               f'stripes = {{ axis = "x", from = {10 - half}, to = {10 - half + n_stripes}, '
                               f'pattern = "{pattern}" }}']) + "\n"


def measure(gcode: Path, map_text: str, runs: int, timeout_s: float, tmp: Path) -> dict:
    map_path = tmp / "map.toml"
    map_path.write_text(map_text)
    best_s, load_s, rss_mb = math.inf, math.inf, 0.0
    for _ in range(runs):
        try:
            res = subprocess.run([sys.executable, "-c", CHILD, str(gcode), str(map_path),
                                  str(tmp / "out.gcode")], capture_output=True, text=True,
                                 timeout=timeout_s, check=True)
        except subprocess.TimeoutExpired:
            return {"dt_s": None, "load_s": None, "rss_mb": None}
        except subprocess.CalledProcessError as e:
            raise SystemExit(f"process failed on a {len(map_text)} byte map:\n{e.stderr}")
        fig = json.loads(res.stdout.strip().splitlines()[-1])
        best_s = min(best_s, fig["dt_s"])
        load_s = min(load_s, fig["load_s"])
        rss_mb = max(rss_mb, fig["rss_mb"])
    return {"dt_s": best_s, "load_s": load_s, "rss_mb": rss_mb}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--gcode", type=Path, default=DEFAULT_GCODE)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per run")
    ap.add_argument("--sizes", default="1000,10000,100000", help="region counts")
    ap.add_argument("--stripes", type=int, default=100_000)
    args = ap.parse_args()
    cases = [("1 region (baseline)", one_region_map())]
    cases += [(f"{int(n):,} regions", lattice_map(int(n))) for n in args.sizes.split(",") if n]
    if args.stripes:
        cases.append((f"{args.stripes:,} stripes", stripes_map(args.stripes)))
    n_lines = sum(1 for _ in open(args.gcode, encoding="utf-8", errors="replace"))
    print(f"{args.gcode.name}: {n_lines:,} lines; best of {args.runs} runs; "
          f"targets <= {TARGET_RATIO:g}x baseline, <= {TARGET_RSS_MB:g} MB")
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for name, text in cases:
            t0 = time.perf_counter()
            fig = measure(args.gcode, text, args.runs, args.timeout, Path(tmp))
            rows.append((name, fig))
            print(f"  measured {name} in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    base_s = rows[0][1]["dt_s"]
    print("| map | load s | process s | process ratio | peak RSS MB | within targets |")
    print("|---|---|---|---|---|---|")
    for name, fig in rows:
        if fig["dt_s"] is None:
            print(f"| {name} | - | >{args.timeout:g} (load + process) | - | - | no |")
            continue
        ratio = fig["dt_s"] / base_s
        ok = ratio <= TARGET_RATIO and fig["rss_mb"] <= TARGET_RSS_MB
        print(f"| {name} | {fig['load_s']:.2f} | {fig['dt_s']:.3f} | {ratio:.1f}x | "
              f"{fig['rss_mb']:.0f} | {'yes' if ok else 'no'} |")


if __name__ == "__main__":
    main()
