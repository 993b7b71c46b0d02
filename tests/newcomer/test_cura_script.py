"""The Cura post-processing script, loaded and run the way Cura's PostProcessingPlugin does.

Cura itself (Qt, Uranium) is not on this machine; its script API is small and is reproduced here
from Cura's source (plugins/PostProcessingPlugin/PostProcessingPlugin.py ``loadScripts``: the file
is executed as module ``PostProcessingPlugin.PostProcessingPlugin.<name>``, its class of the same
name is instantiated and ``getSettingData()`` must give a name and a key; ``Script.py``: the
settings JSON, ``getSettingValueByKey`` and ``execute(list of str) -> list of str``). The G-code is
real Cura output, cut into layers as Cura hands it over, and the script runs the real gcodemag.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap

import pytest
from click.testing import CliRunner

from gcodemag.cli import main
from gcodemag.slicers import cura_script_folders, cura_script_text, install_cura
from tests.conftest import SAMPLES

SCRIPT_PY = textwrap.dedent('''
    import collections, json

    class Script:
        """Cura's base class as far as a script sees it (settings from the JSON, or set values)."""
        def __init__(self):
            data = self.getSettingData()
            for key in ("name", "key", "metadata", "version", "settings"):
                assert key in data, key
            for name, s in data["settings"].items():
                assert {"label", "description", "type", "default_value"} <= set(s), name
                assert s["type"] in ("str", "int", "float", "bool", "enum", "extruder"), s["type"]
            self._values = {}

        def getSettingData(self):
            return json.loads(self.getSettingDataString(), object_pairs_hook=collections.OrderedDict)

        def getSettingValueByKey(self, key):
            return self._values.get(key, self.getSettingData()["settings"][key]["default_value"])

        def execute(self, data):
            raise NotImplementedError()
''')


@pytest.fixture
def cura(tmp_path, monkeypatch):
    """Cura's plugin package with the script installed in a scripts folder; returns a loader."""
    plugin = tmp_path / "plugins" / "PostProcessingPlugin"
    plugin.mkdir(parents=True)
    (plugin / "__init__.py").write_text("")
    (plugin / "Script.py").write_text(SCRIPT_PY)
    monkeypatch.syspath_prepend(str(tmp_path / "plugins"))
    scripts = tmp_path / "cura" / "5.9" / "scripts"

    def load():
        path = install_cura(scripts)
        name = path.stem
        spec = importlib.util.spec_from_file_location("PostProcessingPlugin.PostProcessingPlugin." + name, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        script = getattr(module, name)()
        assert script.getSettingData()["key"] == name
        return script
    yield load
    for m in [m for m in sys.modules if m.startswith("PostProcessingPlugin")]:
        del sys.modules[m]


def _cura_layers(text: str) -> list[str]:
    """A Cura file as the plugin receives it: one string per ';LAYER:' section, start and end apart."""
    parts, cur = [], []
    for line in text.splitlines(keepends=True):
        if line.startswith(";LAYER:") and cur:
            parts.append("".join(cur))
            cur = []
        cur.append(line)
    parts.append("".join(cur))
    return parts


def test_the_script_magnetises_cura_output_as_the_command_does(cura, tmp_path):
    script = cura()
    script._values["pole_map"] = str(SAMPLES / "bar-snns.toml")
    text = (SAMPLES / "cura_bar.gcode").read_text(encoding="utf-8")
    out = script.execute(_cura_layers(text))
    assert isinstance(out, list) and all(isinstance(s, str) for s in out)
    assert sum(s.startswith(";LAYER:") for s in out) == text.count("\n;LAYER:")
    src = tmp_path / "same.gcode"
    src.write_text(text, encoding="utf-8")
    r = CliRunner().invoke(main, ["process", str(src), "--pole-map", str(SAMPLES / "bar-snns.toml"),
                                  "-o", str(tmp_path / "ref.gcode")])
    assert r.exit_code == 0, r.output
    assert "".join(out) == (tmp_path / "ref.gcode").read_text(encoding="utf-8")
    assert "M3 S255 ; gcodemag" in "".join(out) and "M4 S255 ; gcodemag" in "".join(out)


@pytest.mark.parametrize("setup,words", [
    ({}, "no pole map set"),
    ({"pole_map": "/no/such/map.toml"}, "map.toml"),
    ({"pole_map": str(SAMPLES / "bar-snns.toml"), "command": "/no/such/gcodemag"}, "could not run"),
    ({"pole_map": str(SAMPLES / "bar-snns.toml"), "extra": "--no-such-option"}, "no-such-option"),
])
def test_a_failure_leaves_nothing_to_print_and_says_why(cura, setup, words):
    script = cura()
    script._values.update(setup)
    out = "".join(script.execute(_cura_layers((SAMPLES / "cura_bar.gcode").read_text())))
    assert "gcodemag: FAILED" in out and words in out
    assert not any(line.startswith(("G0", "G1", "M3", "M4")) for line in out.splitlines())


def test_the_script_runs_this_gcodemag_whatever_the_path():
    text = cura_script_text()
    assert f"GCODEMAG_COMMAND = {[sys.executable, '-m', 'gcodemag.cli']!r}" in text
    compile(text, "GcodemagMagnetise.py", "exec")  # Cura's Python compiles it


def test_cura_settings_folders_newest_first(tmp_path):
    for v in ("4.13", "5.9", "5.10", "notaversion"):
        (tmp_path / ".local" / "share" / "cura" / v).mkdir(parents=True)
    got = cura_script_folders(home=tmp_path, platform="linux")
    assert [p.parent.name for p in got] == ["5.10", "5.9", "4.13"]
    (tmp_path / "Roaming" / "cura" / "5.9").mkdir(parents=True)
    assert cura_script_folders(home=tmp_path, platform="win32", appdata=str(tmp_path / "Roaming")) == [
        tmp_path / "Roaming" / "cura" / "5.9" / "scripts"]


def test_install_command(tmp_path):
    r = CliRunner().invoke(main, ["slicer", "install-cura", "--folder", str(tmp_path / "s")])
    assert r.exit_code == 0 and (tmp_path / "s" / "GcodemagMagnetise.py").is_file(), r.output
    r = subprocess.run([sys.executable, "-m", "gcodemag.cli", "slicer", "install-cura"],
                       env={"HOME": str(tmp_path / "empty"), "PATH": "/usr/bin:/bin"},
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no Cura settings folder found" in r.stderr and "Traceback" not in r.stderr
