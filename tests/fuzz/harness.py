"""The invariants every run of gcodemag must keep, checked on whatever the fuzzers feed it.

Written from the README's promises, not from the code under test: the coil state is read back with
an interpreter of the profile's templates written here, and the restore follows the README's rule
("every line gcodemag inserts ends in ``; gcodemag...``; the first piece of a split move keeps the
original line after ``of:``").

- exit 0, 1 (``check`` only) or 2, never a traceback;
- on exit 2, no output file and no temporary file left behind;
- the input (and the map and profile) byte-identical afterwards;
- the coil off at the end of every output;
- restoring an output gives the input back byte for byte, so no inserted line is unmarked;
- ``--reprocess`` of an output gives the same output (idempotence).
"""

from __future__ import annotations

import os
import pathlib
import re
import tomllib
from dataclasses import dataclass

from click.testing import CliRunner

ROOT = pathlib.Path(__file__).resolve().parents[2]
PROFILES = ROOT / "profiles"
SHIPPED = ("sandraw-s180", "marlin-m42", "klipper", "reprapfirmware")
MARK = "; gcodemag"
SPLIT = "; gcodemag-split "
BOM = "\ufeff"


@dataclass
class Run:
    args: list
    code: int
    output: str
    exception: BaseException | None

    def describe(self) -> str:
        return f"gcodemag {' '.join(map(str, self.args))} -> exit {self.code}\n{self.output[-2000:]}"


def run_cli(args) -> Run:
    """Run the real click entry point in this process (the same code as the console script)."""
    from gcodemag.cli import main
    res = CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=True)
    exc = res.exception
    if isinstance(exc, SystemExit):
        exc = None
    return Run(list(args), res.exit_code, res.output, exc)


def assert_clean_exit(run: Run, allowed=(0, 2)) -> None:
    if run.exception is not None:
        import traceback
        tb = "".join(traceback.format_exception(run.exception))
        raise AssertionError(f"traceback (uncaught {type(run.exception).__name__}):\n{run.describe()}\n{tb}")
    assert run.code in allowed, run.describe()
    assert "Traceback (most recent call last)" not in run.output, run.describe()


def leftovers(directory: pathlib.Path) -> list[str]:
    """Temporary files gcodemag's atomic writers could leave (``.NAME.XXXX.tmp``)."""
    return sorted(p.name for p in directory.iterdir() if p.name.startswith(".") and p.name.endswith(".tmp"))


# -- the coil, read back independently ------------------------------------------------------------

def _profile_data(profile: str | os.PathLike) -> dict:
    path = pathlib.Path(profile)
    if not path.suffix:
        path = PROFILES / f"{profile}.toml"
    data = tomllib.loads(path.read_text())
    ext = data.get("profile", {}).get("extends")
    if ext:
        base = _profile_data(ext if "/" in ext or ext.endswith(".toml") else ext)
        for sec, vals in data.items():
            if isinstance(vals, dict):
                base.setdefault(sec, {}).update(vals)
        return base
    return data


class CoilReader:
    """Coil on/off from the *last* line of each of the profile's coil sequences (the enable output).

    A line is that command when its fixed words all appear; its template field (``S{duty}``,
    ``VALUE={duty_r}``) gives the value: zero is off, anything else (or no value at all, as a bare
    ``M3`` is full power on Marlin) is on.
    """

    def __init__(self, profile: str | os.PathLike) -> None:
        data = _profile_data(profile)
        variables = {k: str(v) for k, v in data.get("variables", {}).items()}
        coil = data["coil"]
        self.rules = []
        for key in ("n", "s", "off"):
            tmpl = coil[key][-1]
            for k, v in variables.items():
                tmpl = tmpl.replace("{" + k + "}", v)
            words = tmpl.upper().split()
            fixed, field = [], None
            for w in words:
                if "{" in w:
                    field = w[: w.index("{")]
                else:
                    fixed.append(w)
            self.rules.append((key, fixed, field))

    @staticmethod
    def _words(raw: str) -> list[str]:
        code = re.sub(r"\([^)]*\)", " ", raw.split(";", 1)[0])
        return code.upper().split()

    def state_after(self, lines) -> bool:
        """True when the coil is on after the last of ``lines``."""
        on = False
        for raw in lines:
            words = self._words(raw)
            if not words:
                continue
            for key, fixed, field in self.rules:
                if words[0] != fixed[0] or not all(w in words for w in fixed):
                    continue
                if field is None:
                    on = key != "off"
                    break
                value = next((w[len(field):] for w in words if w.startswith(field) and w not in fixed),
                             None)
                try:
                    on = value is None or float(value) != 0.0
                except ValueError:
                    on = True  # a value the firmware would read somehow: assume the worst
                break
        return on


# -- restore, from the README's rule --------------------------------------------------------------

def restore(text: str) -> str:
    """The README's rule. An input without a final newline gives an output whose last line (the
    final coil-off) has none, so dropping that line leaves the text without one too. A UTF-8
    byte-order mark written before the header is the slicer's: it stays when the header goes."""
    out = []
    if text.startswith(BOM) and MARK in text.splitlines()[0]:
        out.append(BOM)
        text = text[1:]
    lines = text.splitlines(keepends=True)
    dropped_last = False
    for raw in lines:
        body = raw.rstrip("\r\n")
        nl = raw[len(body):]
        pos = body.find(SPLIT)
        dropped_last = True
        if pos >= 0:
            rest = body[pos + len(SPLIT):]
            if rest.startswith("1/") and " of: " in rest:
                out.append(rest[rest.index(" of: ") + 5:] + nl)
                dropped_last = False
            continue
        if MARK in body:
            continue
        out.append(raw)
        dropped_last = False
    if lines and dropped_last and lines[-1] == lines[-1].rstrip("\r\n") and out:
        out[-1] = out[-1].rstrip("\r\n")
    return "".join(out)


def check_process_output(src: pathlib.Path, out: pathlib.Path, profile: str, before: bytes) -> None:
    """Invariants of a successful ``process``: input intact, coil off, byte-exact restore."""
    assert src.read_bytes() == before, "the input changed"
    text = out.read_bytes().decode("utf-8", "surrogateescape")
    assert not CoilReader(profile).state_after(text.splitlines()), "coil left on at the end"
    original = before.decode("utf-8", "surrogateescape")
    if MARK not in original:
        restored = restore(text)
        assert restored == original, _first_difference(restored, original)


def _first_difference(a: str, b: str) -> str:
    la, lb = a.splitlines(keepends=True), b.splitlines(keepends=True)
    for k, (x, y) in enumerate(zip(la, lb)):
        if x != y:
            return f"restore differs at line {k + 1}: {x!r} != {y!r}"
    return f"restore differs in length: {len(la)} lines vs {len(lb)}"
