#!/usr/bin/env python3
"""Regenerate the real slicer output samples in samples/.

    python samples/make_samples.py            # meshes, all slices, measurements
    python samples/make_samples.py --only prusaslicer_bar cura_bar
    python samples/make_samples.py --check    # only re-measure the committed files

What it does, in order:
  1. builds the test meshes with trimesh into samples/meshes/ (STL, plus AMF files that
     carry per-volume extruder numbers for the two-extruder PrusaSlicer samples);
  2. slices them with PrusaSlicer, Slic3r and CuraEngine (one slicer process at a time),
     using the configs in samples/config/; a slicer that is not installed is skipped with
     a message (Debian: apt-get install prusa-slicer slic3r cura-engine);
  3. measures every G-code file (extrusion bounding boxes in the bed frame, feature
     checks), writes samples/manifest.json and rewrites the generated part of
     samples/README.md.  It exits non-zero if a sample misses a feature it was made for.

Bed frame: all three slicers are made to put the part's XY bounding-box centre at
(100, 100) on a 200 x 200 bed whose origin is the front-left corner (PrusaSlicer
--center, Slic3r --print-center, CuraEngine mesh_position_x/y with
machine_center_is_zero = false).  Z is not shifted: the meshes already stand on z = 0.

CuraEngine needs Cura's fdmprinter.def.json and fdmextruder.def.json, which Debian ships
only in the GUI package `cura`.  They are looked for in $CURA_DEFINITIONS,
/usr/share/cura/resources/definitions and samples/.cura-defs/; if none has them, the
script runs `apt-get download cura` in a temporary folder, unpacks it with dpkg -x and
keeps the two files in samples/.cura-defs/ (git-ignored).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh

HERE = Path(__file__).resolve().parent
MESHES = HERE / "meshes"
CONFIG = HERE / "config"
CURA_CACHE = HERE / ".cura-defs"
README = HERE / "README.md"
MANIFEST = HERE / "manifest.json"

BED_CENTER = (100.0, 100.0)
LAYER = 0.2

# --------------------------------------------------------------------------- meshes


def _annulus(r_in: float, r_out: float, z0: float, z1: float) -> trimesh.Trimesh:
    m = trimesh.creation.annulus(r_min=r_in, r_max=r_out, height=z1 - z0, sections=96)
    m.apply_translation([0.0, 0.0, (z0 + z1) / 2.0])  # annulus is centred on z = 0
    return m


def _cylinder(r: float, z0: float, z1: float) -> trimesh.Trimesh:
    m = trimesh.creation.cylinder(radius=r, height=z1 - z0, sections=96)
    m.apply_translation([0.0, 0.0, (z0 + z1) / 2.0])
    return m


def _box(lo, hi) -> trimesh.Trimesh:
    return trimesh.creation.box(bounds=[lo, hi])


def build_meshes() -> dict[str, trimesh.Trimesh]:
    """All meshes in their own (mesh) frame; min z = 0 for each assembled part."""
    return {
        "bar": _box([0, 0, 0], [20, 5, 2]),
        "bar_left": _box([0, 0, 0], [10, 5, 2]),
        "bar_right": _box([10, 0, 0], [20, 5, 2]),
        "capsule": _annulus(5.0, 7.5, 0.0, 19.0),
        "capsule_lower": _annulus(5.0, 7.5, 0.0, 9.5),
        "capsule_upper": _annulus(5.0, 7.5, 9.5, 19.0),
        "capsule_solid": _cylinder(7.5, 0.0, 19.0),
    }


# Two-extruder assemblies: (AMF name, [(mesh name, extruder number 1-based)]).
ASSEMBLIES = {
    "bar_2tool": [("bar_left", 1), ("bar_right", 2)],
    "capsule_2tool": [("capsule_lower", 1), ("capsule_upper", 2)],
}


def write_amf(path: Path, name: str, volumes: list[tuple[str, trimesh.Trimesh, int]]) -> None:
    """One object, one volume per part; PrusaSlicer reads `slic3r.extruder` per volume."""
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<amf unit="millimeter">',
             '<metadata type="cad">gcodemag samples/make_samples.py</metadata>',
             '<object id="0">', f' <metadata type="name">{name}</metadata>', ' <mesh>',
             '  <vertices>']
    base = 0
    faces = []
    for vname, mesh, extruder in volumes:
        for x, y, z in mesh.vertices:
            lines.append(f"   <vertex><coordinates><x>{x:.6f}</x><y>{y:.6f}</y>"
                         f"<z>{z:.6f}</z></coordinates></vertex>")
        faces.append((vname, extruder, mesh.faces + base))
        base += len(mesh.vertices)
    lines.append('  </vertices>')
    for vname, extruder, f in faces:
        lines += ['  <volume>', f'   <metadata type="name">{vname}</metadata>',
                  f'   <metadata type="slic3r.extruder">{extruder}</metadata>']
        lines += [f"   <triangle><v1>{a}</v1><v2>{b}</v2><v3>{c}</v3></triangle>" for a, b, c in f]
        lines.append('  </volume>')
    lines += [' </mesh>', '</object>', '</amf>']
    path.write_text("\n".join(lines) + "\n")


def write_meshes(meshes: dict[str, trimesh.Trimesh]) -> None:
    MESHES.mkdir(exist_ok=True)
    for name, m in meshes.items():
        assert m.is_watertight, name
        m.export(MESHES / f"{name}.stl")
    for name, parts in ASSEMBLIES.items():
        write_amf(MESHES / f"{name}.amf", name,
                  [(p, meshes[p], ex) for p, ex in parts])


def part_mesh_bounds(meshes, part: str) -> np.ndarray:
    names = [p for p, _ in ASSEMBLIES[part]] if part in ASSEMBLIES else [part]
    b = np.array([meshes[n].bounds for n in names])
    return np.array([b[:, 0].min(axis=0), b[:, 1].max(axis=0)])


def bed_offset(meshes, part: str) -> tuple[float, float, float]:
    """Bed = mesh + offset: the slicers centre the part's XY bounding box on BED_CENTER."""
    lo, hi = part_mesh_bounds(meshes, part)
    return (BED_CENTER[0] - (lo[0] + hi[0]) / 2, BED_CENTER[1] - (lo[1] + hi[1]) / 2, -lo[2])


