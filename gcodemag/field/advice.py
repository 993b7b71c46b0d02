"""Design feedback: a pattern whose moment cancels, and toolpaths that cancel it under ``travel``."""

from __future__ import annotations

import numpy as np

__all__ = ["advice", "TravelCancellation"]

_MIN_SHOWN_R = 0.5     # report a feature group's cancellation from this fraction up


class TravelCancellation:
    """Under the travel model, per feature group (infill, perimeters): the in-plane (printer xy) net
    moment and sum |m_xy|, whatever model was chosen (the diagnostic the travel model needs);
    summed chunk by chunk."""

    def __init__(self, features: list[str], m0: float):
        names = [f.lower() for f in features]
        self.ids = {"infill": [i for i, f in enumerate(names) if "infill" in f],
                    "perimeters": [i for i, f in enumerate(names) if "perimeter" in f or "wall" in f]}
        self.m0 = m0
        self.sums = {g: [np.zeros(2), 0.0] for g in self.ids}

    def add(self, els) -> None:
        m = els.axis_l[:, :2] * (els.sign * self.m0 * els.volume_mm3 * 1e-9)[:, None]
        for g, ids in self.ids.items():
            sel = np.isin(els.feature, ids) & (els.sign != 0)
            if sel.any():
                self.sums[g][0] += m[sel].sum(axis=0)
                self.sums[g][1] += float(np.linalg.norm(m[sel], axis=1).sum())

    def result(self) -> dict[str, tuple[float, float]]:
        return {g: (float(np.linalg.norm(v[0])), v[1]) for g, v in self.sums.items() if v[1] > 0}


def advice(result, travel: dict[str, tuple[float, float]], min_net_r: float) -> list[str]:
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
    for group, (n, s) in travel.items():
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
