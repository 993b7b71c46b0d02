from __future__ import annotations

import shutil
from pathlib import Path

import pytest


ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "samples"
BAR_MAP = SAMPLES / "bar-snns.toml"
CAPSULE_MAP = SAMPLES / "capsule-nssn-snns.toml"


@pytest.fixture(scope="session")
def processed(tmp_path_factory, processed) -> dict[str, Path]:
    """The bar and capsule samples processed with their maps (the session's runs, which other tests
    read too), under the names the previews print."""
    d = tmp_path_factory.mktemp("processed")
    out = {}
    for name, src, pmap in (("bar", "prusaslicer_bar.gcode", BAR_MAP),
                            ("capsule", "prusaslicer_capsule.gcode", CAPSULE_MAP)):
        target = d / f"{name}.mag.gcode"
        shutil.copyfile(processed(SAMPLES / src, pmap).path, target)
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
