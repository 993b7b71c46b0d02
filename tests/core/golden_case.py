"""The golden case-file format: one file per case, input, options and expected output together.

A case file (``tests/core/golden/NAME.case``)::

    ; case: what the case shows (one line)
    ; map: bar_abs.toml                  <- beside the case, or samples/NAME.toml from the checkout
    ; options: { annotate_moves = true } <- optional: keyword arguments of gcodemag.process (TOML)
    ; ==== input
    ...the G-code given to gcodemag, byte for byte...
    ; ==== output
    ...what gcodemag must write, byte for byte...

The header lines before ``; ==== input`` are the case's own; the sections run to the next marker
(or the end of the file). Line endings inside the sections are kept as written.

``python -m tests.core.golden_case NAME...`` (from the checkout) rewrites the output section of
those cases with what gcodemag writes now: for a deliberate change of the output, to be reviewed
in the diff like any other.
"""

from __future__ import annotations

import pathlib
import sys
import tomllib
from dataclasses import dataclass

ROOT = pathlib.Path(__file__).resolve().parents[2]
GOLDEN = pathlib.Path(__file__).parent / "golden"
INPUT = "; ==== input"
OUTPUT = "; ==== output"


@dataclass
class Case:
    name: str
    about: str
    map_path: pathlib.Path
    options: dict
    input: str
    output: str | None

    def write_input(self, folder: pathlib.Path) -> pathlib.Path:
        path = folder / f"{self.name}.gcode"
        path.write_bytes(self.input.encode())
        return path


def case_names() -> list[str]:
    return sorted(p.stem for p in GOLDEN.glob("*.case"))


def load_case(name: str) -> Case:
    text = (GOLDEN / f"{name}.case").read_bytes().decode()
    lines = _lines(text)
    heads = [ln.rstrip("\r\n") for ln in lines]
    if INPUT not in heads:
        raise ValueError(f"{name}.case: no '{INPUT}' line")
    i = heads.index(INPUT)
    o = heads.index(OUTPUT) if OUTPUT in heads else len(lines)
    meta = {}
    for ln in heads[:i]:
        key, _, value = ln.removeprefix(";").partition(":")
        meta[key.strip()] = value.strip()
    ref = meta["map"]
    map_path = ROOT / ref if ref.startswith("samples/") else GOLDEN / ref
    options = tomllib.loads("o = " + meta["options"])["o"] if meta.get("options") else {}
    output = "".join(lines[o + 1:]) if o < len(lines) else None
    return Case(name, meta.get("case", ""), map_path, options, "".join(lines[i + 1:o]), output)


def _lines(text: str) -> list[str]:
    """Lines with their endings, split at LF only (a CR or form feed stays inside its line)."""
    parts = text.split("\n")
    return [p + "\n" for p in parts[:-1]] + ([parts[-1]] if parts[-1] else [])


def render(case: Case, output: str) -> str:
    head = f"; case: {case.about}\n"
    ref = case.map_path
    head += f"; map: {ref.relative_to(ROOT) if ref.parent != GOLDEN else ref.name}\n"
    if case.options:
        inner = ", ".join(f"{k} = {_toml(v)}" for k, v in case.options.items())
        head += f"; options: {{ {inner} }}\n"
    return head + INPUT + "\n" + case.input + OUTPUT + "\n" + output


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def run_case(case: Case, folder: pathlib.Path, **extra) -> bytes:
    """What gcodemag writes for the case's input (read from ``folder``, so the header names the
    map file as the case does)."""
    import gcodemag
    src = case.write_input(folder)
    out = folder / f"{case.name}.out.gcode"
    gcodemag.process(str(src), str(case.map_path), output=str(out), **case.options, **extra)
    return out.read_bytes()


def _update(names: list[str]) -> None:
    import tempfile
    for name in names:
        case = load_case(name)
        with tempfile.TemporaryDirectory() as tmp:
            out = run_case(case, pathlib.Path(tmp)).decode()
        (GOLDEN / f"{name}.case").write_bytes(render(case, out).encode())
        print(f"wrote {name}.case")


if __name__ == "__main__":
    _update(sys.argv[1:] or case_names())
