from __future__ import annotations

from pathlib import Path

import pytest

import gcodemag

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
BAR_MAP = SAMPLES / "bar-snns.toml"
CAPSULE_MAP = SAMPLES / "capsule-nssn-snns.toml"


@pytest.fixture(scope="session")
def processed(tmp_path_factory) -> dict[str, Path]:
    """The bar and capsule samples processed with their maps (made once per test session)."""
    d = tmp_path_factory.mktemp("processed")
    out = {}
    for name, src, pmap in (("bar", "prusaslicer_bar.gcode", BAR_MAP),
                            ("capsule", "prusaslicer_capsule.gcode", CAPSULE_MAP)):
        target = d / f"{name}.mag.gcode"
        gcodemag.process(str(SAMPLES / src), str(pmap), output=str(target))
        out[name] = target
    return out


@pytest.fixture(scope="session")
def bar_toolpath(processed):
    from gcodemag.preview import load_toolpath
    return load_toolpath(str(processed["bar"]), str(BAR_MAP))


@pytest.fixture(scope="session")
def capsule_toolpath(processed):
    from gcodemag.preview import load_toolpath
    return load_toolpath(str(processed["capsule"]), str(CAPSULE_MAP))
