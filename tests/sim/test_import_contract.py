"""The check shares no code with what it checks: nothing in gcodemag/sim/ imports the processor, the
splitter or the API over them, directly, relatively, inside a function, or through another gcodemag
module it imports."""

from __future__ import annotations

import ast
from pathlib import Path

import gcodemag

PKG = Path(gcodemag.__file__).resolve().parent
FORBIDDEN = {"gcodemag.process", "gcodemag.split", "gcodemag.api"}


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path, source: str | None = None) -> set[str]:
    """Every module an import statement anywhere in the file names (relative ones resolved), with
    ``from X import y`` counted as X and as X.y (y may be a submodule)."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    text = path.read_text(encoding="utf-8") if source is None else source
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


def _file_of(module: str) -> Path | None:
    if not module.startswith("gcodemag"):
        return None
    rel = Path(*module.split(".")[1:])
    for cand in (PKG / rel.with_suffix(".py"), PKG / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def _closure(start: list[Path]) -> dict[str, str]:
    """gcodemag modules reachable by imports from ``start``: {module: the module that imports it}.
    The package's own __init__ (which imports the API for users) is not followed."""
    seen: dict[str, str] = {}
    todo = [(p, _module_name(p)) for p in start]
    done: set[Path] = set()
    while todo:
        path, who = todo.pop()
        if path in done:
            continue
        done.add(path)
        for mod in _imports(path):
            f = _file_of(mod)
            if f is None or f == PKG / "__init__.py":
                continue
            seen.setdefault(mod, who)
            todo.append((f, _module_name(f)))
    return seen


SIM = sorted((PKG / "sim").glob("*.py"))


def test_the_contract_sees_imports_in_every_form():
    source = (
        "import gcodemag.process\n"
        "from gcodemag import api\n"
        "def f():\n"
        "    from ..split import line_pieces\n"
        "    from . import planner\n"
        "class C:\n"
        "    def g(self):\n"
        "        import gcodemag.io as io\n")
    found = _imports(PKG / "sim" / "example.py", source)
    assert FORBIDDEN <= found
    assert {"gcodemag.sim.planner", "gcodemag.io"} <= found


def test_sim_imports_neither_process_nor_split_nor_api():
    assert SIM, "no modules found in gcodemag/sim"
    for path in SIM:
        direct = _imports(path) & FORBIDDEN
        assert not direct, f"{path.name} imports {sorted(direct)}"
    reach = _closure(SIM)
    bad = {m: who for m, who in reach.items() if m in FORBIDDEN}
    assert not bad, f"reached through imports: {bad}"
