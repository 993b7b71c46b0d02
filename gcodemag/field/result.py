"""What :func:`gcodemag.field` found: moments, mass properties, B on lines, a plane and points;
JSON (``to_dict``), the terminal summary (``text``) and a side-by-side comparison of several files."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .material import Material
from .moments import MassProperties, natural_frequency_hz
from .observers import Line, Plane

__all__ = ["FieldResult", "LineResult", "PlaneResult", "compare_text"]


@dataclass
class LineResult:
    line: Line
    b_t: np.ndarray            # (n, 3)

    def to_dict(self) -> dict:
        return {"name": self.line.name, "start_mm": list(self.line.start_mm), "end_mm": list(self.line.end_mm),
                "points_mm": _r(self.line.points()), "distance_mm": _r(self.line.distance_mm()),
                "b_t": _r(self.b_t, 9), "b_abs_t": _r(np.linalg.norm(self.b_t, axis=1), 9)}


@dataclass
class PlaneResult:
    plane: Plane
    b_t: np.ndarray            # (n, n, 3): rows along the plane's second axis, columns its first

    def to_dict(self) -> dict:
        u, v = self.plane.grid()
        return {"axes": self.plane.axes, "side_mm": self.plane.side_mm, "n": self.plane.n,
                "offset_mm": self.plane.offset_mm, "u_mm": _r(u), "v_mm": _r(v),
                "b_t": _r(self.b_t, 9)}


@dataclass
class FieldResult:
    """Moments in A m2 and B in T, in the part frame (``frame``), origin at the part's centre
    (``origin_printer_mm`` in printer coordinates)."""

    file: str
    profile: str
    model: str
    frame: str
    material: Material
    origin_printer_mm: tuple[float, float, float]
    elements: int
    element_mm: float
    switch_mm: float
    sync: str
    moment_a_m2: np.ndarray
    sum_abs_a_m2: float
    by_polarity: dict
    by_domain: dict
    by_layer: dict
    mass: MassProperties
    actuation_t: float
    lines: list[LineResult]
    plane: PlaneResult | None
    points: list
    excluded: dict | None
    fidelity_r: float | None
    misplaced_mm: float | None
    pairs: dict
    notes: list[str] = field(default_factory=list)
    advice: list[str] = field(default_factory=list)
    #: element centres (part frame, mm; a subsample) and their signs, for the picture's beads
    outline: tuple = (np.zeros((0, 3)), np.zeros(0, dtype=np.int8))

    def picture(self, output: str, *, palette: str | None = None) -> str:
        """Write the field picture (.png or .svg): plane map, line profiles, moment per domain/layer."""
        from .render import write_picture
        write_picture(self, output, palette=palette)
        return output

    @property
    def net_a_m2(self) -> float:
        return float(np.linalg.norm(self.moment_a_m2))

    @property
    def net_r(self) -> float:
        """|sum m| / sum |m|: 1 for a uniformly magnetised part, 0 when the pattern cancels."""
        return self.net_a_m2 / self.sum_abs_a_m2 if self.sum_abs_a_m2 > 0 else 0.0

    def dynamics(self) -> dict:
        """m B and fn = sqrt(m B / I)/(2 pi) about each part axis, for the net moment and for the
        paper's reading of m (sum |m| / 2, i.e. M0 V / 2: see the README's note)."""
        out = {"actuation_t": self.actuation_t}
        diag = np.diag(self.mass.inertia_kg_m2)
        for label, m in (("net", self.net_a_m2), ("half_sum", self.sum_abs_a_m2 / 2)):
            out[label] = {"moment_a_m2": m, "stiffness_n_m_rad": m * self.actuation_t,
                          "fn_hz": {a: natural_frequency_hz(m, self.actuation_t, float(i))
                                    for a, i in zip("xyz", diag)}}
        return out

    def to_dict(self) -> dict:
        mat = self.material
        return _clean({
            "file": self.file, "profile": self.profile, "model": self.model, "frame": self.frame,
            "origin_printer_mm": list(self.origin_printer_mm), "sync": self.sync,
            "material": mat.to_dict(), "assumed": _assumed(mat, self.model),
            "elements": self.elements, "element_mm": self.element_mm, "switch_mm": self.switch_mm,
            "moment": {"net_a_m2": self.moment_a_m2.tolist(), "net_abs_a_m2": self.net_a_m2,
                       "sum_abs_a_m2": self.sum_abs_a_m2, "net_r": self.net_r},
            "by_polarity": self.by_polarity, "by_domain": self.by_domain,
            "by_layer": [{"z_mm": z, **v} for z, v in sorted(self.by_layer.items())],
            "mass": self.mass.to_dict(), "dynamics": self.dynamics(),
            "lines": [ln.to_dict() for ln in self.lines],
            "plane": self.plane.to_dict() if self.plane is not None else None,
            "points": [{"point_mm": list(p), "b_t": list(b)} for p, b in self.points],
            "excluded_skirt_and_purge": self.excluded,
            "placement": {"fidelity_r": self.fidelity_r, "misplaced_mm": self.misplaced_mm},
            "pairs": self.pairs, "notes": self.notes, "advice": self.advice})

    def text(self) -> str:
        m, mp = self.moment_a_m2, self.mass
        com = mp.centre_of_mass_mm
        o = self.origin_printer_mm
        out = [f"{self.file}: {self.elements} elements (<= {self.element_mm:g} mm) of the realised "
               f"toolpath (sync {self.sync}); model {self.model}; frame {self.frame}, origin at the part's "
               f"centre X{o[0]:.3f} Y{o[1]:.3f} Z{o[2]:.3f}",
               self.material.text() + " [assumed: " + ", ".join(_assumed(self.material, self.model)) + "]",
               f"moment: net ({m[0]:.4g}, {m[1]:.4g}, {m[2]:.4g}) A m2, |net| {self.net_a_m2:.4g} A m2; "
               f"sum |m| {self.sum_abs_a_m2:.4g} A m2; net/sum {self.net_r * 100:.2f} %",
               f"mass {mp.mass_kg * 1e3:.3f} g ({mp.volume_mm3:.1f} mm3); centre of mass ({com[0]:.3f}, "
               f"{com[1]:.3f}, {com[2]:.3f}) mm; inertia about it Ixx {mp.inertia_kg_m2[0, 0]:.4g}, Iyy "
               f"{mp.inertia_kg_m2[1, 1]:.4g}, Izz {mp.inertia_kg_m2[2, 2]:.4g} kg m2"]
        dyn = self.dynamics()
        for label, what in (("net", "net moment"), ("half_sum", "the paper's reading, sum |m| / 2")):
            d = dyn[label]
            fn = ", ".join(f"{a} {v:.2f}" for a, v in d["fn_hz"].items())
            out.append(f"in {self.actuation_t * 1e3:g} mT, {what} {d['moment_a_m2']:.4g} A m2: m B "
                       f"{d['stiffness_n_m_rad']:.4g} N m/rad, fn {fn} Hz")
        for p in sorted(self.by_polarity):
            v = self.by_polarity[p]
            out.append(f"  {p}: {v['elements']} elements, net {_vec(v['net_a_m2'])} A m2")
        if set(self.by_domain) - set(self.by_polarity):   # a pole map's domains
            out.append("per domain (net moment, A m2):")
            for name, v in self.by_domain.items():
                out.append(f"  {name}: {_vec(v['net_a_m2'])}, sum |m| {v['sum_abs_a_m2']:.4g}")
        for ln in self.lines:
            bb = np.linalg.norm(ln.b_t, axis=1) * 1e3
            out.append(f"B along {ln.line.name}: |B| {bb[0]:.4g} .. {bb[-1]:.4g} mT (max {bb.max():.4g})")
        if self.plane is not None:
            bb = np.linalg.norm(self.plane.b_t, axis=2) * 1e3
            out.append(f"B on the {self.plane.plane.name} ({self.plane.plane.n} x {self.plane.plane.n}): "
                       f"max |B| {bb.max():.4g} mT, median {np.median(bb):.3g} mT")
        for p, b in self.points:
            out.append(f"B at ({p[0]:g}, {p[1]:g}, {p[2]:g}) mm: ({b[0] * 1e3:.4g}, {b[1] * 1e3:.4g}, "
                       f"{b[2] * 1e3:.4g}) mT")
        if self.excluded and self.excluded.get("elements"):
            e = self.excluded
            out.append(f"left out (skirt, brim, purge; --skirt counts them): {e['volume_mm3']:.1f} mm3, "
                       f"net {_vec(e['net_a_m2'])} A m2")
        out.append(f"method: exact cuboids within {self.switch_mm:g} mm of an element, dipoles beyond "
                   f"({self.pairs.get('cuboid_pairs', 0)} + {self.pairs.get('dipole_pairs', 0)} pairs)")
        out += [f"note: {n}" for n in self.notes]
        out += [f"advice: {a}" for a in self.advice]
        return "\n".join(out)


def compare_text(results: Sequence[FieldResult]) -> str:
    """The headline figures of several files side by side."""
    rows = [("file", [r.file for r in results]),
            ("|net m| A m2", [f"{r.net_a_m2:.4g}" for r in results]),
            ("net m (x, y, z)", [_vec(r.moment_a_m2) for r in results]),
            ("sum |m| A m2", [f"{r.sum_abs_a_m2:.4g}" for r in results]),
            ("net / sum", [f"{r.net_r * 100:.2f} %" for r in results]),
            ("mass g", [f"{r.mass.mass_kg * 1e3:.3f}" for r in results])]
    n_lines = min(len(r.lines) for r in results)
    for k in range(n_lines):
        rows.append((f"max |B| {results[0].lines[k].line.name} mT",
                     [f"{np.linalg.norm(r.lines[k].b_t, axis=1).max() * 1e3:.4g}" for r in results]))
    if all(r.plane is not None for r in results):
        rows.append(("max |B| plane mT", [f"{np.linalg.norm(r.plane.b_t, axis=2).max() * 1e3:.4g}"
                                          for r in results]))
    w0 = max(len(k) for k, _ in rows)
    widths = [max(len(v[i]) for _, v in rows) for i in range(len(results))]
    return "\n".join(f"{k:<{w0}}  " + "  ".join(f"{v:>{w}}" for v, w in zip(vals, widths)) for k, vals in rows)


def _assumed(mat: Material, model: str) -> list[str]:
    out = [f"M0 {mat.magnetisation_a_m / 1e3:.0f} kA/m", f"direction model {model}"]
    if mat.magnetisation_given_ka_m is None:
        out.insert(1, "densities, remanence and alignment of [material]")
    return out


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"


def _r(a, digits: int = 6):
    return np.round(np.asarray(a, dtype=float), digits).tolist()


def _clean(obj):
    """JSON-ready: numpy scalars to Python, NaN to None, int keys to strings."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
