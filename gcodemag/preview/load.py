"""Load a G-code file into the :class:`~gcodemag.preview.data.Toolpath` the pictures draw, through the
simulator (:func:`gcodemag.sim.simulate`): realised polarity, time and coil temperature.

The simulator times every move and says when the coil really switches under the profile's sync model;
each drawn segment takes the polarity in effect at the middle of its time span (linear in time along
its move), so a switch that lands early or late shows up where it lands.

One parse of the file serves both when it has no arcs (the simulator's move records are the
geometry); a file with G2/G3 is read a second time so that the arcs are drawn as arcs.
"""

from __future__ import annotations

import os
import re

import numpy as np

from ..errors import InputError
from ..gcode.moves import Kind
from ..polemap.model import PoleMap
from ..profiles import Profile
from .data import POL_OFF, SEG_DTYPE, Toolpath, _finish

__all__ = ["load_toolpath", "toolpath_from_sim"]

_TOL_S = 1e-9


def load_toolpath(path: str, pole_map: str | os.PathLike | PoleMap | None = None,
                  profile: str | Profile | None = None) -> Toolpath:
    """Read a G-code file into a :class:`Toolpath`, with the simulator's realised polarity.

    A frame="part" map is placed at the offset in the file's header (a file processed for that map),
    else on the part the way ``gcodemag process`` places it (the simulator places it, as ``check``).
    Without ``profile``, the profile the file's header names (a file ``process`` wrote) is used, else
    the default, as ``check`` and ``stream`` choose it, so that the report's limits are check's.
    """
    from ..api import resolve_map, resolve_profile
    if path == "-":
        raise InputError("preview reads a file, not stdin (it may read the file twice)")
    prof = resolve_profile(profile if profile is not None else _header_profile(path))
    pmap = resolve_map(pole_map) if pole_map is not None else None
    return toolpath_from_sim(path, prof, pmap)


def _header_profile(path: str) -> str | None:
    """The profile named in the file's gcodemag header, if any."""
    from ..gcode.header import find_header
    from ..files.inputs import open_gcode_lines
    with open_gcode_lines(path) as lines:
        header = find_header(lines)
    return None if header is None else header.profile


