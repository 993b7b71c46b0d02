"""Read and validate a pole map (TOML). Every mistake names the file, the region and the key."""

from __future__ import annotations

import difflib
import math
import tomllib
import unicodedata
from pathlib import Path

import numpy as np

from ..errors import MapError
from .model import POLARITIES, PoleMap, Region, Stripes
from .shapes import Box, Cylinder, Everywhere, Halfspace, MeshShape, Prism

__all__ = ["load_pole_map", "parse_pole_map", "resolve_map"]

_TOP_KEYS = ("version", "frame", "default", "extent", "region")
_REGION_KEYS = ("name", "box", "halfspace", "cylinder", "polygon", "mesh", "everywhere", "polarity",
                "stripes")
_SHAPES = ("box", "halfspace", "cylinder", "polygon", "mesh", "everywhere")
_SHAPE_KEYS = {
    "box": ("min", "max"),
    "halfspace": ("point", "normal"),
    "cylinder": ("base", "axis", "radius", "length"),
    "polygon": ("points", "holes", "z"),
    "mesh": ("file",),
}
_OPTIONAL = {"polygon": ("holes",)}
#: What people write for a polarity, and what they mean (spelling distance would offer "off" for
#: "north" and "s"; the words are few enough to list).
_POLARITY_HINTS = {"n": "N", "north": "N", "+": "N", "up": "N", "s": "S", "south": "S", "down": "S",
                   "none": "off", "0": "off", "false": "off", "no": "off", "unmagnetised": "off",
                   "unmagnetized": "off", "-": "off", "of": "off", "on": "N"}
_STRIPE_KEYS = ("axis", "from", "to", "pattern", "widths")
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
#: Bound on every length and coordinate of a map, in mm (1 km): far beyond any bed, and small
#: enough that squares and sums of them stay finite (a radius of 1e308 overflows when squared).
MAX_MM = 1e6


