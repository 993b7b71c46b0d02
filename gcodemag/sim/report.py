"""``check``: simulate a G-code file, evaluate the profile's limits, and report (text and JSON).

Exit codes of ``gcodemag check`` (:mod:`gcodemag.cli.exitcodes`): 0 every limit passes, 1 a limit
fails, 2 bad input.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from ..files.inputs import open_gcode_lines
from ..polemap.model import PoleMap
from ..profiles import Profile
from .limit_excess import excess_warning
from .timeline import SimResult, run

__all__ = ["LimitResult", "CheckReport", "check", "evaluate_limits", "format_time"]


#: What to do about a failed limit, one line each (docs/check.md section 5 has the detail).
LIMIT_ADVICE = {
    "max_coil_temp_c": "the coil would overheat: `process --thermal-guard` adds cool-down dwells (or "
                       "lowers the duty on a PWM profile); check the fan, or measure the coil with `coil fit`",
    "max_duty_r": "the coil is on too much of the time: `process --thermal-guard`, or larger off "
                  "stretches (`--coil-off-on-travel MM`, a map with `off` regions)",
    "min_toggle_interval_s": "domains too short for the coil to switch cleanly between them: make the "
                             "stripes wider, or print them slower",
    "max_toggles": "the coil switches more often than the profile allows (relay or driver wear): use "
                   "fewer, larger domains; check that the map's stripes run across the layers, not "
                   "along every bead; raise [limits] max_toggles only if the driver is rated for it",
    "min_fidelity_r": "material is laid with the wrong polarity: see the worst lines above; was the "
                      "file processed for this map and profile (the sync model decides when the coil "
                      "really switches)?",
    "min_domain_fidelity_r": "a domain is mostly laid with the wrong polarity: the domains listed above "
                             "are too short for the switching, or the map sits in the wrong place",
    "missing_domains": "part of the part that the map programs was never given its polarity: process "
                       "the file with this map (and check the frame and offset printed above)",
}

#: A line per figure of the summary, for ``check --explain``.
FIGURES = {
    "estimated time": "the print's time by the profile's planner, with each G28 charged the profile's "
                      "home_time_s for a full homing (a third of it per axis homed: G28 X0 is one)",
    "fidelity": "share of the extruded filament (by E) laid down with the map's polarity",
    "misplaced": "bead length (and volume) laid with another polarity than the map's",
    "undefined after switches": "bead laid while the coil was still changing (the profile's "
                                "transition_mm after each switch): neither polarity is certain there",
    "boundaries": "the map's domain boundaries along the beads, and where the realised switch landed "
                  "(max and mean distance); missing: a boundary with no such switch",
    "domains too short to resolve": "domains shorter along the bead than the coil can switch in "
                                    "(transition_mm + speed x switch time): they come out smeared",
    "domains reached": "map domains (region and stripe) the part's beads pass through; missing: ones "
                       "never laid with their polarity",
    "toggles": "coil state changes; duty: the share of time the coil is on (worst window too)",
    "peak / steady": "the coil's hottest simulated temperature, and the peak it would reach if the "
                     "worst duty window repeated (on, then off, window after window)",
}


@dataclass(frozen=True, slots=True)
class LimitResult:
    name: str
    value: float | int | None
    limit: float | int
    ok: bool
    text: str


@dataclass
class CheckReport:
    """The outcome of :func:`check`: the simulation, each limit's figure and pass/fail."""

    file: str
    result: SimResult
    limits: list[LimitResult]
    warnings: list[str] = field(default_factory=list)
    #: where the profile came from: "option" (given), "header" (named in the file's header), "default"
    profile_source: str = "option"

    @property
    def ok(self) -> bool:
        return all(lim.ok for lim in self.limits)

    @property
    def summary(self) -> dict:
        return self.result.summary

    def to_dict(self, *, every_lines: int | None = None) -> dict:
        """Everything, JSON-ready, incl. per-layer and per-line-range estimated times."""
        r = self.result
        if every_lines is None:
            every_lines = next(iter(r.line_times), 1000)
        return {
            "file": self.file,
            "ok": self.ok,
            "profile": {"name": r.summary["profile"], "source": self.profile_source},
            "limits": [{"name": x.name, "value": _clean(x.value), "limit": x.limit, "ok": x.ok}
                       for x in self.limits],
            "summary": _clean(r.summary),
            "layers": [{"z_mm": z, "first_line": a, "last_line": b, "t_start_s": t0, "t_end_s": t1}
                       for z, a, b, t0, t1 in r.layers],
            "line_ranges": [{"first_line": a, "last_line": b, "t_start_s": t0, "t_end_s": t1}
                            for a, b, t0, t1 in r.line_ranges(every_lines)],
            "coil_timeline": {"t_s": _round(r.coil["t_s"]), "temp_c": _round(r.coil["temp_c"]),
                              "on": r.coil["on"].astype(int).tolist()},
            "switches": {"t_s": _round(r.switches.t_s), "polarity": [("off", "N", "S")[p] for p in
                                                                    r.switches.pol.tolist()],
                         "line": r.switches.line.tolist()},
            "warnings": self.warnings,
        }

    def text(self, *, explain: bool = False) -> str:
        """The terminal summary; ``explain`` adds a line saying what each figure means."""
        body = self._text()
        if not explain:
            return body
        return body + "\n\nwhat the figures mean:\n" + "\n".join(f"  {k}: {v}" for k, v in FIGURES.items())

    def _text(self) -> str:
        s = self.summary
        src = {"header": ", from the file's header", "option": "", "default": ", the default"}
        out = [f"{self.file}: {s['lines']:,} lines, {s['moves']:,} moves, profile {s['profile']} "
               f"(sync {s['sync']}{src[self.profile_source]})"]
        if s.get("frame_offset_mm") is not None:
            from ..frame import Placement
            out.append("frame part: map " + Placement(tuple(s["frame_offset_mm"]),
                                                      s["frame_offset_source"]).text())
        notes = []
        if s.get("home_s"):
            notes.append(f"incl. {s['home_s']:,.0f} s G28 homing")
        if s["sync"] == "stop":
            notes.append(f"coil stops {s['stops']:,}, adding {_no_neg_zero(s['stops_time_added_s']):,.1f} s")
        out.append(f"estimated time {format_time(s['total_time_s'])}"
                   + (f" ({'; '.join(notes)})" if notes else ""))
        if s.get("fidelity_r") is not None:
            b = s["boundaries"]
            out.append(f"placement: fidelity {s['fidelity_r']:.5f} by E, misplaced {s['misplaced_mm']:,.1f} "
                       f"mm ({s['misplaced_mm3']:,.2f} mm3), undefined after switches "
                       f"{s['undefined_mm']:,.1f} mm")
            out.append(f"boundaries: {b['count']:,}, landed {b['landed']:,} (max {b['max_mm']:.2f} mm, mean "
                       f"{b['mean_mm']:.3f} mm), missing {b['missing']:,}; domains too short to resolve: "
                       f"{s['short_domains']['count']:,}")
            doms = s.get("domains") or []
            if doms:
                worst = min(doms, key=lambda d: d["fidelity_r"])
                out.append(f"domains: {len(doms):,} reached, worst fidelity {worst['fidelity_r']:.5f} "
                           f"({worst['domain']}), missing {s['missing_domains']['count']}")
            for m in s["missing_domains"]["listed"]:
                out.append(f"  missing domain: {_missing_text(m)}, never {m['polarity']}")
            f_min = next((x.limit for x in self.limits if x.name == "min_domain_fidelity_r"), 0.0)
            below = sorted((d for d in doms if d["fidelity_r"] < f_min), key=lambda d: d["fidelity_r"])
            for d in below[:5]:
                out.append(f"  domain {d['domain']}: fidelity {d['fidelity_r']:.5f} "
                           f"({d['target_mm'] - d['correct_mm']:.2f} of {d['target_mm']:.1f} mm wrong)")
            if len(below) > 5:
                out.append(f"  ... {len(below) - 5} more domains below {f_min:g} (--json lists all)")
            for w in s["worst_moves"][:5]:
                out.append(f"  line {w['line']}: target {w['target']}, realised {w['realised']}, "
                           f"{w['mismatch_mm']:.2f} mm wrong")
        else:
            out.append("placement: no pole map given")
        out.append(f"coil: {s['toggles']:,} toggles, duty {s['duty_r']:.3f} overall, worst "
                   f"{s['duty_window_s']:.0f} s window {s['duty_worst_r']:.3f}; peak {s['coil_peak_c']:.1f} "
                   f"C, above limit {s['coil_above_limit_s']:.0f} s, steady at worst duty "
                   f"{s['coil_steady_worst_c']:.1f} C")
        cq = s.get("code_queue")
        if cq and cq["waits"]:
            out.append(f"RepRapFirmware code queue: {cq['waits']:,} of {cq['codes']:,} queued codes find its "
                       f"{cq['places']} places full and wait (as few as {cq['fewest_moves_left']} moves still "
                       f"queued then; the time it costs is not estimated)")
        if s["delayed_switches"] or s["dropped_switches"] or s["too_close_count"]:
            out.append(f"firmware gating: {s['too_close_count']} toggles closer than "
                       f"{s['min_interval_s']:g} s, {s['delayed_switches']} delayed, "
                       f"{s['dropped_switches']} dropped")
        for lim in self.limits:
            out.append(f"  [{'PASS' if lim.ok else 'FAIL'}] {lim.text}")
            if not lim.ok and lim.name in LIMIT_ADVICE:
                out.append(f"         -> {LIMIT_ADVICE[lim.name]}")
        for w in self.warnings:
            out.append(f"warning: {w}")
        out.append("all limits pass" if self.ok else "LIMITS FAILED (--explain says what each figure means)")
        return "\n".join(out)


