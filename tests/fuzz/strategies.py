"""Hypothesis strategies for what a user or a slicer can hand gcodemag: G-code, pole maps, profiles.

Mostly well-formed input near the shipped bar map (so that moves are split and coils switched), with
a share of the hostile: odd numbers, Unicode digits, huge values, control characters, coil commands
already in the input, arcs of every kind, mode changes in any order.
"""

from __future__ import annotations

from hypothesis import strategies as st

#: The bar map's bed box (the trust issue's reproducer): x 80..100, y 87.5..92.5, z 0..2, SNNS in x.
BED_MAP = """version = 1
frame = "bed"
default = "off"
[[region]]
name = "bar"
box = { min = [80.0, 87.5, 0.0], max = [100.0, 92.5, 2.0] }
stripes = { axis = "x", from = 80.0, to = 100.0, pattern = "SNNS" }
"""

# Coordinates on the map's boundaries and nearby, so degenerate configurations come up often.
_special_x = st.sampled_from([80.0, 85.0, 90.0, 95.0, 100.0, 79.999, 100.001, 94.9995])
_special_y = st.sampled_from([87.5, 92.5, 90.0, 87.4999])
_special_z = st.sampled_from([0.0, 0.2, 1.0, 2.0, 2.2, 1.9])


def _num(lo, hi, special):
    return st.one_of(special, st.floats(lo, hi, allow_nan=False, allow_infinity=False))


xs, ys, zs = _num(70, 110, _special_x), _num(80, 100, _special_y), _num(-0.5, 3, _special_z)


def _fmt(v: float, decimals: int) -> str:
    return f"{v:.{decimals}f}"


@st.composite
def move(draw, wellformed: bool = False):
    code = draw(st.sampled_from(["G1", "G1", "G1", "G0", "G2", "G3"]))
    d = draw(st.sampled_from([3, 3, 5, 1, 0]))
    words = [code]
    # A well-formed arc is a full circle (no X/Y: it ends where it starts, so the end is on its
    # circle whatever the position); an arc to a random X/Y is a malformed line (exit 2).
    full_circle = wellformed and code in ("G2", "G3")
    if draw(st.booleans()) and not full_circle:
        words.append("X" + _fmt(draw(xs), d))
    if draw(st.booleans()) and not full_circle:
        words.append("Y" + _fmt(draw(ys), d))
    if draw(st.integers(0, 5)) == 0:
        words.append("Z" + _fmt(draw(zs), d))
    if full_circle:  # a centre off the start point
        i = draw(st.floats(0.5, 8)) * draw(st.sampled_from([1, -1]))
        words += ["I" + _fmt(i, 3), "J" + _fmt(draw(st.floats(-8, 8)), 3)]
    elif code in ("G2", "G3"):
        if draw(st.booleans()):
            words += ["I" + _fmt(draw(st.floats(-8, 8)), 3), "J" + _fmt(draw(st.floats(-8, 8)), 3)]
        else:
            words.append("R" + _fmt(draw(st.floats(-8, 8)), 3))
        if draw(st.integers(0, 6)) == 0:
            words.append(f"P{draw(st.integers(0, 3))}")
    if code != "G0" and draw(st.integers(0, 3)) > 0:
        words.append("E" + _fmt(draw(st.floats(-2, 5)), draw(st.sampled_from([5, 4, 2]))))
    if draw(st.integers(0, 3)) == 0:
        words.append(f"F{draw(st.integers(60, 9000))}")
    return " ".join(words)


modal = st.sampled_from([
    "G90", "G91", "M82", "M83", "G92 E0", "G92 X90 Y90", "G92 E10", "G21", "G20", "G28", "G28 X",
    "G10", "G11", "M400", "G4 P10", "G4 S0.1", "M106 S255", "M107", "M600", "M0", "PAUSE", "T0", "T1",
    "M204 S800", "M205 X5", "M201 X500", "M203 X100", "SET_VELOCITY_LIMIT ACCEL=1000",
])
comment = st.sampled_from([
    ";LAYER_CHANGE", ";Z:2", ";Z:0.2", ";TYPE:External perimeter", ";TYPE:Skirt", ";TYPE:Solid infill",
    "; a comment", "(a paren comment)", "G1 X90 (mid) Y90 E1", ";LAYER:3", ";TYPE:WALL-OUTER", "",
])
coil_like = st.sampled_from(["M3 S255", "M4 S255", "M5", "M3", "M4 S0", "M42 P4 S255", "M42 P5 S0",
                             "SET_PIN PIN=coil_enable VALUE=1", "M3 S153"])
hostile = st.one_of(
    st.sampled_from(["G1 X²", "T²", "T128", "G2 X1 Y1 P40000", "G1 X1e308 E1", "G1 E1e308",
                     "G2 I0 J0 E1", "G1 X90 Y90 E0.5e1", "N12 G1 X90*33", "G1 X--1", "G1 XNaN E1",
                     "G1 Xinf E1", "G3 R0 X91 Y91 E1", "G1 F0 X95 E1", "G1 F-5 X95 E1", "\ufeffG1 X90",
                     "G1 X90 Y90 E1 ; gcodemag-split 1/2 of: G28", "M117 héllo", "G1 X" + "9" * 400]),
    st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\r\n"), max_size=30),
)

line = st.one_of(move(), move(), move(), move(), modal, comment, coil_like, hostile)


