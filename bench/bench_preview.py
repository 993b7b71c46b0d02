#!/usr/bin/env python3
"""Benchmark ``gcodemag preview`` on the large benchmark file (issue 4: <= 20 s, HTML <= 20 MB).

    python bench/bench_preview.py [BENCH.gcode]     (default: bench/out/bench.gcode)

Processes the file once with a striped map (bench/out/bench-map.toml, written here; not timed), then
times, in the same run:

- the baseline: a bare read-and-split loop over the processed file (lines read, chunked and parsed
  into move records by :class:`gcodemag.gcode.reader.GcodeReader`), the least any preview must do;
- ``preview`` to HTML, PNG (one layer) and GLB, each from scratch (file read, simulated, drawn).

The baseline and the HTML preview are timed twice and the faster run is kept (a shared machine).

Prints each time, its ratio to the baseline and the output sizes; exits 1 if the HTML preview takes
more than 20 s or the page is larger than 20 MB. Regenerate the input with bench/make_bench_file.py.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

import gcodemag  # noqa: E402
from gcodemag.gcode.reader import GcodeReader  # noqa: E402
from gcodemag.files.inputs import open_gcode_lines  # noqa: E402
from gcodemag.preview import preview  # noqa: E402

# The bench block is 120 x 120 x 30 mm centred at (100, 100): lower half striped along X, upper along Y.
MAP_TOML = """version = 1
frame = "bed"
default = "off"

[[region]]
name = "lower"
box = { min = [40, 40, 0], max = [160, 160, 15] }
stripes = { axis = "x", from = 40.0, to = 160.0, pattern = "SNNS" }

[[region]]
name = "upper"
box = { min = [40, 40, 15], max = [160, 160, 30] }
stripes = { axis = "y", from = 40.0, to = 160.0, pattern = "NSSN" }
"""

LIMIT_S = 20.0
REPEAT = 2
LIMIT_HTML_MB = 20.0


def read_and_split(path: str) -> tuple[float, int]:
    t0 = time.perf_counter()
    reader = GcodeReader(file=path)
    moves = 0
    chunk: list[str] = []
    with open_gcode_lines(path) as lines:
        for raw in lines:
            chunk.append(raw)
            if len(chunk) >= 16384:
                moves += len(reader.read_chunk(chunk).moves)
                chunk = []
    moves += len(reader.read_chunk(chunk).moves)
    return time.perf_counter() - t0, moves


def main(argv: list[str]) -> int:
    src = Path(argv[0]) if argv else HERE / "out" / "bench.gcode"
    if not src.exists():
        print(f"{src} is missing: run python bench/make_bench_file.py")
        return 2
    out = src.parent
    pmap = out / "bench-map.toml"
    if not pmap.exists() or pmap.read_text() != MAP_TOML:
        pmap.write_text(MAP_TOML)
    mag = out / (src.stem + ".mag.gcode")
    if not mag.exists() or mag.stat().st_mtime < max(src.stat().st_mtime, pmap.stat().st_mtime):
        t = time.perf_counter()
        gcodemag.process(str(src), str(pmap), output=str(mag))
        print(f"processed {src.name} -> {mag.name} in {time.perf_counter() - t:.1f} s (not timed)")
    n_lines = sum(1 for _ in open(mag, "rb"))
    # Best of REPEAT: the machine may be shared; the ratio is the figure to compare across machines.
    base_s, moves = min(read_and_split(str(mag)) for _ in range(REPEAT))
    print(f"{mag.name}: {n_lines} lines, {mag.stat().st_size / 1e6:.1f} MB, {moves} moves")
    print(f"baseline read-and-split loop: {base_s:.2f} s")
    failed = False
    for ext, kwargs in (("html", {}), ("png", {"layer": 40}), ("glb", {})):
        target = out / f"bench-preview.{ext}"
        dt = float("inf")
        for _ in range(REPEAT if ext == "html" else 1):
            t = time.perf_counter()
            res = preview(str(mag), str(target), pole_map=str(pmap), **kwargs)
            dt = min(dt, time.perf_counter() - t)
        size_mb = res.bytes / 1e6
        print(f"preview -> {ext}: {dt:.2f} s ({dt / base_s:.2f} x baseline), {size_mb:.2f} MB, "
              f"polarity from {res.toolpath.source}")
        for note in res.notes:
            print(f"    note: {note}")
        if ext == "html" and (dt > LIMIT_S or size_mb > LIMIT_HTML_MB):
            print(f"FAIL: the HTML preview must take <= {LIMIT_S:g} s and be <= {LIMIT_HTML_MB:g} MB")
            failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