def toolpath_from_sim(path: str, profile: Profile, pole_map: PoleMap | None) -> Toolpath:
    """The toolpath with the simulator's realised polarity.

    ``pole_map`` as loaded (a frame="part" map is placed by the simulator, as ``process`` does).
    """
    from ..files.inputs import open_gcode_lines
    from ..sim.timeline import run
    # The file is opened again for a part-frame map's placement (simulate() would hold all its lines).
    res = run(lambda: open_gcode_lines(path), profile, pole_map, file=path, keep=True,
              with_stop_baseline=False)
    has_arcs = _has_arcs(path)
    pmap = res.pole_map
    tol_mm = _tolerance_mm(res.moves)   # before seg exists: its temporaries are as big as the moves
    if has_arcs:
        from .data import collect
        with open_gcode_lines(path) as lines:
            tp = collect(lines, profile, pmap, file=path)
        seg = tp.seg
    else:
        seg = _segments_from_sim(res, pmap)
        tp = None
    seg = _realise(seg, res)   # frees res.moves: the rows are in seg now, a big file is not held twice
    unprocessed = pmap is not None and not res.summary.get("coil_commands")
    if unprocessed:
        # A slicer file seen with a map (before process): there is no coil to realise, so the
        # picture shows what process would program, the map's target on every bead.
        ext = seg["kind"] == 1
        seg["realised"][ext] = seg["target"][ext]
    _tolerate(seg, tol_mm)
    if tp is None:
        tp = _finish(seg, path, float(res.filament_diameter_mm or 1.75), pmap, "", [])
    else:
        tp.seg = seg
    s = res.summary
    tp.source = f"simulator (sync model: {profile.sync})"
    if unprocessed:
        tp.source = "the map's target (file not processed yet)"
    if s.get("frame_offset_mm") is not None:
        from ..frame import Placement
        tp.placement = Placement(tuple(s["frame_offset_mm"]), s["frame_offset_source"])
        tp.notes.extend(w for w in s.get("warnings", []) if w not in tp.notes)
    from ..sim import evaluate_limits
    tp.limits = evaluate_limits(s, profile)   # the limits check prints, from the same summary
    tp.time_s = float(res.total_time_s)
    tp.toggles = int(s.get("toggles", 0))
    if unprocessed:
        tp.fidelity_r = None  # nothing realised to judge
    elif s.get("fidelity_r") is not None:
        tp.fidelity_r = float(s["fidelity_r"])
    tp.coil_t_s = np.asarray(res.coil.get("t_s")) if res.coil.get("t_s") is not None else None
    tp.coil_temp_c = np.asarray(res.coil.get("temp_c")) if res.coil.get("temp_c") is not None else None
    extra = {}
    if tp.placement is not None:
        extra["map placed at"] = tp.placement.text()
    if "coil_peak_c" in s:
        at_min = s.get("coil_peak_t_s", 0) / 60
        extra["coil peak temperature"] = f"{s['coil_peak_c']:.1f} C at {at_min:.1f} min"
    if s.get("coil_above_limit_s"):
        extra["coil above its limit"] = f"{s['coil_above_limit_s']:.0f} s"
    if "duty_r" in s and s["duty_r"] is not None:
        worst = s.get("duty_worst_r", 0) * 100
        extra["coil duty"] = f"{s['duty_r'] * 100:.1f} % overall, worst window {worst:.1f} %"
    if s.get("misplaced_mm") is not None and pmap is not None:
        extra["misplaced bead (simulated)"] = f"{s['misplaced_mm']:.1f} mm"
    if s.get("undefined_mm") is not None:
        extra["undefined after switches"] = f"{s['undefined_mm']:.1f} mm"
    tp.summary.update(extra)
    return tp


def _tolerance_mm(moves: np.ndarray) -> float:
    """The file's coordinate precision (from its own coordinates, not the pieces'), as ``check``."""
    from ..sim.targets import coordinate_decimals, tolerance_mm
    return tolerance_mm(coordinate_decimals(moves))


def _tolerate(seg: np.ndarray, tol_mm: float) -> None:
    """A piece shorter than the file's coordinate precision is not misplacement (as in ``check``):
    it takes the realised polarity as its target, so it is not drawn as a mismatch (the highlight is
    drawn at a minimum width, which made such slivers look like bands)."""
    ext = np.nonzero((seg["target"] >= 0) & (seg["realised"] != seg["target"]))[0]
    if not len(ext):
        return
    d = np.column_stack([seg[a + "1"][ext] - seg[a + "0"][ext] for a in "xyz"])
    short = ext[np.sqrt(np.einsum("ij,ij->i", d, d)) < tol_mm]
    seg["target"][short] = seg["realised"][short]


#: Bytes that may start a G2/G3 command word (any case, leading zeros): only lines holding them are
#: lexed, so the search over the file runs in C; the lexer decides what the line is.
_ARC_CANDIDATE = re.compile(rb"[Gg]0*[23]")
_ARC_CODES = frozenset({"G2", "G3"})


def _has_arcs(path: str) -> bool:
    """Whether any line is a G2/G3 (read by :func:`gcodemag.gcode.lexer.lex`, as the simulator
    read it; the simulator's move rows do not keep the arcs)."""
    import mmap

    from ..errors import ParseError
    from ..gcode.lexer import lex
    from ..files.inputs import ENCODING, ERRORS
    with open(path, "rb") as f:
        try:
            mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:  # an empty file cannot be mapped
            return False
        with mm:
            pos = 0
            while (hit := _ARC_CANDIDATE.search(mm, pos)) is not None:
                start = mm.rfind(b"\n", 0, hit.start()) + 1
                end = mm.find(b"\n", hit.end())
                end = len(mm) if end < 0 else end
                try:
                    if lex(mm[start:end].decode(ENCODING, ERRORS)).code in _ARC_CODES:
                        return True
                except ParseError:  # not a command the simulator took, so not an arc it drew
                    pass
                pos = end
    return False


