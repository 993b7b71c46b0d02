"""Printer profiles: TOML files that say how this printer drives the coil and how it moves.

Shipped profiles live in the repository's ``profiles/`` folder and inside the installed package
(``gcodemag/profiles``). ``--profile`` takes a shipped name or a path to a user file; a user file may
``extends = "sandraw-s180"`` and override only what differs. Every key is checked against one schema
(:data:`gcodemag.profile_schema.SCHEMA`), which also documents the profile format; an unknown key is
an error naming the nearest valid key.
"""

from __future__ import annotations

import difflib
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from .errors import ProfileError
from .coil import POLARITY_KEYS, render_coil
from .profile_schema import validate

__all__ = ["Profile", "DEFAULT_PROFILE", "load_profile", "list_profiles", "profile_dirs", "resolve_profile"]

DEFAULT_PROFILE = "sandraw-s180"

#: How deep ``extends`` may chain (a profile extending one extending one ...).
MAX_EXTENDS_DEPTH = 32


@dataclass(frozen=True)
class Profile:
    """A resolved printer profile. ``data`` holds every section with defaults filled in."""

    name: str
    source: str
    data: Mapping[str, Mapping[str, Any]]
    #: every file read to build it: this one and those it extends
    files: tuple[str, ...] = ()

    def __getitem__(self, section: str) -> Mapping[str, Any]:
        return self.data[section]

    @property
    def sync(self) -> str:
        return self.data["coil"]["sync"]

    @property
    def firmware(self) -> str:
        return self.data["profile"]["firmware"]

    def coil_commands(self, polarity: str, duty_r: float = 1.0) -> tuple[str, ...]:
        """G-code lines that set ``polarity`` ("N", "S" or "off"), variables substituted."""
        return render_coil(self.data["coil"][POLARITY_KEYS[polarity]], self.data["variables"], duty_r,
                           self.source)

    def describe(self) -> str:
        lines = [f"# {self.name} ({self.source})"]
        for section, values in self.data.items():
            lines.append(f"[{section}]")
            for k, v in values.items():
                if v is not None:
                    lines.append(f"{k} = {_toml_value(v)}")
        return "\n".join(lines)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return repr(v)


def profile_dirs() -> list[Path]:
    """Where shipped profiles are looked for: inside the package, then the source tree."""
    here = Path(__file__).resolve().parent
    return [d for d in (here / "profiles", here.parent / "profiles") if d.is_dir()]


def list_profiles() -> list[str]:
    names: dict[str, None] = {}
    for d in profile_dirs():
        for p in sorted(d.glob("*.toml")):
            names.setdefault(p.stem, None)
    return list(names)


def is_path(name_or_path: str) -> bool:
    """A profile given with a folder separator or ending in ``.toml`` is a file; anything else is
    the name of a shipped profile, whatever the current folder holds."""
    return "/" in name_or_path or os.sep in name_or_path or name_or_path.endswith(".toml")


def _find(name_or_path: str) -> Path:
    if is_path(name_or_path):
        p = Path(name_or_path).expanduser()
        if p.is_dir():
            raise ProfileError("is a directory, not a profile file", file=name_or_path)
        if not p.is_file():
            raise ProfileError("profile file not found", file=name_or_path)
        return p
    for d in profile_dirs():
        cand = d / f"{name_or_path}.toml"
        if cand.is_file():
            return cand
    known = list_profiles()
    near = difflib.get_close_matches(name_or_path, known, n=1)
    hint = f" (did you mean '{near[0]}'?)" if near else ""
    raise ProfileError(f"unknown profile '{name_or_path}'{hint}; shipped: {', '.join(known)} "
                       "(a file needs a path: ./NAME.toml)")


def _read(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except RecursionError:  # tomllib parses nested arrays and inline tables recursively
        raise ProfileError("TOML nested too deeply (arrays or tables within each other)",
                           file=str(path)) from None
    except OSError as exc:
        raise ProfileError(f"cannot read profile: {exc.strerror}", file=str(path)) from None
    except UnicodeDecodeError:
        raise ProfileError("profile is not UTF-8 text", file=str(path)) from None
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"TOML syntax error: {exc}", file=str(path)) from None


def _merge(base: dict, over: dict) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for section, values in over.items():
        if isinstance(values, dict) and isinstance(out.get(section), dict):
            merged = dict(out[section])
            for k, v in values.items():
                if isinstance(v, dict) and isinstance(merged.get(k), dict):
                    merged[k] = {**merged[k], **v}
                else:
                    merged[k] = v
            out[section] = merged
        else:
            out[section] = values
    return out


def load_profile(name_or_path: str | None = None, *, _seen: tuple[str, ...] = ()) -> Profile:
    """Load a shipped profile by name, or a user profile file (which may extend a shipped one)."""
    path = _find(name_or_path or DEFAULT_PROFILE)
    files: list[str] = []
    raw = _resolve(path, _seen, files)
    data = validate(raw, str(path))
    return Profile(data["profile"]["name"], str(path), MappingProxyType(data), tuple(files))


def resolve_profile(profile: "str | Profile | None") -> Profile:
    """A Profile as given, or loaded by name or path (None: the default profile)."""
    return profile if isinstance(profile, Profile) else load_profile(profile)


def _resolve(path: Path, seen: tuple[str, ...], files: list[str]) -> dict:
    key = str(path.resolve())
    if key in seen:
        raise ProfileError("profiles extend each other in a loop", file=str(path))
    if len(seen) >= MAX_EXTENDS_DEPTH:
        raise ProfileError(f"[profile] extends: more than {MAX_EXTENDS_DEPTH} profiles extend each "
                           f"other in a chain (this file is at depth {len(seen) + 1})",
                           file=str(path))
    files.append(str(path))
    raw = _read(path)
    parent = raw.get("profile", {}).get("extends") if isinstance(raw.get("profile"), dict) else None
    if parent is not None and not isinstance(parent, str):
        raise ProfileError(f"[profile] extends = {parent!r}: expected a profile name or path",
                           file=str(path))
    if parent:
        # a name is a shipped profile; a path is relative to this file's folder
        ppath = _find(str(path.parent / parent) if is_path(parent) else parent)
        base = _resolve(ppath, seen + (key,), files)
        base.get("profile", {}).pop("extends", None)
        raw = _merge(base, raw)
    return raw
