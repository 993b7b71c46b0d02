#!/usr/bin/env python3
"""Benchmark ``gcodemag field`` (issue 14: capsule sample <= 10 s, the 1.15 M-line file <= 60 s).

    python bench/bench_field.py [BENCH.gcode]     (default: bench/out/bench.gcode, if present)

Processes samples/prusaslicer_capsule.gcode with samples/capsule-nssn-snns.toml (and the benchmark
file with bench_preview's striped map) once, not timed, then times ``gcodemag.field`` with the default
observers, each as a ratio to the bare read-and-split loop over the same processed file in the same
run (best of two: a shared machine), and reports the peak RSS of this process.
"""

from __future__ import annotations

import resource
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE))

import gcodemag  # noqa: E402
from bench_preview import MAP_TOML, read_and_split  # noqa: E402

LIMITS_S = {"capsule": 10.0, "bench": 60.0}
REPEAT = 2


def _time_field(mag: Path, pmap: Path) -> tuple[float, float, object]:
    """Best wall and CPU time of REPEAT runs (the CPU time is the fairer figure on a busy machine)."""
    best, cpu, res = float("inf"), float("inf"), None
    for _ in range(REPEAT):
        t, c = time.perf_counter(), time.process_time()
        res = gcodemag.field(str(mag), str(pmap))
        best, cpu = min(best, time.perf_counter() - t), min(cpu, time.process_time() - c)
    return best, cpu, res


def main(argv: list[str]) -> int:
    cases = []
    tmp = Path(tempfile.mkdtemp(prefix="bench-field-"))
    cap = tmp / "capsule.mag.gcode"
    cap_map = ROOT / "samples" / "capsule-nssn-snns.toml"
    gcodemag.process(str(ROOT / "samples" / "prusaslicer_capsule.gcode"), str(cap_map), output=str(cap))
    cases.append(("capsule", cap, cap_map))
    src = Path(argv[0]) if argv else HERE / "out" / "bench.gcode"
    if src.exists():
        pmap = src.parent / "bench-map.toml"
        if not pmap.exists() or pmap.read_text() != MAP_TOML:
            pmap.write_text(MAP_TOML)
        mag = src.parent / (src.stem + ".mag.gcode")
        if not mag.exists() or mag.stat().st_mtime < max(src.stat().st_mtime, pmap.stat().st_mtime):
            gcodemag.process(str(src), str(pmap), output=str(mag))
        cases.append(("bench", mag, pmap))
    else:
        print(f"{src} is missing (python bench/make_bench_file.py): timing the capsule only")
    failed = False
    for name, mag, pmap in cases:
        base_s, moves = min(read_and_split(str(mag)) for _ in range(REPEAT))
        dt, cpu, res = _time_field(mag, pmap)
        rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"{name}: {moves} moves, {res.elements} elements; split loop {base_s:.2f} s; field "
              f"{dt:.2f} s ({dt / base_s:.1f} x the split loop; {cpu:.2f} s of CPU), "
              f"{res.pairs['cuboid_pairs']} cuboid + "
              f"{res.pairs['dipole_pairs']} dipole pairs; peak RSS so far {rss_mb:.0f} MB")
        if dt > LIMITS_S[name]:
            print(f"FAIL: field on {name} must take <= {LIMITS_S[name]:g} s")
            failed = True
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