def _segments_from_sim(res, pmap: PoleMap | None) -> np.ndarray:
    """Segments from the simulator's moves; its exact domain pieces split the crossing moves.

    Built field by field straight into the final array (the pieces in their moves' places, in
    (line, f0) order): a whole-row copy of a big file would cost several times its size.
    """
    m = res.moves
    keep = (m["kind"] == Kind.EXTRUDE) | (m["kind"] == Kind.TRAVEL) | (m["kind"] == Kind.WIPE)
    keep_idx = np.nonzero(keep)[0]
    del keep
    kind = m["kind"][keep_idx]
    ext = kind == Kind.EXTRUDE
    tcode = target = None
    if pmap is not None:
        from ..polemap.model import polarity_codes
        tcode = polarity_codes(pmap.polarity_of)
        dom = m["domain"][keep_idx]
        target = np.where(ext & (dom >= 0), tcode[np.maximum(dom, 0)], -1).astype(np.int8)
        del dom
    # The pieces: (row among the kept moves, t0, t1, domain), for moves the map's boundaries cut.
    arr = np.zeros((0, 4))
    if pmap is not None and res.splits:
        row_of = np.full(len(m), -1, dtype=np.int64)
        row_of[keep_idx] = np.arange(len(keep_idx))
        flat = [(row_of[k], t0, t1, d) for k, plist in res.splits.items() for t0, t1, d in plist]
        del row_of
        if flat:
            arr = np.array(flat, dtype=np.float64)
            arr = arr[arr[:, 0] >= 0]
    rows = arr[:, 0].astype(np.int64)
    t0, t1 = arr[:, 1], arr[:, 2]
    drop = np.zeros(len(keep_idx), dtype=bool)
    drop[rows] = True
    kept = ~drop
    order = None
    if len(rows):
        # keys as the float32 f0 field holds them, so ties fall as they always did
        order = np.lexsort((np.concatenate([np.zeros(int(kept.sum()), np.float32), t0.astype(np.float32)]),
                            np.concatenate([m["line"][keep_idx][kept], m["line"][keep_idx][rows]])))
    n_out = int(kept.sum()) + len(rows)
    seg = np.zeros(n_out, dtype=SEG_DTYPE)

    def put(name: str, whole: np.ndarray, piece: np.ndarray) -> None:
        # ``whole``: the field for every kept move; ``piece``: for every piece
        seg[name] = whole if order is None else np.concatenate([whole[kept], piece])[order]

    def moved(name: str) -> np.ndarray:
        return m[name][keep_idx]

    put("line", moved("line"), m["line"][keep_idx][rows])
    put("kind", ext, ext[rows])
    for a in ("x", "y", "z"):
        p0, p1 = moved(a + "0"), moved(a + "1")
        q0, q1 = p0[rows], p1[rows]
        put(a + "0", p0, q0 + t0 * (q1 - q0))
        put(a + "1", p1, q0 + t1 * (q1 - q0))
        del p0, p1
    e_mm = moved("e_mm")
    put("e_mm", e_mm, e_mm[rows] * (t1 - t0))
    del e_mm
    put("f0", np.zeros(len(keep_idx), dtype=np.float32), t0)
    put("f1", np.ones(len(keep_idx), dtype=np.float32), t1)
    if res.features:
        from ..gcode.features import object_feature_mask
        part = object_feature_mask(res.features, m["feature"][keep_idx])
    else:
        part = np.ones(len(keep_idx), dtype=bool)
    put("part", part, part[rows])
    if target is None:
        seg["target"] = -1
    else:
        put("target", target, tcode[arr[:, 3].astype(np.int64)])
    return seg