# --------------------------------------------------------------------------- variants


@dataclass
class Variant:
    name: str           # output file stem
    slicer: str         # prusaslicer | slic3r | cura
    part: str           # key of build_meshes() or ASSEMBLIES
    args: list[str] = field(default_factory=list)   # extra slicer options; a file
    #                   name after --load is looked up in samples/config/
    checks: list[str] = field(default_factory=list)  # features the file must show
    note: str = ""


PS_CHECKS = ["limits", "prusa_time"]
VARIANTS = [
    Variant("prusaslicer_bar", "prusaslicer", "bar", [], PS_CHECKS + ["absE"],
            "bar, marlin2, absolute E, machine limits emitted"),
    Variant("prusaslicer_capsule", "prusaslicer", "capsule", [], PS_CHECKS + ["absE"],
            "capsule coat, marlin2, absolute E, machine limits emitted"),
    Variant("prusaslicer_capsule_relE", "prusaslicer", "capsule",
            ["--load", "prusaslicer_relE.ini"], PS_CHECKS + ["relE"],
            "capsule coat, marlin2, relative E (M83)"),
    Variant("prusaslicer_capsule_vase", "prusaslicer", "capsule_solid",
            ["--spiral-vase", "--perimeters", "1", "--top-solid-layers", "0",
             "--fill-density", "0%"], PS_CHECKS + ["vase"],
            "solid cylinder r 7.5 h 19 as spiral vase: one wall, Z rises along the extrusions "
            "after the 3 bottom layers"),
    Variant("prusaslicer_bar_fwretract", "prusaslicer", "bar",
            ["--use-firmware-retraction"], PS_CHECKS + ["fwretract"],
            "bar, marlin2, firmware retraction (bare G10/G11)"),
    Variant("prusaslicer_bar_reprap", "prusaslicer", "bar",
            ["--gcode-flavor", "reprapfirmware", "--load", "prusaslicer_relE.ini"],
            ["prusa_time", "relE"], "bar, reprapfirmware flavor, relative E"),
    Variant("prusaslicer_bar_smoothie", "prusaslicer", "bar",
            ["--gcode-flavor", "smoothie"], ["prusa_time", "absE"],
            "bar, smoothie flavor, absolute E"),
    Variant("prusaslicer_bar_2tool", "prusaslicer", "bar_2tool", [], PS_CHECKS + ["tools"],
            "bar halves: x<10 extruder 1 (T0), x>10 extruder 2 (T1); no wipe tower"),
    Variant("prusaslicer_capsule_2tool", "prusaslicer", "capsule_2tool", [],
            PS_CHECKS + ["tools"],
            "capsule split at z=9.5: lower extruder 1 (T0), upper extruder 2 (T1)"),
    Variant("slic3r_bar", "slic3r", "bar", [], ["absE"], "bar, Slic3r 1.3 reprap flavor"),
    Variant("slic3r_capsule", "slic3r", "capsule", [], ["absE"],
            "capsule coat, Slic3r 1.3 reprap flavor"),
    Variant("cura_bar", "cura", "bar", [], ["absE"], "bar, CuraEngine, Marlin flavor"),
    Variant("cura_capsule", "cura", "capsule", [], ["absE"],
            "capsule coat, CuraEngine, Marlin flavor"),
    Variant("cura_bar_2tool", "cura", "bar_2tool", [], ["absE", "tools"],
            "bar halves: left mesh extruder 0 (T0), right mesh extruder 1 (T1)"),
    Variant("cura_capsule_2tool", "cura", "capsule_2tool", [], ["absE", "tools"],
            "capsule split at z=9.5: lower extruder 0 (T0), upper extruder 1 (T1)"),
]
# Arc fitting (G2/G3) needs PrusaSlicer >= 2.6 (--arc-fitting); Debian bookworm has 2.5.0,
# whose option list has no arc fitting, so there is no prusaslicer_bar_arcs sample.

