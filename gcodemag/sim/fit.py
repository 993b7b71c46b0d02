"""``gcodemag coil fit``: thermal resistance, heat capacity (and R20) from a measured heating curve.

The lumped model of :mod:`.thermal`, ``C dT/dt = P - (T - T_amb) / R_th``, integrated from the first
sample, is linear in ``1/C``, ``1/(R_th C)`` and ``T_amb/(R_th C)``:

    T(t) - T(0) = (1/C) int P dt - (1/(R_th C)) int T dt + (T_amb/(R_th C)) t

so one least-squares solve gives all three. Integrals (not derivatives) of the measured curve keep the
fit robust to sensor noise. Power comes from the columns present: ``voltage_v * current_a``, else
``current_a^2 R(T)``, else the profile's current throughout, with ``R(T) = R20 (1 + alpha (T - 20))``.
With voltage and current the coil's resistance is measured too and R20 is fitted (alpha from the
profile).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass

import numpy as np

from ..errors import CheckError
from ..profiles import Profile

__all__ = ["read_heating_csv", "fit_coil", "CoilFit"]

_ALIASES = {
    "time_s": ("time_s", "t_s", "time", "t"),
    "temp_c": ("temp_c", "temperature_c", "temp", "t_c"),
    "current_a": ("current_a", "i_a", "current"),
    "voltage_v": ("voltage_v", "v_v", "voltage"),
    "resistance_ohm": ("resistance_ohm", "r_ohm", "resistance"),
}


def read_heating_csv(path: str) -> dict[str, np.ndarray]:
    """Read a heating/cooling curve. Columns by header name (see :data:`_ALIASES`)."""
    try:
        with open(path, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
    except FileNotFoundError:
        raise CheckError("no such file", file=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CheckError(f"cannot read: {exc}", file=path) from None
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise CheckError("empty CSV file", file=path)
    header = [h.strip().lower() for h in rows[0]]
    cols: dict[str, int] = {}
    for key, names in _ALIASES.items():
        for nm in names:
            if nm in header:
                cols[key] = header.index(nm)
                break
    for need in ("time_s", "temp_c"):
        if need not in cols:
            raise CheckError(f"CSV header needs a '{need}' column (found: {', '.join(header)})",
                             file=path, line=1)
    data = {k: [] for k in cols}
    for ln, r in enumerate(rows[1:], start=2):
        for k, c in cols.items():
            try:
                data[k].append(float(r[c]))
            except (IndexError, ValueError):
                raise CheckError(f"column '{header[c]}': not a number: "
                                 f"{r[c] if c < len(r) else '(missing)'!r}", file=path, line=ln,
                                 source_line=",".join(r)) from None
    out = {k: np.asarray(v) for k, v in data.items()}
    if len(out["time_s"]) < 5:
        raise CheckError("need at least 5 samples to fit", file=path)
    if np.any(np.diff(out["time_s"]) <= 0):
        k = int(np.nonzero(np.diff(out["time_s"]) <= 0)[0][0]) + 3
        raise CheckError("time_s must increase from row to row", file=path, line=k)
    return out


@dataclass(frozen=True, slots=True)
class CoilFit:
    r_th_k_w: float
    heat_capacity_j_k: float
    ambient_c: float
    r20_ohm: float | None          # fitted (voltage and current given), else None
    alpha_per_k: float
    rms_c: float                   # rms of the model against the measurement
    samples: int
    power_from: str

    @property
    def tau_s(self) -> float:
        return self.r_th_k_w * self.heat_capacity_j_k

    def text(self) -> str:
        r20 = f", R20 {self.r20_ohm:.4f} ohm" if self.r20_ohm is not None else ""
        return (f"fit of {self.samples} samples (power from {self.power_from}): R_th {self.r_th_k_w:.3f} "
                f"K/W, C {self.heat_capacity_j_k:.3f} J/K (tau {self.tau_s:.1f} s), ambient "
                f"{self.ambient_c:.2f} C{r20}; rms error {self.rms_c:.3f} C")

    def profile_lines(self, *, fan_on: bool = True) -> str:
        key = "r_th_fan_k_w" if fan_on else "r_th_nofan_k_w"
        lines = ["# measured with `gcodemag coil fit`"]
        if self.r20_ohm is not None:
            lines += ["[coil]", f"resistance_20c_ohm = {self.r20_ohm:.4g}"]
        lines += ["[thermal]", f"{key} = {self.r_th_k_w:.4g}",
                  f"heat_capacity_j_k = {self.heat_capacity_j_k:.4g}",
                  f"ambient_c = {self.ambient_c:.3g}"]
        return "\n".join(lines)


def _cumtrapz(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum((y[1:] + y[:-1]) * 0.5 * np.diff(t))])


def fit_coil(data: dict[str, np.ndarray], profile: Profile) -> CoilFit:
    """Fit R_th, C and ambient (and R20 when voltage and current are measured)."""
    t = data["time_s"] - data["time_s"][0]
    temp = data["temp_c"]
    coil = profile["coil"]
    alpha = float(profile["thermal"]["alpha_per_k"])
    r20 = float(coil["resistance_20c_ohm"])
    r20_fit = None
    if "voltage_v" in data and "current_a" in data:
        i, v = data["current_a"], data["voltage_v"]
        power = v * i
        on = np.abs(i) > 1e-6
        if on.sum() >= 3:
            r = v[on] / i[on]
            g = 1.0 + alpha * (temp[on] - 20.0)
            r20_fit = float((r * g).sum() / (g * g).sum())
        src = "voltage x current"
    elif "current_a" in data:
        if "resistance_ohm" in data:
            rr = data["resistance_ohm"]
            g = 1.0 + alpha * (temp - 20.0)
            r20_fit = float((rr * g).sum() / (g * g).sum())
            src = "current^2 x measured resistance"
        else:
            rr = r20 * (1 + alpha * (temp - 20.0))
            src = "current^2 R(T)"
        power = data["current_a"] ** 2 * rr
    else:
        i0 = float(coil["current_a"])
        power = i0 ** 2 * r20 * (1 + alpha * (temp - 20.0))
        src = f"profile current {i0:g} A throughout"
    y = temp - temp[0]
    has_off = "current_a" in data and bool(np.any(np.abs(data["current_a"]) < 1e-6))
    if has_off:
        A = np.column_stack([_cumtrapz(power, t), -_cumtrapz(temp, t), t])
        sol, *_ = np.linalg.lstsq(A, y, rcond=None)
        k1, k2, k3 = (float(v) for v in sol)
    else:
        # Heating only: the T-dependent part of P = I^2 R(T) cannot be told apart from the loss to
        # ambient, so the ambient is taken as the start of the curve (start the measurement cold).
        k0 = min(5, len(temp))
        amb0 = float(np.polyval(np.polyfit(t[:k0], temp[:k0], 1), 0.0))  # the curve's start, smoothed
        A = np.column_stack([_cumtrapz(power, t), -_cumtrapz(temp - amb0, t)])
        sol, *_ = np.linalg.lstsq(A, y, rcond=None)
        k1, k2 = (float(v) for v in sol)
        k3 = k2 * amb0
        A = np.column_stack([A[:, 0], -_cumtrapz(temp, t), t])
        sol = np.array([k1, k2, k3])
        src += ", ambient = first samples"
    if not (k1 > 0 and k2 > 0):
        raise CheckError("the curve does not fit a heating/cooling response (no clear rise towards a "
                         "steady temperature); measure longer or check the columns")
    c = 1.0 / k1
    r_th = k1 / k2
    amb = k3 / k2
    pred = temp[0] + A @ sol
    rms = float(math.sqrt(np.mean((pred - temp) ** 2)))
    return CoilFit(r_th, c, amb, r20_fit, alpha, rms, len(t), src)