def _no_neg_zero(x: float, digits: int = 1) -> float:
    """``x`` rounded for printing, with a rounded negative zero (-0.04 s) printed as 0.0."""
    v = round(float(x), digits)
    return 0.0 if v == 0 else v


def format_time(t_s: float) -> str:
    t = int(round(t_s))
    h, rem = divmod(t, 3600)
    m, s = divmod(rem, 60)
    return f"{h}h {m}m {s}s" if h else (f"{m}m {s}s" if m else f"{s}s")


def _round(a) -> list:
    return np.round(np.asarray(a, dtype=float), 4).tolist()


def _clean(v):
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    return v


def evaluate_limits(summary: dict, profile: Profile, *, min_fidelity: float | None = None
                    ) -> list[LimitResult]:
    lim = profile["limits"]
    out = []
    t_max = float(lim["max_coil_temp_c"])
    peak = summary["coil_peak_c"]
    out.append(LimitResult("max_coil_temp_c", peak, t_max, peak <= t_max,
                           f"coil peak {peak:.1f} C <= {t_max:g} C"))
    d_max = float(lim["max_duty_r"])
    d = summary["duty_worst_r"]
    out.append(LimitResult("max_duty_r", d, d_max, d <= d_max + 1e-12,
                           f"worst {summary['duty_window_s']:.0f} s duty {d:.3f} <= {d_max:g}"))
    gap = float(lim["min_toggle_interval_s"])
    if gap > 0:
        # Requests closer than the firmware's interval (before its gating) and applied changes
        # closer than the limit both count: either wears the relay or loses a domain.
        close = max(summary["too_close_count"] if summary["min_interval_s"] >= gap else 0,
                    summary["toggle_gaps"]["count"])
        ok = close == 0
        out.append(LimitResult("min_toggle_interval_s", close, gap, ok,
                               f"{close:,} toggles closer than {gap:g} s (0 allowed)"))
    tog = summary["toggles"]
    tmax = int(lim["max_toggles"])
    out.append(LimitResult("max_toggles", tog, tmax, tog <= tmax, f"{tog:,} toggles <= {tmax:,}"))
    f_min = float(lim["min_fidelity_r"]) if min_fidelity is None else float(min_fidelity)
    f = summary.get("fidelity_r")
    if f is not None:
        out.append(LimitResult("min_fidelity_r", f, f_min, f >= f_min,
                               f"fidelity {f:.5f} >= {f_min:g}"))
        out.extend(_domain_limits(summary, f_min))
    return out