def _splice(seg: np.ndarray, drop: np.ndarray, pieces: np.ndarray) -> np.ndarray:
    """``seg`` without the ``drop`` rows, with ``pieces`` in their place, in (line, f0) order (ties:
    kept rows first). Field by field: whole-row copies of a big file cost several times its size."""
    kept = ~drop
    key_line = np.concatenate([seg["line"][kept], pieces["line"]])
    key_f0 = np.concatenate([seg["f0"][kept], pieces["f0"]])
    order = np.lexsort((key_f0, key_line))
    del key_line, key_f0
    out = np.empty(len(order), dtype=seg.dtype)
    for name in seg.dtype.names:
        out[name] = np.concatenate([seg[name][kept], pieces[name]])[order]
    return out


def _realise(seg: np.ndarray, res) -> np.ndarray:
    """Realised polarity of every segment; segments are split where a switch lands inside them.

    The polarity in effect at the start of each move, then every switch that the simulator places
    strictly inside a move (inline sync with a minimum interval, immediate sync, ...) at its distance
    along the move (the planner's trapezoid). Empties ``res.moves`` once they are read.
    """
    from ..sim.trapezoid import distance_at
    m = res.moves
    res.moves = np.zeros(0, dtype=m.dtype)   # not m[:0]: a view would keep every row alive
    ts, pol = res.switches.t_s, res.switches.pol
    k = np.clip(np.searchsorted(m["line"], seg["line"], side="left"), 0, max(len(m) - 1, 0))
    if not len(ts) or not len(m):
        seg["realised"] = POL_OFF
        return seg
    t0 = m["t0_s"]
    j = np.searchsorted(ts, t0[k] + _TOL_S, side="right") - 1
    seg["realised"] = np.where(j >= 0, pol[np.maximum(j, 0)], POL_OFF)
    mi = np.searchsorted(t0, ts, side="right") - 1
    ok = (mi >= 0) & (ts > t0[np.maximum(mi, 0)] + _TOL_S) & (ts < m["t1_s"][np.maximum(mi, 0)] - _TOL_S)
    if not ok.any():
        return seg
    inside: dict[int, list[tuple[float, int]]] = {}
    for sw in np.nonzero(ok)[0].tolist():
        r = m[int(mi[sw])]
        length = float(r["length_mm"])
        d = distance_at(float(ts[sw] - r["t0_s"]), length, float(r["accel_mm_s2"]), float(r["v_in_mm_s"]),
                        float(r["v_out_mm_s"]), float(r["v_nom_mm_s"]))
        inside.setdefault(int(mi[sw]), []).append((d / length if length > 0 else 0.0, int(pol[sw])))
    del m, t0, r   # the moves' rows are not needed any more (a view keeps them all alive)
    rows = np.nonzero(np.isin(k, list(inside)))[0]
    drop = np.zeros(len(seg), dtype=bool)
    pieces = []
    for r in rows.tolist():
        row = seg[r]
        f0, f1 = float(row["f0"]), float(row["f1"])
        cur = int(row["realised"])
        cuts = []
        for u, p in inside[int(k[r])]:
            if u <= f0:
                cur = p
            elif u < f1:
                cuts.append((u, p))
        row["realised"] = cur
        seg[r] = row
        if not cuts:
            continue
        drop[r] = True
        a = np.array([row["x0"], row["y0"], row["z0"]])
        b = np.array([row["x1"], row["y1"], row["z1"]])
        bounds = [f0] + [u for u, _ in cuts] + [f1]
        pols = [cur] + [p for _, p in cuts]
        for (ua, ub), p in zip(zip(bounds[:-1], bounds[1:]), pols):
            if ub <= ua:
                continue
            ta, tb = (ua - f0) / (f1 - f0), (ub - f0) / (f1 - f0)
            q = row.copy()
            q["x0"], q["y0"], q["z0"] = a + ta * (b - a)
            q["x1"], q["y1"], q["z1"] = a + tb * (b - a)
            q["e_mm"] = row["e_mm"] * (tb - ta)
            q["f0"], q["f1"] = ua, ub
            q["realised"] = p
            pieces.append(q)
    if not pieces:
        return seg
    return _splice(seg, drop, np.array(pieces, dtype=SEG_DTYPE))
