"""Design feedback: a pattern whose moment cancels, and toolpaths that cancel it under ``travel``."""

from __future__ import annotations

import numpy as np

from .moments import in_plane_cancellation

__all__ = ["advice", "travel_cancellation"]

_MIN_SHOWN_R = 0.5     # report a feature group's cancellation from this fraction up


def travel_cancellation(els, m0: float) -> dict[str, tuple[float, float]]:
    """Under the travel model, per feature group (infill, perimeters): (|sum m_xy|, sum |m_xy|) in
    the printer's layer plane, whatever model was chosen (the diagnostic the travel model needs)."""
    out = {}
    names = [f.lower() for f in els.features]
    groups = {"infill": [i for i, f in enumerate(names) if "infill" in f],
              "perimeters": [i for i, f in enumerate(names) if "perimeter" in f or "wall" in f]}
    m = els.axis_l * (els.sign * m0 * els.volume_mm3 * 1e-9)[:, None]
    for g, ids in groups.items():
        sel = np.isin(els.feature, ids) & (els.sign != 0)
        if sel.any():
            out[g] = in_plane_cancellation(m[sel])
    return out


def advice(result, els, moment, m0: float, min_net_r: float) -> list[str]:
    out = []
    net = float(np.linalg.norm(result.moment_a_m2))
    total = result.sum_abs_a_m2
    if total > 0 and net / total < min_net_r:
        out.append(f"the net moment is {net / total * 100:.2f} % of sum |m| (below {min_net_r * 100:g} %): "
                   "the pattern cancels itself, as an ideal symmetric SNNS or NSSN does, so a uniform "
                   "field turns it weakly; what is left comes from the print's asymmetries")
    elif total == 0:
        out.append("no element is magnetised (the coil is off throughout): the file has no coil "
                   "commands, or they are not the profile's")
    for group, (n, s) in travel_cancellation(els, m0).items():
        if s > 0 and 1 - n / s >= _MIN_SHOWN_R:
            tail = ("infill laid in one direction, every line the same way, would keep it"
                    if group == "infill" else "closed loops always cancel under this model")
            what = "perimeter" if group == "perimeters" else group
            out.append(f"under the travel model the slicer's {what} directions cancel "
                       f"{(1 - n / s) * 100:.0f} % of their in-plane moment; {tail}")
    if result.fidelity_r is not None and result.misplaced_mm:
        out.append(f"{result.misplaced_mm:.1f} mm of bead does not get the map's polarity (see check); "
                   "it is counted as printed, with the polarity it gets")
    return out
