"""The streaming core: the same answers whatever the chunk size, as the whole-file planner, and
``check`` (no per-move rows) the same as ``simulate``."""

import math

import numpy as np
import pytest

import gcodemag
from gcodemag.files.inputs import read_text_lines
from gcodemag.polemap import load_pole_map
from gcodemag.profiles import load_profile
from gcodemag.sim import check, simulate
from gcodemag.sim import planner as pl
from gcodemag.sim.block_statics import STATIC_DTYPE
from gcodemag.sim.trapezoid import trapezoid_times
from gcodemag.sim import timeline

from .conftest import SAMPLES

CAP = SAMPLES / "prusaslicer_capsule.gcode"
CAP_MAP = SAMPLES / "capsule-nssn-snns.toml"


def _whole_file_plan(st: np.ndarray, drain_before: np.ndarray, blocks: int, slowdown_s: float = 0.0
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The former whole-file look-ahead (one cumulative minimum per pass over all blocks), kept
    here as the reference the stream planner must agree with.

    Parameters
    ----------
    st : (n,) STATIC_DTYPE
    drain_before : (n,) bool, True where the firmware empties the planner before the move
        (the block before slows to a stop, this one starts from its safe speed)
    blocks : planner buffer length (look-ahead horizon)
    slowdown_s : Marlin's MIN_SEGMENT_TIME; applied to the blocks queued while the buffer refills
        after a drain (2 .. blocks/2 - 1 blocks in the queue), where Marlin's SLOWDOWN acts

    Returns
    -------
    v_in, v_out, v_nom : (n,) float, entry, exit and (possibly slowed) nominal speeds, mm/s
    """
    n = len(st)
    if n == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    L = st["length_mm"]
    a = st["accel_mm_s2"]
    v_nom = st["v_nom_mm_s"].copy()
    safe = st["safe_mm_s"].copy()
    moving = L > 0
    # Blocks without length (G28, zero moves) cut the sequence like a drain.
    cut = drain_before.copy()
    cut[1:] |= ~moving[:-1]
    cut |= ~moving
    if n:
        cut[0] = True
    seg = np.cumsum(cut) - 1
    if slowdown_s > 0 and n:
        start_idx = np.nonzero(cut)[0]
        pos = np.arange(n) - start_idx[seg]
        q = pos.astype(np.float64)
        slow = (pos > 1) & (pos < blocks // 2) & moving
        t_seg = np.where(moving, L / np.maximum(v_nom, pl._TINY), 0.0)
        need = slow & (t_seg < slowdown_s)
        if need.any():
            t_new = t_seg[need] + 2.0 * (slowdown_s - t_seg[need]) / q[need]
            v_nom[need] = L[need] / t_new
            safe = np.minimum(safe, v_nom)
    junction = np.minimum(st["junction_mm_s"], v_nom)
    start_v = np.where(cut, safe, junction)
    J = start_v ** 2
    dd = 2.0 * a * L
    # Segment-local prefix sums of 2 a L.
    P_glob = np.concatenate([[0.0], np.cumsum(dd)])
    seg_start = np.nonzero(cut)[0]
    P = P_glob[:-1] - P_glob[seg_start[seg]]
    seg_last = np.append(seg_start[1:] - 1, n - 1)
    last = np.zeros(n, dtype=bool)
    last[seg_last] = True
    # Exit cap at a drain: Marlin plans the last block in the buffer down to MINIMUM_PLANNER_SPEED,
    # i.e. the head stops, while the block after a drain may start at its (jerk) safe speed.
    end_v2 = np.where(last, pl.MIN_PLANNER_SPEED_MM_S ** 2, np.inf)
    # Look-ahead horizon: block i must be able to stop by the end of the last buffered block.
    j_end = np.minimum(np.arange(n) + blocks - 1, seg_last[seg])
    horizon = pl.MIN_PLANNER_SPEED_MM_S ** 2 + (P_glob[j_end + 1] - P_glob[:-1])
    J = np.minimum(J, horizon)
    del horizon, j_end, junction, start_v
    Jp = np.where(last, np.minimum(J, end_v2 + dd), J)
    del J
    Jp += P
    B = pl._seg_cummin(Jp, seg, reverse=True)             # reverse pass: entry^2 (+ P)
    del Jp
    B -= 2.0 * P
    F = pl._seg_cummin(B, seg, reverse=False)              # forward pass: entry^2 (- P)
    del B
    F += P
    np.maximum(F, 0.0, out=F)
    v_in = np.sqrt(F)
    exit2 = np.empty(n)
    exit2[:-1] = F[1:]
    if n:
        exit2[-1] = 0.0
    exit2 = np.where(last, np.minimum(F + dd, end_v2), exit2)
    v_out = np.sqrt(np.maximum(exit2, 0.0))
    v_in = np.minimum(v_in, v_nom)
    v_out = np.minimum(v_out, v_nom)
    return v_in, v_out, v_nom


def _statics(rng, n):
    st = np.zeros(n, dtype=STATIC_DTYPE)
    st["length_mm"] = rng.choice([0.0, 0.001, 0.05, 0.5, 2.0, 20.0], n, p=[0.03, 0.05, 0.2, 0.3, 0.3, 0.12])
    st["v_nom_mm_s"] = rng.uniform(5, 150, n)
    st["accel_mm_s2"] = rng.choice([500.0, 1500.0, 3000.0], n)
    st["safe_mm_s"] = np.minimum(rng.uniform(0, 20, n), st["v_nom_mm_s"])
    st["junction_mm_s"] = np.minimum(rng.uniform(0, 150, n), st["v_nom_mm_s"])
    st["fixed_s"] = np.where(rng.random(n) < 0.002, 15.0, 0.0)
    return st


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("slow", [0.0, 0.02])
def test_stream_planner_is_the_whole_file_plan(seed, slow):
    rng = np.random.default_rng(seed)
    n = 6000
    st = _statics(rng, n)
    drain = rng.random(n) < 0.01
    blocks = 16
    v_in, v_out, v_nom = _whole_file_plan(st, drain, blocks, slow)
    dur = trapezoid_times(st["length_mm"], st["accel_mm_s2"], v_in, v_out, v_nom) + st["fixed_s"]
    sp = pl.StreamPlanner(blocks, slow)
    got = [[], [], [], []]
    a = 0
    while a < n:
        m = int(rng.choice([1, 2, 7, 50, 400, 2000]))
        for g, x in zip(got, sp.feed(st[a:a + m], drain[a:a + m])):
            g.append(x)
        assert sp.pending < 2000 + 400   # bounded tail
        a += m
    for g, x in zip(got, sp.finish()):
        g.append(x)
    got = [np.concatenate(g) for g in got]
    assert len(got[0]) == n
    # The whole-file plan offsets its segments in one cumulative minimum (about 1e-4 mm2/s2 absolute
    # on squared speeds); the stream works on short buffers, so it is the more precise of the two.
    np.testing.assert_allclose(got[0] ** 2, v_in ** 2, rtol=1e-7, atol=1e-3)
    np.testing.assert_allclose(got[1] ** 2, v_out ** 2, rtol=1e-7, atol=1e-3)
    np.testing.assert_allclose(got[2], v_nom, rtol=1e-12)
    np.testing.assert_allclose(got[3], dur, rtol=1e-6, atol=1e-5)
    # plan() is the stream planner fed once
    for x, y in zip(pl.plan(st, drain, blocks, slow), (v_in, v_out, v_nom)):
        np.testing.assert_allclose(x ** 2, y ** 2, rtol=1e-7, atol=1e-3)


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    out = {}
    d = tmp_path_factory.mktemp("stream")
    for prof in ("sandraw-s180", "klipper", "marlin-m42"):
        p = d / f"cap_{prof}.gcode"
        gcodemag.process(str(CAP), str(CAP_MAP), output=str(p), profile=prof)
        out[prof] = p
    return out


def _close(a, b, path=""):
    # rel 1e-7: the look-ahead's cumulative minimum rounds at ~1e-4 mm2/s2 by buffer; abs 2e-4: JSON
    # keeps 4 decimals of the coil timeline
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert (a is None and b is None) or math.isclose(a, b, rel_tol=1e-7, abs_tol=2e-4) or (
            math.isinf(a) and a == b), (path, a, b)
    else:
        assert a == b, (path, a, b)


@pytest.mark.parametrize("prof", ["sandraw-s180", "klipper", "marlin-m42"])
def test_same_report_whatever_the_chunk_size(processed, prof, monkeypatch):
    ref = check(str(processed[prof]), str(CAP_MAP), prof).to_dict()
    for size in (97, 1500):
        monkeypatch.setattr(timeline, "CHUNK_LINES", size)
        got = check(str(processed[prof]), str(CAP_MAP), prof).to_dict()
        _close(ref, got)


@pytest.mark.parametrize("prof", ["sandraw-s180", "klipper"])
def test_check_streams_and_agrees_with_simulate(processed, prof):
    rep = check(str(processed[prof]), str(CAP_MAP), prof, line_range=500)
    assert len(rep.result.moves) == 0          # no per-move rows kept
    res = simulate(read_text_lines(str(processed[prof])), load_profile(prof), load_pole_map(CAP_MAP),
                   file=str(processed[prof]))
    assert len(res.moves) == res.summary["moves"]
    _close(rep.summary, res.summary)
    _close(rep.result.layers, res.layers)
    _close(rep.result.line_ranges(500), res.line_ranges(500))
    assert rep.to_dict()["line_ranges"][1]["first_line"] == 501
    with pytest.raises(ValueError):
        rep.result.line_ranges(123)
    np.testing.assert_array_equal(rep.result.switches.t_s, res.switches.t_s)
    np.testing.assert_array_equal(rep.result.coil["temp_c"], res.coil["temp_c"])


def test_stop_time_prints_no_negative_zero(processed):
    rep = check(str(processed["sandraw-s180"]), str(CAP_MAP), "sandraw-s180")
    rep.result.summary["stops_time_added_s"] = -0.04
    assert "adding 0.0 s" in rep.text() and "-0.0" not in rep.text()


def test_part_frame_map_is_placed_in_a_first_pass(tmp_path):
    m = tmp_path / "part.toml"
    m.write_text(CAP_MAP.read_text().replace('frame = "bed"', 'frame = "part"'))
    pm = load_pole_map(m)
    if pm.frame != "part":
        pytest.skip("sample map has no frame line to switch")
    rep = check(str(CAP), str(m), "sandraw-s180")
    res = simulate(read_text_lines(str(CAP)), load_profile("sandraw-s180"), pm, file=str(CAP))
    assert rep.summary["frame_offset_mm"] == res.summary["frame_offset_mm"] is not None
    _close(rep.summary, res.summary)