# --------------------------------------------------------------------------- slicers


def run(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if p.returncode != 0:
        sys.stderr.write(p.stdout[-3000:] + p.stderr[-3000:])
        raise RuntimeError(f"command failed ({p.returncode}): {' '.join(cmd[:6])} ...")
    return p


def slicer_versions() -> dict[str, str]:
    out = {}
    if shutil.which("prusa-slicer"):
        p = subprocess.run(["prusa-slicer", "--help"], capture_output=True, text=True)
        m = re.search(r"PrusaSlicer-\S+", p.stdout + p.stderr)
        out["prusaslicer"] = m.group(0) if m else "PrusaSlicer (version unknown)"
    if shutil.which("slic3r"):
        p = subprocess.run(["slic3r", "--version"], capture_output=True, text=True)
        out["slic3r"] = "Slic3r " + (p.stdout + p.stderr).strip().splitlines()[-1]
    if shutil.which("CuraEngine"):
        p = subprocess.run(["CuraEngine", "help"], capture_output=True, text=True)
        m = re.search(r"Cura_SteamEngine version (\S+)", p.stdout + p.stderr)
        out["cura"] = "CuraEngine " + (m.group(1) if m else "(version unknown)")
    for key, pkg in (("prusaslicer", "prusa-slicer"), ("slic3r", "slic3r"),
                     ("cura", "cura-engine")):
        if key in out:
            p = subprocess.run(["dpkg-query", "-W", "-f=${Version}", pkg],
                               capture_output=True, text=True)
            if p.returncode == 0:
                out[key] += f" (Debian package {pkg} {p.stdout.strip()})"
    return out


def slice_prusaslicer(v: Variant, out: Path) -> None:
    cmd = ["prusa-slicer", "--export-gcode", "--loglevel", "1",
           "--load", str(CONFIG / "prusaslicer_base.ini")]
    if v.part in ASSEMBLIES:
        cmd += ["--load", str(CONFIG / "prusaslicer_2tool.ini")]
        model = MESHES / f"{v.part}.amf"
    else:
        model = MESHES / f"{v.part}.stl"
    args = list(v.args)
    for i, x in enumerate(args[:-1]):
        if x == "--load":
            args[i + 1] = str(CONFIG / args[i + 1])
    cmd += args + ["--center", f"{BED_CENTER[0]:g},{BED_CENTER[1]:g}",
                     "--output", str(out), str(model)]
    run(cmd)


def slice_slic3r(v: Variant, out: Path) -> None:
    cmd = ["slic3r", "--load", str(CONFIG / "slic3r_base.ini")] + v.args + [
        "--print-center", f"{BED_CENTER[0]:g},{BED_CENTER[1]:g}",
        "-o", str(out), str(MESHES / f"{v.part}.stl")]
    run(cmd)


def _cura_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def find_cura_definitions() -> Path | None:
    need = ("fdmprinter.def.json", "fdmextruder.def.json")
    places = [os.environ.get("CURA_DEFINITIONS", ""), "/usr/share/cura/resources/definitions",
              str(CURA_CACHE)]
    for d in places:
        if d and all((Path(d) / n).is_file() for n in need):
            return Path(d)
    if not (shutil.which("apt-get") and shutil.which("dpkg")):
        return None
    print("  fetching Cura's definition files: apt-get download cura (Debian package)")
    with tempfile.TemporaryDirectory() as tmp:
        p = subprocess.run(["apt-get", "download", "cura"], cwd=tmp,
                           capture_output=True, text=True)
        debs = list(Path(tmp).glob("cura_*.deb"))
        if p.returncode != 0 or not debs:
            print("  apt-get download cura failed:", (p.stderr or p.stdout).strip()[-500:])
            return None
        subprocess.run(["dpkg", "-x", str(debs[0]), str(Path(tmp) / "x")], check=True)
        found = list((Path(tmp) / "x").rglob("fdmprinter.def.json"))
        if not found:
            return None
        CURA_CACHE.mkdir(exist_ok=True)
        for n in need:
            shutil.copy2(found[0].parent / n, CURA_CACHE / n)
    return CURA_CACHE


def slice_cura(v: Variant, out: Path, meshes, defs: Path) -> None:
    cfg = json.loads((CONFIG / "cura_settings.json").read_text())
    two = v.part in ASSEMBLIES
    glob = dict(cfg["global"])
    if two:
        glob.update(cfg["two_tool"])
    ox, oy, _ = bed_offset(meshes, v.part)
    # CuraEngine puts mesh point p at p + (machine_width/2, machine_depth/2) + mesh_position.
    pos_x = ox - glob["machine_width"] / 2
    pos_y = oy - glob["machine_depth"] / 2
    with tempfile.TemporaryDirectory() as tmp:
        for n in ("fdmprinter.def.json", "fdmextruder.def.json"):
            shutil.copy2(defs / n, tmp)
        for f in (CONFIG / "cura").glob("*.def.json"):
            shutil.copy2(f, tmp)
        printer = "gcodemag_2tool.def.json" if two else "fdmprinter.def.json"
        cmd = ["CuraEngine", "slice", "-j", str(Path(tmp) / printer)]
        for k, val in glob.items():
            cmd += ["-s", f"{k}={_cura_value(val)}"]
        n_ext = 2 if two else 1
        for e in range(n_ext):
            cmd += [f"-e{e}"]
            for k, val in cfg["extruder"].items():
                cmd += ["-s", f"{k}={_cura_value(val)}"]
        parts = ([(p, ex - 1) for p, ex in ASSEMBLIES[v.part]] if two else [(v.part, 0)])
        for name, e in parts:
            # copied next to the definitions so that ;MESH: names the file, not a path
            shutil.copy2(MESHES / f"{name}.stl", tmp)
            cmd += [f"-e{e}", "-l", f"{name}.stl",
                    "-s", f"mesh_position_x={pos_x:g}", "-s", f"mesh_position_y={pos_y:g}",
                    "-s", "mesh_position_z=0"]
        cmd += v.args + ["-o", str(out)]
        run(cmd, cwd=tmp)


# --------------------------------------------------------------------------- measuring

SKIP_TYPES = {"Custom", "Skirt/Brim", "Skirt", "SKIRT", "Brim", "BRIM", "Wipe tower",
              "PRIME-TOWER", "PRIME_TOWER"}
LAYER_MARK = re.compile(r"^;(LAYER_CHANGE|LAYER:-?\d+)")
WORD = re.compile(r"([A-Za-z])\s*([-+]?(?:\d+\.?\d*|\.\d+))")


def measure(path: Path) -> dict:
    """Parse a G-code file the way Marlin would and measure its extrusion moves.

    An extrusion move is a G0/G1/G2/G3 whose E advances (absolute or relative, after
    G92) while X or Y changes.  'part' leaves out the start/end G-code (everything before
    the first layer marker, when the slicer writes one), moves labelled as skirt, brim,
    custom or wipe tower, and first-layer moves outside the footprint of the layers above
    (Slic3r 1.3 labels nothing, so this is how its skirt is left out).
    """
    text = path.read_bytes()
    st = dict(x=0.0, y=0.0, z=0.0, e=0.0)
    rel_xyz = False
    e_mode_rel = False   # M83
    rel_all = False      # G91 (Marlin: also makes E relative until G90)
    tool = "T0"
    ftype = None
    seen_layer_marker = False
    decoded = text.decode("utf-8", "replace")
    has_layer_markers = re.search(r"^;(LAYER_CHANGE|LAYER:-?\d+)", decoded, re.M) is not None
    moves = []  # (x0, y0, x1, y1, z, tool, type, in_print, z_changed)
    counts = dict(lines=0, g10=0, g11=0, m82=0, m83=0, arcs=0, t_changes=0, g92_e=0)
    tools_seen = []
    for raw in decoded.splitlines():
        counts["lines"] += 1
        line = raw.strip()
        if line.startswith(";"):
            if line.startswith(";TYPE:"):
                ftype = line[6:].strip()
            elif LAYER_MARK.match(line):
                seen_layer_marker = True
            continue
        code = line.split(";", 1)[0].strip()
        if not code:
            continue
        head = code.split()[0].upper()
        if re.fullmatch(r"T\d+", head):
            counts["t_changes"] += 1
            tool = head
            if head not in tools_seen:
                tools_seen.append(head)
            continue
        if head in ("G90",):
            rel_xyz = rel_all = False
        elif head == "G91":
            rel_xyz = rel_all = True
        elif head == "M82":
            counts["m82"] += 1
            e_mode_rel = False
        elif head == "M83":
            counts["m83"] += 1
            e_mode_rel = True
        elif head == "G10" and not re.search(r"[PLR]", code[3:]):
            counts["g10"] += 1
        elif head == "G11":
            counts["g11"] += 1
        elif head == "G92":
            w = dict((a.upper(), float(b)) for a, b in WORD.findall(code[3:]))
            if not w:
                w = dict(X=0.0, Y=0.0, Z=0.0, E=0.0)
            for a in "XYZE":
                if a in w:
                    st[a.lower()] = w[a]
            if "E" in w:
                counts["g92_e"] += 1
        elif head in ("G0", "G1", "G00", "G01", "G2", "G3", "G02", "G03"):
            if head in ("G2", "G3", "G02", "G03"):
                counts["arcs"] += 1
            w = dict((a.upper(), float(b)) for a, b in WORD.findall(code[len(head):]))
            x0, y0, z0, e0 = st["x"], st["y"], st["z"], st["e"]
            for a in "XYZ":
                if a in w:
                    st[a.lower()] = (st[a.lower()] + w[a]) if rel_xyz else w[a]
            de = 0.0
            if "E" in w:
                if rel_all or e_mode_rel:
                    de = w["E"]
                    st["e"] += de
                else:
                    de = w["E"] - e0
                    st["e"] = w["E"]
            if de > 1e-9 and (st["x"] != x0 or st["y"] != y0):
                in_print = seen_layer_marker or not has_layer_markers
                moves.append((x0, y0, st["x"], st["y"], st["z"], tool, ftype, in_print,
                              st["z"] != z0))
    res = dict(file=path.name, bytes=len(text), **counts, tools=tools_seen,
               extrusion_moves=len(moves),
               z_changing_extrusions=sum(1 for m in moves if m[8]))
    if not moves:
        return res
    res["all"] = _bbox([m for m in moves])
    cand = [m for m in moves if m[7] and m[6] not in SKIP_TYPES]
    zmin = min(m[4] for m in cand)
    upper = [m for m in cand if m[4] > zmin + 1e-6]
    if upper:
        ub = _bbox(upper)
        tol = 0.5

        def inside(m):
            return all(ub["x"][0] - tol <= x <= ub["x"][1] + tol for x in (m[0], m[2])) and \
                all(ub["y"][0] - tol <= y <= ub["y"][1] + tol for y in (m[1], m[3]))
        part = upper + [m for m in cand if m[4] <= zmin + 1e-6 and inside(m)]
    else:
        part = cand
    res["part"] = _bbox(part)
    res["part_extrusion_moves"] = len(part)
    # XY centre and radii (meaningful for the capsule tube)
    pts = np.array([(m[0], m[1]) for m in part] + [(m[2], m[3]) for m in part])
    cx = (res["part"]["x"][0] + res["part"]["x"][1]) / 2
    cy = (res["part"]["y"][0] + res["part"]["y"][1]) / 2
    r = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)
    res["part_center_xy"] = [round(cx, 3), round(cy, 3)]
    res["part_radius_min_max"] = [round(float(r.min()), 3), round(float(r.max()), 3)]
    res["part_layer_z_values"] = len({round(m[4], 3) for m in part})
    if len(tools_seen) > 1 or any(m[5] != "T0" for m in part):
        res["part_by_tool"] = {t: _bbox([m for m in part if m[5] == t])
                               for t in sorted({m[5] for m in part})}
    return res