def _domain_limits(summary: dict, f_min: float) -> list[LimitResult]:
    """Each domain's own fidelity against the same limit (a small domain's loss must not hide in
    the average), and no domain the part reaches left unrealised."""
    out = []
    doms = summary.get("domains") or []
    if doms:
        worst = min(doms, key=lambda d: d["fidelity_r"])
        below = sum(d["fidelity_r"] < f_min for d in doms)
        text = f"worst domain fidelity {worst['fidelity_r']:.5f} ({worst['domain']}) >= {f_min:g}"
        if below:
            text += f"; {below} of {len(doms)} domains below"
        out.append(LimitResult("min_domain_fidelity_r", worst["fidelity_r"], f_min, not below, text))
    if f_min <= 0:
        return out   # --min-fidelity 0: placement is not judged (a check for time and coil only)
    miss = summary["missing_domains"]
    n = miss["count"]
    if n:
        shown = "; ".join(_missing_text(m) for m in miss["listed"][:3])
        more = f"; and {n - 3} more" if n > 3 else ""
        text = f"{n} domain(s) the part reaches never realised: {shown}{more}"
    else:
        text = "every domain the part reaches is realised"
    out.append(LimitResult("missing_domains", n, 0, n == 0, text))
    return out


def _missing_text(m: dict) -> str:
    where = (f"line {m['first_line']}" if m["first_line"] == m["last_line"]
             else f"lines {m['first_line']}-{m['last_line']}")
    return f"{m['domain']} at {where} ({m['length_mm']:.2f} mm)"