@st.composite
def program(draw, hostile_share=True):
    """A G-code text: a short start, then random lines; LF or CRLF; maybe no final newline."""
    nl = draw(st.sampled_from(["\n", "\n", "\r\n"]))
    start = ["G21", "G90", draw(st.sampled_from(["M83", "M82"])), "G1 Z0.2 F600", "G1 X85 Y90 F3000"]
    body = draw(st.lists(line if hostile_share else st.one_of(move(True), move(True), modal, comment),
                         min_size=1, max_size=40))
    text = nl.join(start + body)
    if draw(st.booleans()):
        text += nl
    return text


# -- pole maps -------------------------------------------------------------------------------------

_vec = st.lists(st.floats(-50, 150, allow_nan=False), min_size=3, max_size=3)
_pattern = st.text(st.sampled_from("NS-"), min_size=1, max_size=8).map(
    lambda s: s)  # '-' is not a polarity letter: the loader must say so


@st.composite
def region_toml(draw, k):
    kind = draw(st.sampled_from(["box", "halfspace", "cylinder", "polygon", "everywhere"]))
    name = draw(st.one_of(st.just(f"r{k}"), st.text(max_size=12)))
    head = f"[[region]]\nname = {toml_str(name)}\n"
    if kind == "box":
        lo, hi = draw(_vec), draw(_vec)
        shape = f"box = {{ min = {lo}, max = {hi} }}"
    elif kind == "halfspace":
        shape = f"halfspace = {{ point = {draw(_vec)}, normal = {draw(_vec)} }}"
    elif kind == "cylinder":
        r = draw(st.one_of(st.floats(-1, 30), st.just(1e308), st.just(0.0)))
        shape = (f"cylinder = {{ base = {draw(_vec)}, axis = {draw(_vec)}, radius = {r}, "
                 f"length = {draw(st.floats(-5, 40))} }}")
    elif kind == "polygon":
        pts = draw(st.lists(st.lists(st.floats(50, 130), min_size=2, max_size=2), min_size=0, max_size=6))
        shape = f"polygon = {{ points = {pts}, z = [{draw(st.floats(-1, 3))}, {draw(st.floats(-1, 5))}] }}"
    else:
        shape = "everywhere = true"
    if draw(st.booleans()):
        pol = f"polarity = {toml_str(draw(st.sampled_from(['N', 'S', 'off', 'n', 'X', ''])))}"
    else:
        axis = draw(st.sampled_from(['"x"', '"y"', '"z"', "[1, 1, 0]", "[0, 0, 0]", "[1e308, 0, 0]"]))
        pol = (f"stripes = {{ axis = {axis}, from = {draw(st.floats(-10, 120))}, "
               f"to = {draw(st.floats(-10, 120))}, pattern = {toml_str(draw(_pattern))} }}")
    return head + shape + "\n" + pol + "\n"


def toml_str(s: str) -> str:
    return '"' + "".join(c if c.isprintable() and c not in '"\\' else f"\\u{ord(c):04x}" for c in s) + '"'


@st.composite
def pole_map_toml(draw):
    version = draw(st.sampled_from(["1", "1", "1", "2", "true", '"1"']))
    frame = draw(st.sampled_from(['"bed"', '"bed"', '"part"', '"world"']))
    head = f"version = {version}\nframe = {frame}\ndefault = {toml_str(draw(st.sampled_from(['off', 'N', 'x'])))}\n"
    if frame == '"part"' or draw(st.booleans()):
        head += f"extent = {{ min = {draw(_vec)}, max = {draw(_vec)} }}\n"
    regions = [draw(region_toml(k)) for k in range(draw(st.integers(0, 4)))]
    extra = draw(st.sampled_from(["", "", "colour = 1\n", "[[region]]\n", "x = [[[[[[1]]]]]]\n",
                                  "nested = " + "[" * 300 + "]" * 300 + "\n"]))
    return head + extra + "\n".join(regions)


# -- profiles --------------------------------------------------------------------------------------

_values = st.one_of(st.integers(-10, 10 ** 27), st.floats(allow_nan=False), st.booleans(),
                    st.text(max_size=20), st.just([]), st.just("M3 S{duty}\nG28"),
                    st.just("M3 S{duty:>100000000}"), st.just("{duty[0]}"), st.just(5))
_keys = {
    "profile": ["extends", "name", "firmware", "description"],
    "coil": ["n", "s", "off", "sync", "pwm", "min_interval_s", "switch_time_s", "transition_mm"],
    "planner": ["planner_blocks", "junction_deviation_mm", "print_accel_mm_s2", "min_segment_time_s",
                "max_feedrate_mm_s", "jerk_mm_s"],
    "limits": ["max_coil_temp_c", "max_duty_r", "min_fidelity_r", "max_toggles"],
    "thermal": ["heat_capacity_j_k", "r_th_fan_k_w"],
    "stream": ["max_line_bytes", "command_buffer"],
}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return toml_str(v)
    if isinstance(v, float):
        return repr(v) if v == v and abs(v) != float("inf") else "0.0"
    if isinstance(v, list):
        return "[]"
    return str(v)


@st.composite
def profile_toml(draw):
    base = draw(st.sampled_from(["sandraw-s180", "marlin-m42", "klipper", "reprapfirmware"]))
    sections = {"profile": {"name": "fuzz", "extends": base}}
    for _ in range(draw(st.integers(0, 4))):
        sec = draw(st.sampled_from(sorted(_keys)))
        key = draw(st.sampled_from(_keys[sec]))
        sections.setdefault(sec, {})[key] = draw(_values)
    out = []
    for sec, vals in sections.items():
        out.append(f"[{sec}]")
        out += [f"{k} = {_toml_value(v)}" for k, v in vals.items()]
    return "\n".join(out) + "\n"