def _bbox(ms) -> dict:
    xs = [v for m in ms for v in (m[0], m[2])]
    ys = [v for m in ms for v in (m[1], m[3])]
    zs = [m[4] for m in ms]
    r = lambda a: round(float(a), 3)  # noqa: E731
    return dict(x=[r(min(xs)), r(max(xs))], y=[r(min(ys)), r(max(ys))],
                z=[r(min(zs)), r(max(zs))])


def check(v: Variant, res: dict, text: str) -> list[str]:
    bad = []
    if res.get("extrusion_moves", 0) == 0:
        bad.append("no extrusion moves")
    for c in v.checks:
        ok = {
            "limits": all(re.search(rf"^{m}\b", text, re.M) for m in
                          ("M201", "M203", "M204", "M205")),
            "prusa_time": "; estimated printing time (normal mode)" in text,
            "absE": res["m82"] > 0 and res["m83"] == 0,
            "relE": res["m83"] > 0,
            "vase": res["z_changing_extrusions"] > 100,
            "fwretract": res["g10"] > 0 and res["g11"] > 0,
            "arcs": res["arcs"] > 0,
            "tools": {"T0", "T1"} <= set(res["tools"]),
        }[c]
        if not ok:
            bad.append(c)
    return bad


# --------------------------------------------------------------------------- README