def _profile_for(profile, opener, name: str) -> tuple[Profile, str]:
    """The profile to simulate with, and where it came from: the one given (``"option"``), else the
    one the file's header names (``"header"``), else the default (``"default"``)."""
    from ..profiles import resolve_profile
    from ..errors import ProfileError
    from ..gcode.header import find_header
    from .timeline import _lines
    if profile is not None:
        return resolve_profile(profile), "option"
    with _lines(opener) as lines:
        header = find_header(lines)
    if header is None or header.profile is None:
        return resolve_profile(None), "default"
    try:
        return resolve_profile(header.profile), "header"
    except ProfileError as exc:
        raise ProfileError(f"the file's header names profile {header.profile!r}, which cannot be "
                           f"loaded ({exc.message}); pass --profile NAME|PATH", file=name,
                           line=header.line) from None


def check(path: str, pole_map: str | os.PathLike | PoleMap | None = None,
          profile: str | Profile | None = None, *, min_fidelity: float | None = None,
          line_range: int = 1000) -> CheckReport:
    """Simulate the G-code file ``path`` and evaluate the profile's limits.

    Parameters
    ----------
    path : str
        G-code file (``-`` for stdin).
    pole_map : path or PoleMap, optional
        The intended polarities; without it placement is not judged.
    profile : name, path or Profile, optional
        Default: the profile named in the file's header (a file ``process`` wrote), else gcodemag's
        default profile. A header naming a profile that cannot be loaded raises
        :class:`~gcodemag.errors.ProfileError` (pass ``profile``).
    min_fidelity : float, optional
        Overrides the profile's ``limits.min_fidelity_r``.
    line_range : int
        Lines per range of the report's ``line_ranges`` (:meth:`CheckReport.to_dict`), timed while
        the file streams by.
    """
    from ..polemap import resolve_map
    pmap = resolve_map(pole_map) if pole_map is not None else None
    name = str(path)
    if name == "-":
        with open_gcode_lines(name) as f:
            data = list(f)   # stdin: read once (a frame = "part" map needs two passes)
        opener = lambda: data  # noqa: E731
    else:
        opener = lambda: open_gcode_lines(name)  # noqa: E731
    prof, profile_source = _profile_for(profile, opener, name)
    # Streaming, without per-move rows: memory does not grow with the file.
    res = run(opener, prof, pmap, file=name, keep=False, line_range=line_range)
    limits = evaluate_limits(res.summary, prof, min_fidelity=min_fidelity)
    warnings = list(res.summary.get("warnings", []))
    over = res.summary.get("planner", {}).get("over_profile")
    if over:
        warnings.append(excess_warning(over))
    if res.summary["coil_commands"] == 0 and pmap is not None:
        warnings.append("no coil commands of this profile found: the coil stays off (is the file "
                        "processed, and with this profile?)")
    if res.summary["pauses"]:
        warnings.append(f"{res.summary['pauses']} pause(s): their duration is not in the estimate")
    return CheckReport(name, res, limits, warnings, profile_source)
