"""Benchmark arc files against the straight-line benchmark, per move, in one run (issue 15 item 7).

    python bench/make_bench_file.py          # once: the straight file, ~1.15 M lines from PrusaSlicer
    python bench/bench_arcs.py [--quick] [--preview]

Three files, each with a checkerboard of 10 mm N/S boxes (the map of bench_process.py) so that moves
cross many boundaries:

- ``straight``: bench/out/bench.gcode (PrusaSlicer, straight G1 moves only), the baseline;
- ``arcs``: bench/out/bench_arcs.gcode, written here (deterministic): an ArcWelder-like file over
  the same 120 x 120 mm block, 70 layers of 0.2 mm: two perimeters of four quarter arcs (r 58 mm)
  and wavy infill rows 4 mm apart, each a chain of tangent arcs of 3 mm radius turning 50 degrees
  left and right (2.6 mm long, as ArcWelder fits gyroid-like curves), coordinates rounded to
  3 decimals as ArcWelder writes them (so end points are a hair off the start's circle); all
  extrusions are arcs;
- ``corpus``: tests/corpus/bambustudio1.10_k1max_arcs.gcode, a real BambuStudio file with arc fitting
  (0.9 MB, a sixth of its moves arcs), with the checkerboard in the part frame centred on the part.

For each file ``process`` (jobs=1) runs, then ``check`` of what it wrote (``--preview``: the
preview's toolpath load of it as well), each in fresh subprocesses, best of 3 (``--quick``: 1). A
step's time per move is its CPU time over the motion lines (G0..G3) of the file it read; the figure
judged is that time against the straight file's, measured
in the same run. Target: within 2x of straight moves per move, for process and check on ``arcs``.
CPU time is judged (the machine is shared: it moves less with the other load than wall time); wall
times are printed too.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))
from bench_process import MAP  # noqa: E402  (the checkerboard, bed frame)

STRAIGHT = HERE / "out" / "bench.gcode"
ARCS = HERE / "out" / "bench_arcs.gcode"
CORPUS = ROOT / "tests" / "corpus" / "bambustudio1.10_k1max_arcs.gcode"
TARGET_RATIO = 2.0

CHILD = r"""
import resource, sys, time, json
mode, path, map_path, out = sys.argv[1:5]
import gcodemag, gcodemag.sim, gcodemag.preview.load  # imports are not part of the measurement
def cpu():
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime
t, c = time.perf_counter(), cpu()
if mode == "process":
    gcodemag.process(path, map_path, output=out, jobs=1)
elif mode == "check":
    gcodemag.sim.check(path, map_path)
else:
    gcodemag.preview.load.load_toolpath(path, map_path)