def fmt_range(a) -> str:
    return f"{a[0]:g} .. {a[1]:g}"


def readme_table(manifest: dict) -> str:
    L = []
    L.append("Slicers used for this run:\n")
    for k, val in manifest["slicers"].items():
        L.append(f"- {k}: {val}")
    L.append("")
    L.append("| file | slicer | lines | bytes | what |")
    L.append("|---|---|---:|---:|---|")
    for s in manifest["samples"]:
        L.append(f"| `{s['file']}` | {s['slicer']} | {s['lines']} | {s['bytes']} | {s['note']} |")
    L.append("")
    L.append("Measured from the G-code (bed frame, mm; Z is the nozzle Z of the extrusion "
             "moves, i.e. the top of each layer). *part* = the part's own extrusions "
             "(no start/end code, skirt, intro line); *all* = every extrusion move.\n")
    L.append("| file | part X | part Y | part Z | part XY centre | r min/max | all X | all Y |")
    L.append("|---|---|---|---|---|---|---|---|")
    for s in manifest["samples"]:
        m = s
        if "part" not in m:
            L.append(f"| `{m['file']}` | - | - | - | - | - | - | - |")
            continue
        p, a = m["part"], m["all"]
        L.append(f"| `{m['file']}` | {fmt_range(p['x'])} | {fmt_range(p['y'])} | "
                 f"{fmt_range(p['z'])} | {m['part_center_xy'][0]:g}, {m['part_center_xy'][1]:g}"
                 f" | {m['part_radius_min_max'][0]:g} / {m['part_radius_min_max'][1]:g} | "
                 f"{fmt_range(a['x'])} | {fmt_range(a['y'])} |")
    two = [s for s in manifest["samples"] if "part_by_tool" in s]
    if two:
        L.append("")
        L.append("Two-extruder files, part extrusions per tool:\n")
        L.append("| file | tool | X | Y | Z |")
        L.append("|---|---|---|---|---|")
        for s in two:
            for t, b in s["part_by_tool"].items():
                L.append(f"| `{s['file']}` | {t} | {fmt_range(b['x'])} | {fmt_range(b['y'])} |"
                         f" {fmt_range(b['z'])} |")
    L.append("")
    L.append("Feature counts:\n")
    L.append("| file | extrusion moves | Z-changing extrusions | M82 | M83 | G10 | G11 | "
             "G2/G3 | T changes | tools |")
    L.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---|")
    for s in manifest["samples"]:
        L.append(f"| `{s['file']}` | {s['extrusion_moves']} | {s['z_changing_extrusions']} | "
                 f"{s['m82']} | {s['m83']} | {s['g10']} | {s['g11']} | {s['arcs']} | "
                 f"{s['t_changes']} | {' '.join(s['tools']) or '-'} |")
    if manifest.get("skipped"):
        L.append("")
        L.append("Skipped in this run:\n")
        for k, why in manifest["skipped"].items():
            L.append(f"- `{k}`: {why}")
    return "\n".join(L)


