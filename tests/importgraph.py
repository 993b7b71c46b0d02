"""The package's import graph read from the source with ``ast`` (nothing is imported), for the layering
contracts in ``tests/test_layers.py`` and ``tests/sim/test_import_contract.py``."""

from __future__ import annotations

import ast
from pathlib import Path

import gcodemag

PKG = Path(gcodemag.__file__).resolve().parent


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path, source: str | None = None) -> set[str]:
    """Every module an import statement anywhere in the file names (relative ones resolved), with
    ``from X import y`` counted as X and as X.y (y may be a submodule)."""
    name = module_name(path)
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


def file_of(module: str) -> Path | None:
    if module != "gcodemag" and not module.startswith("gcodemag."):
        return None
    rel = Path(*module.split(".")[1:])
    for cand in (PKG / rel.with_suffix(".py"), PKG / rel / "__init__.py"):
        if cand.is_file():
            return cand
    return None


def closure(start: list[Path]) -> dict[str, str]:
    """gcodemag modules reachable by imports from ``start``: {module: the module that imports it}.
    The package root (lazy, PEP 562) is not followed."""
    seen: dict[str, str] = {}
    todo = [(p, module_name(p)) for p in start]
    done: set[Path] = set()
    while todo:
        path, who = todo.pop()
        if path in done:
            continue
        done.add(path)
        for mod in imports(path):
            f = file_of(mod)
            if f is None or f == PKG / "__init__.py":
                continue
            seen.setdefault(mod, who)
            todo.append((f, module_name(f)))
    return seen


def modules(subpackage: str) -> list[Path]:
    """The .py files of ``gcodemag/<subpackage>/`` (or of one module ``gcodemag/<name>.py``)."""
    folder = PKG / subpackage
    return sorted(folder.rglob("*.py")) if folder.is_dir() else [PKG / f"{subpackage}.py"]