print(json.dumps({"s": time.perf_counter() - t, "cpu_s": cpu() - c}))
"""


def part_map() -> list[str]:
    """The checkerboard of bench_process.py in the part frame: its 120 x 120 x 31 mm extent is
    centred on the part, so the corpus part at X 150 Y 150 meets the same grid of boxes."""
    lines = [line.replace('frame = "bed"', 'frame = "part"') for line in MAP]
    return lines[:3] + ["extent = { min = [40, 40, 0], max = [160, 160, 31] }"] + lines[3:]


def write_arc_file(path: Path) -> None:
    """The ArcWelder-like benchmark file (see the module docstring)."""
    out = ["; ArcWelder-like benchmark file written by bench/bench_arcs.py", "G21", "G90", "M83",
           "G28", "G1 Z0.2 F600"]  # M83 after G90: on Marlin, G90 puts E back to absolute
    e_per_mm = 0.45 * 0.2 / (math.pi * 1.75 ** 2 / 4)  # a 0.45 x 0.2 mm bead of 1.75 mm filament

    def arc(x, y, heading, turn, radius):
        """G3/G2 from (x, y) heading ``heading``, turning by ``turn`` rad (> 0: left) on ``radius``."""
        side = 1.0 if turn > 0 else -1.0
        i = round(-side * radius * math.sin(heading), 3) + 0.0  # + 0.0: no "-0.000"
        j = round(side * radius * math.cos(heading), 3) + 0.0
        cx, cy = x + i, y + j
        a1 = math.atan2(y - cy, x - cx) + turn
        x1, y1 = round(cx + radius * math.cos(a1), 3), round(cy + radius * math.sin(a1), 3)
        out.append(f"{'G3' if turn > 0 else 'G2'} X{x1:.3f} Y{y1:.3f} I{i:.3f} J{j:.3f} "
                   f"E{abs(turn) * radius * e_per_mm:.5f}")
        return x1, y1, heading + turn

    for layer in range(70):
        z = 0.2 * (layer + 1)
        out += [";LAYER_CHANGE", f";Z:{z:.1f}", f"G1 Z{z:.1f} F600", ";TYPE:External perimeter"]
        for r in (58.0, 57.55):  # two perimeters, four quarter arcs each
            x, y, h = 100.0 + r, 100.0, math.pi / 2
            out.append(f"G0 X{x:.3f} Y{y:.3f} F9000")
            out.append("G1 F1800")
            for _ in range(4):
                x, y, h = arc(x, y, h, math.pi / 2, r)
        out.append(";TYPE:Internal infill")
        for row in range(29):  # wavy infill rows, 4 mm apart, alternating direction
            forward = row % 2 == 0
            x, y = (44.0 if forward else 156.0), 44.0 + 4 * row + 0.13 * (layer % 5)
            h = 0.0 if forward else math.pi
            out.append(f"G0 X{x:.3f} Y{y:.3f} F9000")
            out.append("G1 F3000")
            turn = math.radians(25) * (1 if layer % 2 else -1)
            while 44.0 <= x <= 156.0:
                x, y, h = arc(x, y, h, turn, 3.0)
                turn = -2 * turn if abs(turn) < math.radians(40) else -turn
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(out) + "\n")


def motion_lines(path: Path) -> int:
    with open(path, encoding="utf-8", errors="replace") as f:
        return sum(1 for line in f if line[:3] in ("G0 ", "G1 ", "G2 ", "G3 "))


def processed(path: Path) -> Path:
    return HERE / "out" / (path.stem + ".arcsbench.mag.gcode")


def run(mode: str, path: Path, map_path: Path, repeat: int) -> dict:
    """Best of ``repeat`` fresh runs, by CPU time."""
    best = None
    out = processed(path)
    for _ in range(repeat):
        r = subprocess.run([sys.executable, "-c", CHILD, mode, str(path), str(map_path), str(out)],
                           check=True, capture_output=True, text=True, cwd=ROOT)
        res = json.loads(r.stdout.strip().splitlines()[-1])
        if best is None or res["cpu_s"] < best["cpu_s"]:
            best = res
    return best


def main() -> int:
    repeat = 1 if "--quick" in sys.argv else 3
    modes = ["process", "check"] + (["preview load"] if "--preview" in sys.argv else [])
    if not STRAIGHT.exists():
        sys.exit(f"{STRAIGHT} not found: run python bench/make_bench_file.py first")
    write_arc_file(ARCS)
    bed_map, part = HERE / "out" / "checker.toml", HERE / "out" / "checker-part.toml"
    bed_map.write_text("\n".join(MAP) + "\n")
    part.write_text("\n".join(part_map()) + "\n")
    files = {"straight": (STRAIGHT, bed_map), "arcs": (ARCS, bed_map), "corpus": (CORPUS, part)}
    print(f"times: best of {repeat} by CPU; us/move = CPU time per motion line (G0..G3)")
    print(f"{'file':9} {'moves':>9}  {'step':12} {'wall s':>7} {'cpu s':>7} {'us/move':>8} "
          f"{'x straight':>10}")
    ok = True
    for mode in modes:
        base = None
        for name, (path, map_path) in files.items():
            src = path if mode == "process" else processed(path)
            res = run(mode.split()[0], src, map_path, repeat)
            moves = motion_lines(src)
            per = res["cpu_s"] / moves * 1e6
            base = per if name == "straight" else base
            ratio = per / base
            verdict = ""
            if name == "arcs":
                good = ratio <= TARGET_RATIO
                ok &= good
                verdict = f"  {'PASS' if good else 'FAIL'} (target <= {TARGET_RATIO:g}x)"
            print(f"{name:9} {moves:9d}  {mode:12} {res['s']:7.2f} {res['cpu_s']:7.2f} {per:8.2f} "
                  f"{ratio:9.2f}x{verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