def _show(value, limit: int = 80) -> str:
    """``repr`` for a message: shortened, and safe on values nested too deep to print."""
    try:
        text = repr(value)
    except RecursionError:
        return f"a {type(value).__name__} nested too deeply"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def load_pole_map(path: str | Path) -> PoleMap:
    """Load a pole map file. Raises :class:`MapError` with file, region and key on any mistake."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MapError(f"cannot read pole map: {exc.strerror}", file=str(path)) from None
    except UnicodeDecodeError:
        raise MapError("pole map is not UTF-8 text", file=str(path)) from None
    return parse_pole_map(text, source=str(path), base_dir=path.parent)


def resolve_map(pole_map) -> PoleMap:
    """A PoleMap as given, or loaded from its path."""
    return pole_map if isinstance(pole_map, PoleMap) else load_pole_map(pole_map)


def parse_pole_map(text: str, *, source: str = "<map>", base_dir: Path | None = None) -> PoleMap:
    """Parse pole-map TOML text (see the README's pole-map reference)."""
    try:
        data = tomllib.loads(text)
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise MapError("TOML nested too deeply (arrays or tables within each other)",
                       file=source) from None
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        line = col = None
        if "(at line " in msg:
            head, _, where = msg.rpartition(" (at line ")
            try:
                ln, _, cl = where.rstrip(")").partition(", column ")
                line, col = int(ln), int(cl)
                msg = head
            except ValueError:
                pass
        src = text.splitlines()[line - 1] if line and line <= len(text.splitlines()) else None
        if _looks_like_gcode(text):
            msg += ("; this file looks like G-code, not a pole map: were the G-code file and "
                    "--pole-map swapped?")
        raise MapError(f"TOML syntax error: {msg}", file=source, line=line, col=col,
                       source_line=src) from None
    return _Builder(source, base_dir or Path(".")).build(data)


def _looks_like_gcode(text: str) -> bool:
    """Most of the first lines are G-code commands (G1 X.., M104 ..) or ';' comments."""
    lines = [ln.strip() for ln in text.splitlines()[:200] if ln.strip()]
    if not lines:
        return False
    code = sum(1 for ln in lines if ln[0] == ";" or (ln[0] in "GMTgmt" and ln[1:2].isdigit()))
    return code >= 0.8 * len(lines)


def _control_char(text: str) -> str | None:
    """The first control, format or line/paragraph separator character, described, or None."""
    for k, c in enumerate(text):
        cat = unicodedata.category(c)
        if cat[0] == "C" or cat in ("Zl", "Zp"):
            return f"the control character {c!r} at position {k + 1}"
    return None


class _Builder:
    def __init__(self, source: str, base_dir: Path) -> None:
        self.source = source
        self.base_dir = base_dir

    def fail(self, where: str, message: str) -> MapError:
        return MapError(f"{where}: {message}", file=self.source)

    def check_keys(self, table: dict, allowed, where: str) -> None:
        for key in table:
            if key not in allowed:
                near = difflib.get_close_matches(key, allowed, n=1, cutoff=0.5)
                hint = f" (did you mean '{near[0]}'?)" if near else f" (valid keys: {', '.join(allowed)})"
                raise self.fail(where, f"unknown key '{key}'{hint}")

    def vec(self, value, where: str, n: int = 3) -> np.ndarray:
        if not isinstance(value, list) or len(value) != n or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            raise self.fail(where, f"expected a list of {n} numbers, got {_show(value)}")
        arr = np.array(value, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.fail(where, f"numbers must be finite, got {_show(value)}")
        if np.any(np.abs(arr) > MAX_MM):
            raise self.fail(where, f"numbers must be within +-{MAX_MM:g} mm, got {_show(value)}")
        return arr

    def num(self, value, where: str, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.fail(where, f"expected a number, got {_show(value)}")
        if positive and value <= 0:
            raise self.fail(where, f"must be > 0, got {value!r}")
        if abs(value) > MAX_MM:
            raise self.fail(where, f"must be within +-{MAX_MM:g} mm, got {value!r}")
        return float(value)

    def polarity(self, value, where: str) -> str:
        if value not in POLARITIES:
            near = _POLARITY_HINTS.get(str(value).strip().lower()) if isinstance(value, str) else None
            raise self.fail(where, f"polarity must be \"N\", \"S\" or \"off\", got {_show(value)}"
                                   + (f" (did you mean \"{near}\"?)" if near else ""))
        return value

    def build(self, data: dict) -> PoleMap:
        self.check_keys(data, _TOP_KEYS, "map")
        version = data.get("version")
        if version is None:
            raise self.fail("key 'version'", "missing: add the line `version = 1` at the top of the map")
        if type(version) is not int or version != 1:  # bool is an int in Python: true == 1
            raise self.fail("key 'version'", f"must be 1, got {_show(version)}")
        frame = data.get("frame", "bed")
        if frame not in ("bed", "part"):
            raise self.fail("key 'frame'", f"must be \"bed\" or \"part\", got {_show(frame)}")
        default = self.polarity(data.get("default", "off"), "key 'default'")
        extent = None
        if "extent" in data:
            ext = data["extent"]
            if not isinstance(ext, dict):
                raise self.fail("key 'extent'", "expected a table { min = [..], max = [..] }")
            self.check_keys(ext, ("min", "max"), "key 'extent'")
            for k in ("min", "max"):
                if k not in ext:
                    raise self.fail("key 'extent'", f"missing '{k}'")
            lo, hi = self.vec(ext["min"], "key 'extent.min'"), self.vec(ext["max"], "key 'extent.max'")
            if np.any(lo > hi):
                raise self.fail("key 'extent'", "min must not exceed max")
            extent = (lo, hi)
        if frame == "part" and extent is None:
            raise self.fail("key 'extent'", "frame = \"part\" needs an 'extent' (the model's bounding "
                                            "box in its own coordinates)")
        raw_regions = data.get("region", [])
        if not isinstance(raw_regions, list):
            raise self.fail("key 'region'", "regions are written as [[region]] tables")
        regions = [self.region(i, r) for i, r in enumerate(raw_regions)]
        seen: set[str] = set()
        for r in regions:  # a set: maps of 100k regions are made by scripts
            if r.name in seen:
                raise self.fail(f'region "{r.name}"', "region names must be unique")
            seen.add(r.name)
        return PoleMap(regions, default, frame, extent, self.source)

    def region(self, i: int, table) -> Region:
        label = f"region {i + 1}"
        if not isinstance(table, dict):
            raise self.fail(label, "expected a table")
        if "name" in table:
            if not isinstance(table["name"], str) or not table["name"]:
                raise self.fail(label, "key 'name' must be a non-empty string")
            bad = _control_char(table["name"])
            if bad is not None:
                # Names are written into G-code comments: a line break would start a G-code line.
                raise self.fail(label, f"key 'name' {table['name']!r} holds {bad}; a name is one "
                                       "line of text")
            label = f'region "{table["name"]}"'
        name = table.get("name", f"region{i + 1}")
        self.check_keys(table, _REGION_KEYS, label)
        shapes = [k for k in _SHAPES if k in table]
        if len(shapes) != 1:
            what = "no shape" if not shapes else "two shapes (" + ", ".join(shapes) + ")"
            raise self.fail(label, f"has {what}; give exactly one of {', '.join(_SHAPES)}")
        pols = [k for k in ("polarity", "stripes") if k in table]
        if len(pols) != 1:
            what = "no polarity" if not pols else "both 'polarity' and 'stripes'"
            raise self.fail(label, f"has {what}; give exactly one of 'polarity' or 'stripes'")
        shape = self.shape(shapes[0], table[shapes[0]], label)
        if pols[0] == "polarity":
            return Region(name, i, shape, polarity=self.polarity(table["polarity"],
                                                                 f"{label}, key 'polarity'"))
        return Region(name, i, shape, stripes=self.stripes(table["stripes"], label))

    def shape(self, kind: str, spec, label: str):
        where = f"{label}, key '{kind}'"
        if kind == "everywhere":
            if spec is not True:
                raise self.fail(where, "must be true")
            return Everywhere()
        if not isinstance(spec, dict):
            raise self.fail(where, "expected a table")
        allowed = _SHAPE_KEYS[kind]
        self.check_keys(spec, allowed, where)
        for k in allowed:
            if k not in spec and k not in _OPTIONAL.get(kind, ()):
                raise self.fail(where, f"missing '{k}'")
        if kind == "box":
            lo, hi = self.vec(spec["min"], where + ".min"), self.vec(spec["max"], where + ".max")
            if np.any(lo > hi):
                raise self.fail(where, f"min {spec['min']} exceeds max {spec['max']}")
            return Box(lo, hi)
        if kind == "halfspace":
            n = self.unit(spec["normal"], where + ".normal", "normal")
            return Halfspace(self.vec(spec["point"], where + ".point"), n)
        if kind == "cylinder":
            a = self.axis(spec["axis"], where + ".axis")
            return Cylinder(self.vec(spec["base"], where + ".base"), a,
                            self.num(spec["radius"], where + ".radius", positive=True),
                            self.num(spec["length"], where + ".length", positive=True))
        if kind == "polygon":
            return self.prism(spec, where)
        return self.mesh(spec["file"], where)

    def axis(self, value, where: str) -> np.ndarray:
        if isinstance(value, str):
            if value.lower() not in _AXES:
                raise self.fail(where, f"axis must be \"x\", \"y\", \"z\" or [ax, ay, az], got {value!r}")
            return np.array(_AXES[value.lower()])
        return self.unit(value, where, "axis")

    def unit(self, value, where: str, what: str) -> np.ndarray:
        """A direction, normalised; refused when it has no length (or none left once normalised)."""
        a = self.vec(value, where)
        norm = float(np.linalg.norm(a))
        u = a / norm if norm > 0 else a
        if norm == 0 or not np.all(np.isfinite(u)) or abs(float(np.linalg.norm(u)) - 1.0) > 1e-9:
            raise self.fail(where, f"{what} must not be zero, got {_show(value)}")
        return u

    def prism(self, spec: dict, where: str) -> Prism:
        from shapely.geometry import Polygon

        def ring(points, w):
            if not isinstance(points, list) or len(points) < 3:
                raise self.fail(w, "a ring needs at least 3 points [[x, y], ...]")
            return [tuple(self.vec(p, w, n=2)) for p in points]

        shell = ring(spec["points"], where + ".points")
        holes = spec.get("holes", [])
        if not isinstance(holes, list):
            raise self.fail(where + ".holes", "expected a list of rings")
        poly = Polygon(shell, [ring(h, where + ".holes") for h in holes])
        if not poly.is_valid:
            from shapely.validation import explain_validity
            raise self.fail(where, f"polygon is not valid: {explain_validity(poly)}")
        z = spec["z"]
        if not isinstance(z, list) or len(z) != 2:
            raise self.fail(where + ".z", "expected [zmin, zmax]")
        z0, z1 = self.num(z[0], where + ".z"), self.num(z[1], where + ".z")
        if z0 > z1:
            raise self.fail(where + ".z", "zmin exceeds zmax")
        return Prism(poly, z0, z1)

    def mesh(self, file, where: str) -> MeshShape:
        if not isinstance(file, str):
            raise self.fail(where + ".file", "expected a path string")
        path = (self.base_dir / file)
        if not path.is_file():
            raise self.fail(where + ".file", f"mesh file not found: {path}")
        import trimesh
        try:
            mesh = trimesh.load(str(path), force="mesh")
        except ModuleNotFoundError as exc:  # 3MF needs lxml and networkx, not installed by default
            raise self.fail(where + ".file", f"cannot read {path.name} ({exc}): 3MF files need "
                                             "pip install 'gcodemag[3mf]'; or export the mesh as "
                                             "STL, OBJ or PLY") from None
        except Exception as exc:  # trimesh raises many types for unreadable files
            raise self.fail(where + ".file", f"cannot read mesh {path}: {exc}") from None
        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise self.fail(where + ".file", f"{path} holds no triangle mesh")
        if not mesh.is_watertight:
            raise self.fail(where + ".file", f"mesh {path} is not closed (watertight); a region "
                                             "needs an inside")
        return MeshShape(mesh)

    def stripes(self, spec, label: str) -> Stripes:
        where = f"{label}, key 'stripes'"
        if not isinstance(spec, dict):
            raise self.fail(where, "expected a table { axis, from, to, pattern }")
        self.check_keys(spec, _STRIPE_KEYS, where)
        for k in ("axis", "from", "to", "pattern"):
            if k not in spec:
                raise self.fail(where, f"missing '{k}'")
        axis = self.axis(spec["axis"], where + ".axis")
        a, b = self.num(spec["from"], where + ".from"), self.num(spec["to"], where + ".to")
        if not b > a:
            raise self.fail(where, f"'to' ({b:g}) must be greater than 'from' ({a:g})")
        pattern = spec["pattern"]
        if not isinstance(pattern, str) or not pattern:
            raise self.fail(where + ".pattern", "expected a string of N, S and - such as \"NSSN\"")
        for pos, ch in enumerate(pattern):
            if ch not in "NS-":
                raise self.fail(where + ".pattern", f"letter {ch!r} at position {pos + 1} of "
                                                    f"{pattern!r} is not N, S or - (off)")
        k = len(pattern)
        if "widths" in spec:
            widths = spec["widths"]
            if not isinstance(widths, list) or len(widths) != k:
                raise self.fail(where + ".widths", f"expected {k} widths, one per pattern letter")
            w = np.array([self.num(x, where + ".widths", positive=True) for x in widths])
            if abs(w.sum() - (b - a)) > 1e-9 * max(1.0, abs(b - a)):
                raise self.fail(where + ".widths", f"widths sum to {w.sum():g}, but to - from is "
                                                   f"{b - a:g}")
            edges = a + np.concatenate([[0.0], np.cumsum(w)])
            edges[-1] = b
        else:
            edges = np.linspace(a, b, k + 1)
        letters = tuple("off" if ch == "-" else ch for ch in pattern)
        return Stripes(axis, edges, letters)
