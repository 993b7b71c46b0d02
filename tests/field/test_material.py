"""The profile's [material] section: shipped figures, the schema's defaults, what M0 they imply."""

from __future__ import annotations

import math
import tomllib

import pytest

from gcodemag.errors import ProfileError
from gcodemag.field.material import material_from_profile
from gcodemag.profile_schema import SCHEMA
from gcodemag.profiles import list_profiles, load_profile

from .conftest import ROOT


def test_shipped_material_is_the_papers_ink_and_marks_every_assumed_figure():
    text = (ROOT / "profiles" / "sandraw-s180.toml").read_text()
    section = text.split("[material]", 1)[1]
    for line in section.splitlines():
        if "=" in line and not line.lstrip().startswith("#"):
            assert "[paper]" in line or "[assumed]" in line, line
    raw = tomllib.loads(text)["material"]
    assert raw["powder_per_binder_by_weight"] == 1.8
    # the file and the schema's defaults agree, so every profile without [material] gets the same ink
    for key, value in raw.items():
        assert SCHEMA["material"][key][1] == value, key
    for name in list_profiles():
        assert dict(load_profile(name)["material"]) == dict(load_profile("sandraw-s180")["material"])


def test_m0_volume_fraction_and_density_by_hand():
    mat = material_from_profile(load_profile("sandraw-s180")["material"])
    phi = (1.8 / 7.5) / (1.8 / 7.5 + 1 / 1.1)
    assert mat.volume_fraction_r == pytest.approx(phi) and 0.20 < phi < 0.23   # MAGNETICS.md: 20-23 vol%
    assert mat.weight_fraction_r == pytest.approx(1.8 / 2.8)                    # 64 wt%
    assert 2400 < mat.density_kg_m3 < 2600                                     # 2.4-2.6 g/cm3
    assert mat.magnetisation_a_m == pytest.approx(0.6 * phi * 1.0 / (4e-7 * math.pi))
    assert material_from_profile(load_profile("sandraw-s180")["material"], m0_ka_m=50).magnetisation_a_m == 50e3


def test_bad_material_values_are_refused(tmp_path):
    p = tmp_path / "p.toml"
    p.write_text('[profile]\nname = "p"\nextends = "sandraw-s180"\n[material]\nbinder_density_g_cm3 = 0\n')
    with pytest.raises(ProfileError, match="binder_density_g_cm3 = 0: must be above 0"):
        load_profile(str(p))
    p.write_text('[profile]\nname = "p"\nextends = "sandraw-s180"\n[material]\nremanence = 1\n')
    with pytest.raises(ProfileError, match="not valid in section \\[material\\]"):
        load_profile(str(p))
