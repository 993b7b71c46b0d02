"""Only gcodemag/cli/ (and the console script) prints, exits, handles signals or reads the
terminal; the layers below raise and return. Checked on the source: every call and import in every
module outside the CLI, including those inside functions."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import gcodemag

PKG = Path(gcodemag.__file__).resolve().parent
#: The CLI itself and the console script.
OUTSIDE = ("cli", "_entry.py")
#: The exceptions, by module and offence: the virtual printer sets up the pseudo-terminal it *is*
#: (raw mode on its own pty), not the user's terminal; the staged outputs hold the terminating
#: signals (pthread_sigmask) for the few system calls that make and register a temporary file, so a
#: Ctrl-C cannot leave it behind. That installs no handler: what a signal does stays the CLI's.
ALLOWED = {"emulate/link.py": {"import termios", "import tty"}, "files/outputs.py": {"import signal"}}
#: Calls that talk to the user or end the process.
CALLS = {"print", "input", "exit", "quit", "sys.exit", "os._exit", "signal.signal", "click.echo",
         "click.secho", "click.confirm", "click.prompt", "sys.stdin.read", "sys.stdin.readline",
         "sys.stderr.write"}
#: Modules only the CLI needs.
MODULES = {"click", "termios", "tty", "signal"}


def _modules() -> list[Path]:
    return sorted(p for p in PKG.rglob("*.py") if p.relative_to(PKG).parts[0] not in OUTSIDE)


def _dotted(node: ast.AST) -> str:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return f"{_dotted(node.value)}.{node.attr}"
    return "?"


def _offences(source: str) -> list[str]:
    """'line N: what' for each offence, in line order."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Call) and _dotted(node.func) in CALLS:
            out.append((node.lineno, f"{_dotted(node.func)}()"))
        elif isinstance(node, ast.Raise) and node.exc is not None and "SystemExit" in ast.unparse(node.exc):
            out.append((node.lineno, "raise SystemExit"))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, f"import {a.name}") for a in node.names
                    if a.name.split(".")[0] in MODULES]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module \
                and node.module.split(".")[0] in MODULES:
            out.append((node.lineno, f"from {node.module} import ..."))
    return [f"line {n}: {what}" for n, what in sorted(out)]


def test_the_check_sees_each_kind_of_offence():
    source = ("import sys\nimport click\nfrom signal import SIGTERM\ndef f():\n    print('x')\n"
              "    sys.exit(2)\n    raise SystemExit(1)\n    click.echo('y')\n")
    assert [o.split(": ", 1)[1] for o in _offences(source)] == [
        "import click", "from signal import ...", "print()", "sys.exit()", "raise SystemExit",
        "click.echo()"]
    assert _offences("import sys\nsys.stdout.flush()\nlog = print_report\n") == []


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(PKG)))
def test_no_printing_or_exiting_below_the_cli(path):
    allowed = ALLOWED.get(path.relative_to(PKG).as_posix(), set())
    found = [o for o in _offences(path.read_text(encoding="utf-8")) if o.split(": ", 1)[1] not in allowed]
    assert found == []
