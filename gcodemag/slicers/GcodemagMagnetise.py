# gcodemag's post-processing script for Ultimaker Cura (Extensions > Post Processing > Modify G-Code
# > Add a script > "Magnetise with gcodemag"). Installed by `gcodemag slicer install-cura`; it is
# not imported by gcodemag itself.
#
# Cura's post-processing plugin runs Python scripts, not commands: this one hands the sliced G-code
# to the gcodemag command (`gcodemag process`) and gives Cura back what it wrote. Cura's API, read
# from its source (plugins/PostProcessingPlugin/Script.py and PostProcessingPlugin.py):
#   - the class is named as the file and derives from ..Script.Script;
#   - getSettingDataString() returns the settings as JSON (name, key, metadata, version, settings);
#   - execute(data) receives the G-code as a list of strings (header, start, one per ";LAYER:", end)
#     and returns the new list; an exception is only logged by Cura, which then keeps the G-code
#     unchanged - so a failure here returns a file with no moves instead, never an unmagnetised print.
import json
import os
import shlex
import subprocess
import tempfile

from ..Script import Script

#: Filled in by `gcodemag slicer install-cura`: the command that runs gcodemag on this machine.
GCODEMAG_COMMAND = ["gcodemag"]


class GcodemagMagnetise(Script):
    def getSettingDataString(self):
        return json.dumps({
            "name": "Magnetise with gcodemag",
            "key": "GcodemagMagnetise",
            "metadata": {},
            "version": 2,
            "settings": {
                "pole_map": {
                    "label": "Pole map", "description": "Path of the pole map (TOML).",
                    "type": "str", "default_value": ""},
                "profile": {
                    "label": "Printer profile", "description": "gcodemag profile name or path.",
                    "type": "str", "default_value": "sandraw-s180"},
                "command": {
                    "label": "gcodemag command",
                    "description": "How to run gcodemag; empty: " + " ".join(GCODEMAG_COMMAND),
                    "type": "str", "default_value": ""},
                "extra": {
                    "label": "Extra options", "description": "More `gcodemag process` options.",
                    "type": "str", "default_value": ""},
            },
        })

    def execute(self, data):
        pole_map = (self.getSettingValueByKey("pole_map") or "").strip()
        if not pole_map:
            return _failed("no pole map set (Post Processing > Magnetise with gcodemag > Pole map)")
        command = _split(self.getSettingValueByKey("command") or "") or list(GCODEMAG_COMMAND)
        folder = tempfile.mkdtemp(prefix="gcodemag-cura-")
        src, out = os.path.join(folder, "sliced.gcode"), os.path.join(folder, "magnetised.gcode")
        try:
            with open(src, "w", encoding="utf-8", newline="") as f:
                f.write("".join(data))
            args = command + ["process", src, "--pole-map", pole_map, "-o", out,
                              "--profile", self.getSettingValueByKey("profile") or "sandraw-s180"]
            args += _split(self.getSettingValueByKey("extra") or "")
            try:
                run = subprocess.run(args, capture_output=True, text=True, timeout=3600)
            except (OSError, subprocess.SubprocessError) as exc:
                return _failed(f"could not run {args[0]}: {exc}")
            if run.returncode != 0:
                return _failed(run.stderr.strip() or f"exit code {run.returncode}")
            with open(out, encoding="utf-8", newline="") as f:
                return _layers(f.read())
        finally:
            for p in (src, out):
                if os.path.exists(p):
                    os.remove(p)
            os.rmdir(folder)


def _split(text):
    """Words of a command line typed into a setting; on Windows backslashes are path separators
    and "double quotes" group words."""
    if os.name != "nt":
        return shlex.split(text)
    words = shlex.split(text, posix=False)
    return [w[1:-1] if len(w) >= 2 and w[0] == w[-1] == '"' else w for w in words]


def _layers(text):
    """The G-code back as Cura's list: a new element before each ";LAYER:" line."""
    parts, start = [], 0
    lines = text.splitlines(keepends=True)
    for k, line in enumerate(lines):
        if line.startswith(";LAYER:") and k > start:
            parts.append("".join(lines[start:k]))
            start = k
    parts.append("".join(lines[start:]))
    return parts


def _failed(message):
    # No moves at all: the printer does nothing, and the user sees why on its screen and in the file.
    lines = ["; gcodemag: FAILED, nothing to print: " + line for line in message.splitlines() or [""]]
    return [";FLAVOR:Marlin\n" + "\n".join(lines) + "\nM117 gcodemag failed: see the G-code file\n"]
