#!/usr/bin/env python3
"""Make the large benchmark G-code file with PrusaSlicer.

    python bench/make_bench_file.py [OUTPUT]      (default: bench/out/bench.gcode)

Slices a 120 x 120 x 30 mm block (trimesh box) with 15 % gyroid infill, 0.2 mm layers
and PrusaSlicer's default perimeter count (3), on the same sample printer as
samples/ (samples/config/prusaslicer_base.ini: marlin2, 200 x 200 bed, 0.4 mm nozzle),
centred at (100, 100).  Prints the line count, the size and the bed-frame bounding box
of the extrusion moves.  The output is large (tens of MB): bench/out/ is git-ignored,
do not commit it.  Needs prusa-slicer (Debian: apt-get install prusa-slicer).
"""
from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import trimesh

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
BASE_INI = ROOT / "samples" / "config" / "prusaslicer_base.ini"

sys.path.insert(0, str(ROOT / "samples"))
from make_samples import measure  # noqa: E402  (same extrusion parser as the samples)


def main(argv: list[str]) -> int:
    out = Path(argv[0]) if argv else HERE / "out" / "bench.gcode"
    out.parent.mkdir(parents=True, exist_ok=True)
    if not shutil.which("prusa-slicer"):
        print("prusa-slicer not installed (Debian: apt-get install prusa-slicer)")
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        stl = Path(tmp) / "bench_block.stl"
        trimesh.creation.box(bounds=[[0, 0, 0], [120, 120, 30]]).export(stl)
        cmd = ["prusa-slicer", "--export-gcode", "--loglevel", "1", "--load", str(BASE_INI),
               "--layer-height", "0.2", "--first-layer-height", "0.2",
               "--perimeters", "3",  # PrusaSlicer's default (the sample ini says 2)
               "--top-solid-layers", "3", "--bottom-solid-layers", "3",  # defaults too
               "--fill-pattern", "gyroid", "--fill-density", "15%",
               "--center", "100,100", "--output", str(out), str(stl)]
        t0 = time.time()
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            sys.stderr.write(p.stdout[-3000:] + p.stderr[-3000:])
            return 1
        t_slice = time.time() - t0
    r = measure(out)
    print(f"{out}: {r['lines']} lines, {r['bytes']} bytes ({r['bytes'] / 1e6:.1f} MB), "
          f"sliced in {t_slice:.0f} s")
    print(f"extrusion moves: {r['extrusion_moves']}")
    for k in ("part", "all"):
        b = r[k]
        print(f"{k} extrusions bbox: x {b['x'][0]} .. {b['x'][1]}, "
              f"y {b['y'][0]} .. {b['y'][1]}, z {b['z'][0]} .. {b['z'][1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
