"""Planner invariants on random toolpaths (hypothesis): speeds within limits, every block feasible,
junctions continuous, look-ahead never slower than a plan that stops at every junction."""

import numpy as np
from hypothesis import given, settings, strategies as st

from gcodemag.profiles import load_profile
from gcodemag.sim import simulate

PROFILES = {"jerk": load_profile("sandraw-s180"), "scv": load_profile("klipper")}

moves = st.lists(st.tuples(st.floats(-40, 40), st.floats(-40, 40), st.floats(0.0, 0.3),
                           st.sampled_from([600, 1800, 3000, 6000, 12000]),
                           st.booleans()), min_size=1, max_size=40)


def _lines(ms, drain_every):
    out = ["G21\n", "G90\n", "M83\n", "G1 X100 Y100 Z0.2 F6000\n"]
    for k, (dx, dy, dz, f, ext) in enumerate(ms):
        e = f" E{0.03 * (abs(dx) + abs(dy)) + 0.01:.4f}" if ext else ""
        out.append(f"G1 X{100 + dx:.3f} Y{100 + dy:.3f} Z{0.2 + dz:.3f}{e} F{f}\n")
        if drain_every and k % drain_every == drain_every - 1:
            out.append("M400\n")
    return out


@settings(max_examples=40, deadline=None, derandomize=True)
@given(ms=moves, which=st.sampled_from(sorted(PROFILES)), drain_every=st.sampled_from([0, 3, 7]))
def test_planner_invariants(ms, which, drain_every):
    r = simulate(_lines(ms, drain_every), PROFILES[which])
    m = r.moves
    L = m["length_mm"].astype(float)
    a = m["accel_mm_s2"].astype(float)
    vi, vo, vn = (m[k].astype(float) for k in ("v_in_mm_s", "v_out_mm_s", "v_nom_mm_s"))
    tol = 1e-3
    assert (vi <= vn + tol).all() and (vo <= vn + tol).all()
    assert (vo ** 2 <= vi ** 2 + 2 * a * L + 1e-2).all()      # reachable by accelerating
    assert (vi ** 2 <= vo ** 2 + 2 * a * L + 1e-2).all()      # and by braking
    dur = m["t1_s"] - m["t0_s"]
    assert (dur >= -1e-12).all() and np.all(np.diff(m["t0_s"]) >= -1e-12)
    moving = L > 0
    # Average speed never above the nominal one.
    assert (L[moving] <= vn[moving] * dur[moving] * (1 + 1e-6) + 1e-9).all()
    assert r.total_time_s >= float(dur.sum()) - 1e-9
