"""Slicer set-up: install gcodemag's post-processing script into Cura's scripts folder.

PrusaSlicer, SuperSlicer, OrcaSlicer and BambuStudio run a command after export (the README's
"Slicer set-up"); Cura runs Python scripts instead, so gcodemag ships one (``GcodemagMagnetise.py``,
data here, never imported by gcodemag) and :func:`install_cura` copies it where Cura looks.
"""

from __future__ import annotations

import os
import re
import sys
from importlib import resources
from pathlib import Path

from ..errors import InputError

__all__ = ["cura_script_text", "cura_script_folders", "install_cura", "SCRIPT_NAME"]

SCRIPT_NAME = "GcodemagMagnetise.py"


def cura_script_text(command: list[str] | None = None) -> str:
    """The script, with the command that runs this gcodemag filled in (default: this Python with
    ``-m gcodemag.cli``, which works whatever PATH Cura starts with)."""
    text = resources.files(__package__).joinpath(SCRIPT_NAME).read_text(encoding="utf-8")
    cmd = list(command or [sys.executable, "-m", "gcodemag.cli"])
    return text.replace('GCODEMAG_COMMAND = ["gcodemag"]', f"GCODEMAG_COMMAND = {cmd!r}", 1)


def cura_script_folders(home: Path | None = None, platform: str | None = None,
                        appdata: str | None = None) -> list[Path]:
    """Cura's per-user scripts folders, newest version first (Cura's Resources storage path:
    ``~/.local/share/cura/<version>/scripts`` on Linux, ``%APPDATA%\\cura\\<version>\\scripts`` on
    Windows, ``~/Library/Application Support/cura/<version>/scripts`` on macOS)."""
    home = home or Path.home()
    platform = platform or sys.platform
    if platform.startswith("win"):
        base = Path(appdata or os.environ.get("APPDATA", home / "AppData" / "Roaming")) / "cura"
    elif platform == "darwin":
        base = home / "Library" / "Application Support" / "cura"
    else:
        base = Path(os.environ.get("XDG_DATA_HOME", home / ".local" / "share")) / "cura"
    if not base.is_dir():
        return []
    versions = [p for p in base.iterdir() if p.is_dir() and re.fullmatch(r"\d+(\.\d+)*", p.name)]
    versions.sort(key=lambda p: [int(x) for x in p.name.split(".")], reverse=True)
    return [v / "scripts" for v in versions]


def install_cura(folder: str | os.PathLike | None = None, *, command: list[str] | None = None) -> Path:
    """Write the script into ``folder`` (default: the newest Cura's scripts folder); returns its path."""
    if folder is None:
        found = cura_script_folders()
        if not found:
            raise InputError("no Cura settings folder found (start Cura once, or give --folder "
                             "CURA_CONFIG/<version>/scripts)")
        target_dir = found[0]
    else:
        target_dir = Path(folder)
    target_dir.mkdir(parents=True, exist_ok=True)
    from ..files.outputs import atomic_write
    target = target_dir / SCRIPT_NAME
    atomic_write(str(target), [cura_script_text(command)])
    return target
