"""Run Klipper's own host in batch mode on a G-code file and read back what the MCU would do.

Klipper (the unmodified copy in ../shared/klipper beside the checkout, GPL-3.0) is built once per test
session in a temporary folder (its build and its C helper write into the tree). Batch mode
(Klipper's docs/Debugging.md) turns the file into the MCU command stream; parsedump.py decodes it.
From that stream: each stepper's step times (queue_step intervals accumulated, the 32-bit clock
unwrapped), hence the head's position at any clock, and each output pin change with its clock.
"""

from __future__ import annotations

import pathlib
import shutil
import subprocess
import sys
from dataclasses import dataclass

import numpy as np

#: ../shared/klipper/klipper beside the checkout (as CI lays it out).
KLIPPER_SRC = pathlib.Path(__file__).resolve().parents[2].parent / "shared" / "klipper" / "klipper"
CLOCK_HZ = 50_000_000           # the linux-process MCU (test/configs/linuxprocess.config)
STEP_MM = {"x": 40 / 3200, "y": 40 / 3200, "z": 8 / 3200, "e": 33.5 / 3200}   # rotation_distance / (200 * 16)
PINS = {"coil_dir": 20, "coil_enable": 21}


def why_not() -> str | None:
    """Why Klipper cannot be built here, or None."""
    if not (KLIPPER_SRC / "klippy" / "klippy.py").exists():
        return f"no Klipper copy at {KLIPPER_SRC} (../shared/klipper beside the checkout)"
    for tool in ("gcc", "make"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed: Klipper's MCU dictionary and C helper need it (apt-get install gcc make)"
    for mod in ("cffi", "greenlet", "jinja2", "markupsafe"):
        try:
            __import__(mod)
        except ImportError:
            return f"klippy needs the Python package {mod} (pip install '.[test]')"
    return None


def build(tmp: pathlib.Path) -> pathlib.Path:
    """Copy Klipper into ``tmp`` and build the linux-process dictionary; return the tree."""
    tree = tmp / "klipper"
    shutil.copytree(KLIPPER_SRC, tree)
    shutil.copy(tree / "test" / "configs" / "linuxprocess.config", tree / ".config")
    for args in (["make", "olddefconfig"], ["make", "-j2"]):
        subprocess.run(args, cwd=tree, check=True, capture_output=True, timeout=600)
    # klippy compiles its C helper (chelper) on first use: do it here, once, not in the first test
    subprocess.run([sys.executable, "-c", "import chelper; chelper.get_ffi()"], cwd=tree / "klippy",
                   check=True, capture_output=True, timeout=600)
    return tree


def printer_cfg(max_velocity, max_accel, max_z_velocity, max_z_accel, e_velocity, e_accel,
                scv=5.0, mcr=0.5, arcs_mm=1.0, retract_mm=0.8, retract_mm_s=35.0) -> str:
    """A cartesian printer on the linux MCU whose limits are the given ones."""
    steppers = ""
    for i, (ax, rot) in enumerate((("x", 40), ("y", 40), ("z", 8))):
        steppers += (f"[stepper_{ax}]\nstep_pin: gpio{3 * i}\ndir_pin: gpio{3 * i + 1}\n"
                     f"enable_pin: gpio{3 * i + 2}\nmicrosteps: 16\nrotation_distance: {rot}\n"
                     f"endstop_pin: gpio{30 + i}\nposition_endstop: 0\nposition_min: -5\n"
                     f"position_max: 250\n\n")
    return f"""[mcu]
serial: /dev/null

[printer]
kinematics: cartesian
max_velocity: {max_velocity}
max_accel: {max_accel}
max_z_velocity: {max_z_velocity}
max_z_accel: {max_z_accel}
square_corner_velocity: {scv}
minimum_cruise_ratio: {mcr}

{steppers}[extruder]
step_pin: gpio9
dir_pin: gpio10
enable_pin: gpio11
microsteps: 16
rotation_distance: 33.5
nozzle_diameter: 0.4
filament_diameter: 1.75
max_extrude_only_velocity: {e_velocity}
max_extrude_only_accel: {e_accel}
max_extrude_only_distance: 500
max_extrude_cross_section: 100
min_extrude_temp: 0
heater_pin: gpio12
sensor_type: EPCOS 100K B57560G104F
sensor_pin: analog0
control: watermark
min_temp: -100
max_temp: 300

[heater_bed]
heater_pin: gpio13
sensor_type: EPCOS 100K B57560G104F
sensor_pin: analog1
control: watermark
min_temp: -100
max_temp: 150

[fan]
pin: gpio14

[output_pin coil_dir]
pin: gpio{PINS['coil_dir']}

[output_pin coil_enable]
pin: gpio{PINS['coil_enable']}

[gcode_arcs]
resolution: {arcs_mm}

[force_move]
enable_force_move: True

[firmware_retraction]
retract_length: {retract_mm}
retract_speed: {retract_mm_s}
unretract_speed: {retract_mm_s}

[display_status]
"""


def klipper_gcode(text: str) -> str:
    """The file as the batch run takes it: batch mode cannot home (SET_KINEMATIC_POSITION at the
    origin instead, where the check puts a G28 too)."""
    out = []
    for line in text.splitlines():
        code = line.split(";", 1)[0].strip().upper()
        out.append("SET_KINEMATIC_POSITION X=0 Y=0 Z=0" if code.startswith("G28") else line)
    return "\n".join(out) + "\n"


@dataclass
class BatchRun:
    pin_changes: list[tuple[str, float, float]]   # (pin, t_s, value) in clock order
    steps: dict[str, tuple[np.ndarray, np.ndarray]]   # axis -> (step times s, position after, mm)
    first_step_s: float
    last_step_s: float

    def position_at(self, t_s: float) -> tuple[float, float]:
        out = []
        for ax in ("x", "y"):
            ts, pos = self.steps[ax]
            j = int(np.searchsorted(ts, t_s, side="right")) - 1
            out.append(float(pos[j]) if j >= 0 else 0.0)
        return out[0], out[1]


def run(tree: pathlib.Path, work: pathlib.Path, gcode: str, cfg: str) -> BatchRun:
    work.mkdir(parents=True, exist_ok=True)
    (work / "printer.cfg").write_text(cfg)
    (work / "in.gcode").write_text(klipper_gcode(gcode))
    d = tree / "out" / "klipper.dict"
    subprocess.run([sys.executable, str(tree / "klippy" / "klippy.py"), str(work / "printer.cfg"),
                    "-i", str(work / "in.gcode"), "-o", str(work / "out.serial"), "-v", "-d", str(d),
                    "-l", str(work / "klippy.log")], check=True, capture_output=True, timeout=600)
    dump = subprocess.run([sys.executable, str(tree / "klippy" / "parsedump.py"), str(d),
                           str(work / "out.serial")], check=True, capture_output=True, text=True,
                          timeout=600).stdout
    return parse(dump)


def _fields(line: str) -> tuple[str, dict[str, int]]:
    parts = line.split()
    kv = {}
    for p in parts[1:]:
        k, _, v = p.partition("=")
        if v.startswith("gpiochip0/gpio"):
            v = v[len("gpiochip0/gpio"):]      # pins print by name; the gpio number is enough here
        try:
            kv[k] = int(v)
        except ValueError:
            pass
    return parts[0], kv


def parse(dump: str) -> BatchRun:
    pin_of_oid, axis_of_oid = {}, {}
    step_pins = {0: "x", 3: "y", 6: "z", 9: "e"}
    pin_names = {v: k for k, v in PINS.items()}
    last = [0]

    def unwrap(c32: int) -> int:
        # parsedump prints 32-bit clocks; the stream is in time order, so pick the nearest 64-bit one
        base = last[0] - (last[0] & 0xFFFFFFFF)
        c = base + c32
        if c < last[0] - (1 << 31):
            c += 1 << 32
        elif c > last[0] + (1 << 31):
            c -= 1 << 32
        return c

    step_t: dict[str, list] = {a: [] for a in "xyze"}
    step_d: dict[str, list] = {a: [] for a in "xyze"}
    clock = {}
    direction = {}
    changes = []
    for line in dump.splitlines():
        if not line or line[0] == "#":
            continue
        name, kv = _fields(line)
        if name == "config_stepper" and "oid" in kv:
            clock.setdefault(kv["oid"], 0)      # a stepper's clock starts at 0 until reset_step_clock
        if name == "config_stepper" and kv.get("step_pin") in step_pins:
            axis_of_oid[kv["oid"]] = step_pins[kv["step_pin"]]
            direction[kv["oid"]] = 1
        elif name == "config_digital_out" and kv.get("pin") in pin_names:
            pin_of_oid[kv["oid"]] = pin_names[kv["pin"]]
        elif name == "reset_step_clock" and kv["oid"] in axis_of_oid:
            c = unwrap(kv["clock"])
            clock[kv["oid"]] = c
            last[0] = max(last[0], c)
        elif name == "set_next_step_dir" and kv["oid"] in axis_of_oid:
            direction[kv["oid"]] = 1 if kv["dir"] else -1
        elif name == "queue_step" and kv["oid"] in axis_of_oid:
            oid, ax = kv["oid"], axis_of_oid[kv["oid"]]
            iv, cnt, add = kv["interval"], kv["count"], kv["add"]
            c0 = clock[oid]
            n = np.arange(cnt)
            t = c0 + np.cumsum(iv + add * n)
            step_t[ax].append(t)
            step_d[ax].append(np.full(cnt, direction[oid]))
            clock[oid] = int(t[-1])
            last[0] = max(last[0], clock[oid])
        elif name == "queue_digital_out" and kv["oid"] in pin_of_oid:
            c = unwrap(kv["clock"])
            last[0] = max(last[0], c)
            changes.append((pin_of_oid[kv["oid"]], c / CLOCK_HZ, kv["on_ticks"]))
    steps = {}
    first_s, last_s = np.inf, 0.0
    for ax in "xyze":
        if step_t[ax]:
            t = np.concatenate(step_t[ax]) / CLOCK_HZ
            pos = np.cumsum(np.concatenate(step_d[ax])) * STEP_MM[ax]
            o = np.argsort(t, kind="stable")
            steps[ax] = (t[o], pos[o])
            first_s, last_s = min(first_s, float(t[o][0])), max(last_s, float(t[o][-1]))
        else:
            steps[ax] = (np.zeros(0), np.zeros(0))
    changes.sort(key=lambda c: c[1])
    return BatchRun(changes, steps, first_s, last_s)
