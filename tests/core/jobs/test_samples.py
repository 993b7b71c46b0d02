"""Every sample: ``jobs=1`` and ``jobs=2`` give the same bytes and the same summary (plain,
coil-off on travel, annotated, reprocessed, thermal guard), and how many jobs run."""

from __future__ import annotations

import os
import threading

import pytest

import gcodemag
from gcodemag import api
from gcodemag.errors import InputError

from .support import (BAR, CAPSULE, LINUX_FORK, SAMPLES, SAMPLE_CASES, _FORKS, _map_for)

pytestmark = LINUX_FORK


# == 1. every sample: jobs=1 and jobs=2 give the same bytes and the same summary ===================
VARIANTS = {
    "plain": {},
    "travel-off-2mm": {"coil_off_on_travel_mm": 2.0},
    "annotate": {"annotate_moves": True},
}


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("src,map_path,tools", SAMPLE_CASES)
def test_sample_same_output_and_summary(tmp_path, processed, src, map_path, tools, variant):
    opts = VARIANTS[variant]
    results = {}
    # jobs=1 as the other sample tests run it (one run per session, its forks counted)
    one = processed(src, map_path, poles_from_tools=tools, jobs=1, **opts)
    assert one.forks == 0  # jobs=1 did not fork at all
    results[1] = (one.path.read_bytes(), one.summary.to_dict())
    out = tmp_path / "out2.gcode"
    forks = _FORKS[0]
    s = gcodemag.process(str(src), str(map_path) if map_path else None, output=str(out),
                         poles_from_tools=tools, jobs=2, **opts)
    assert _FORKS[0] - forks == 1  # jobs=2 really forked its worker (once)
    results[2] = (out.read_bytes(), s.to_dict())
    (b1, d1), (b2, d2) = results[1], results[2]
    assert b1 == b2
    assert d1 == d2
    assert d1["extrusion_moves"] > 0 and d1["coil_commands"] >= 2
    if tools is not None:
        assert d1["tool_changes_removed"] > 0  # filled by the worker with jobs=2
    assert d1["length_mm"]["N"] > 0 and d1["length_mm"]["S"] > 0  # both poles printed
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out2.gcode"]


@pytest.mark.parametrize("src,map_path,tools", SAMPLE_CASES)
def test_sample_reprocess_same_output(tmp_path, processed, src, map_path, tools):
    once = processed(src, map_path, poles_from_tools=tools, jobs=1).path
    if tools is not None:
        # painted poles refuse a processed file (its tool changes are gone): the same refusal
        errs = {}
        for jobs in (1, 2):
            with pytest.raises(InputError) as ei:
                gcodemag.process(str(once), None, output=str(tmp_path / "r.gcode"),
                                 poles_from_tools=tools, reprocess=True, jobs=jobs)
            errs[jobs] = str(ei.value)
        assert errs[1] == errs[2]
        assert not (tmp_path / "r.gcode").exists()
        return
    results = {}
    for jobs in (1, 2):
        out = tmp_path / f"re{jobs}.gcode"
        s = gcodemag.process(str(once), str(map_path), output=str(out), reprocess=True,
                             jobs=jobs)
        results[jobs] = (out.read_bytes(), s.to_dict())
    assert results[1][0] == results[2][0]
    assert results[1][1] == results[2][1]
    assert results[1][1]["removed_lines"] > 0
    # and redoing gives the same file (the documented property, true with either jobs)
    assert results[2][0] == once.read_bytes()


def test_jobs_above_two_is_two(tmp_path):
    src = SAMPLES / "prusaslicer_bar.gcode"
    outs = []
    for jobs in (1, 3, 8):
        out = tmp_path / f"o{jobs}.gcode"
        forks = _FORKS[0]
        gcodemag.process(str(src), str(BAR), output=str(out), jobs=jobs)
        assert _FORKS[0] - forks == (0 if jobs == 1 else 1)
        outs.append(out.read_bytes())
    assert outs[0] == outs[1] == outs[2]


def test_auto_jobs_small_file_runs_in_one_process(tmp_path):
    src = SAMPLES / "prusaslicer_capsule.gcode"
    assert src.stat().st_size < api.AUTO_JOBS_MIN_BYTES
    forks = _FORKS[0]
    gcodemag.process(str(src), str(CAPSULE), output=str(tmp_path / "o.gcode"))
    assert _FORKS[0] == forks


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="needs a second CPU")
def test_auto_jobs_large_file(tmp_path):
    """jobs=None: a file over AUTO_JOBS_MIN_BYTES forks the worker (same output); with another
    thread running in this process it does not fork (forking a threaded process is unsafe)."""
    text = (SAMPLES / "slic3r_capsule.gcode").read_text()
    big = tmp_path / "big.gcode"
    big.write_text(text + "; padding to pass the size threshold\n" * (
        api.AUTO_JOBS_MIN_BYTES // 30))
    assert big.stat().st_size > api.AUTO_JOBS_MIN_BYTES
    if threading.active_count() != 1:
        pytest.skip("another test left a thread running in this process: auto stays at one job")
    outs = {}
    for label, jobs in (("one", 1), ("auto", None)):
        forks = _FORKS[0]
        s = gcodemag.process(str(big), str(CAPSULE), output=str(tmp_path / f"{label}.gcode"),
                             jobs=jobs)
        outs[label] = ((tmp_path / f"{label}.gcode").read_bytes(), s.to_dict(), _FORKS[0] - forks)
    assert outs["one"][2] == 0 and outs["auto"][2] == 1
    assert outs["one"][:2] == outs["auto"][:2]

    release = threading.Event()
    t = threading.Thread(target=release.wait)
    t.start()
    try:
        forks = _FORKS[0]
        gcodemag.process(str(big), str(CAPSULE), output=str(tmp_path / "threaded.gcode"))
        assert _FORKS[0] == forks
    finally:
        release.set()
        t.join()
    assert (tmp_path / "threaded.gcode").read_bytes() == outs["one"][0]




# == 7. thermal guard =============================================================================
@pytest.mark.parametrize("name", ["cura_bar.gcode", "prusaslicer_capsule_vase.gcode"])
def test_thermal_guard_same_output(tmp_path, name):
    src = SAMPLES / name
    res = {}
    for jobs in (1, 2):
        out = tmp_path / f"g{jobs}.gcode"
        forks = _FORKS[0]
        s = gcodemag.process(str(src), str(_map_for(src)), output=str(out), thermal_guard=True,
                             jobs=jobs)
        assert _FORKS[0] - forks == (1 if jobs == 2 else 0)
        res[jobs] = (out.read_bytes(), s.to_dict())
    assert res[1][0] == res[2][0]
    assert res[1][1] == res[2][1]
    assert res[1][1]["thermal_guard"]["changed"]  # the guard did insert dwells here