def update_readme(manifest: dict) -> None:
    begin, end = "<!-- BEGIN GENERATED by make_samples.py -->", "<!-- END GENERATED -->"
    body = f"{begin}\n{readme_table(manifest)}\n{end}"
    if README.exists():
        t = README.read_text()
        if begin in t and end in t:
            t = t[:t.index(begin)] + body + t[t.index(end) + len(end):]
        else:
            t = t.rstrip() + "\n\n" + body + "\n"
    else:
        t = "# Slicer output samples\n\n" + body + "\n"
    README.write_text(t)


# --------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--only", nargs="*", help="sample names to (re)slice")
    ap.add_argument("--check", action="store_true",
                    help="do not slice; re-measure the existing files")
    a = ap.parse_args(argv)

    meshes = build_meshes()
    if not a.check:
        write_meshes(meshes)
    versions = slicer_versions()
    skipped = {}
    cura_defs = None
    if not a.check and "cura" in versions:
        cura_defs = find_cura_definitions()
        if cura_defs is None:
            print("CuraEngine found but not Cura's definition files: Cura samples skipped")
    old = json.loads(MANIFEST.read_text()) if MANIFEST.exists() else {}
    old_by_file = {s["file"]: s for s in old.get("samples", [])}
    samples = []
    failed = []
    for v in VARIANTS:
        out = HERE / f"{v.name}.gcode"
        todo = not a.check and (not a.only or v.name in a.only)
        if todo:
            why = None
            if v.slicer not in versions:
                why = {"prusaslicer": "prusa-slicer", "slic3r": "slic3r",
                       "cura": "CuraEngine"}[v.slicer] + " not installed"
            elif v.slicer == "cura" and cura_defs is None:
                why = "Cura definition files (fdmprinter.def.json) not found"
            if why:
                print(f"SKIP {v.name}: {why}")
                skipped[v.name] = why
            else:
                print(f"slicing {v.name} ({v.slicer}) ...", flush=True)
                if v.slicer == "prusaslicer":
                    slice_prusaslicer(v, out)
                elif v.slicer == "slic3r":
                    slice_slic3r(v, out)
                else:
                    slice_cura(v, out, meshes, cura_defs)
        if not out.exists():
            continue
        res = measure(out)
        text = out.read_text(errors="replace")
        bad = check(v, res, text)
        if bad:
            failed.append((v.name, bad))
        ver = versions.get(v.slicer) if todo else old_by_file.get(out.name, {}).get("version")
        m_lo, m_hi = part_mesh_bounds(meshes, v.part)
        off = bed_offset(meshes, v.part)
        samples.append(dict(
            res, name=v.name, slicer=v.slicer, version=ver or versions.get(v.slicer, "?"),
            part_mesh=v.part, note=v.note, args=v.args, checks=v.checks,
            checks_failed=bad,
            mesh_bounds=[[round(float(c), 3) for c in m_lo], [round(float(c), 3) for c in m_hi]],
            bed_offset=[round(c, 3) for c in off],
            expected_bed_bounds=[[round(float(m_lo[i] + off[i]), 3) for i in range(3)],
                                 [round(float(m_hi[i] + off[i]), 3) for i in range(3)]]))
        p = samples[-1].get("part")
        print(f"  {out.name}: {res['lines']} lines, {res['bytes']} bytes"
              + (f", part x {p['x']} y {p['y']} z {p['z']}" if p else "")
              + (f"  FAILED: {bad}" if bad else ""))
    manifest = dict(
        note="Generated by samples/make_samples.py; bed frame = mesh + bed_offset. "
             "'part' bbox: the part's extrusion moves as printed (G-code X/Y of the path, "
             "nozzle Z), 'all': every extrusion move.",
        slicers=versions, skipped=skipped, samples=samples)
    MANIFEST.write_text(json.dumps(manifest, indent=1) + "\n")
    update_readme(manifest)
    for name, bad in failed:
        print(f"CHECK FAILED {name}: missing {', '.join(bad)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
