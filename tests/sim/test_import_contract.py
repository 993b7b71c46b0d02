"""The check shares no code with what it checks: nothing in gcodemag/sim/ imports the processor (any
of its modules: process.py, process_analysis.py, ...), the splitter or the API over them, directly,
relatively, inside a function, or through another gcodemag module it imports."""

from __future__ import annotations

from tests.importgraph import PKG, closure, imports

#: The processor's modules are process.py and process_*.py; a prefix covers a new one too.
FORBIDDEN_PREFIXES = ("gcodemag.process", "gcodemag.split", "gcodemag.api")


def _forbidden(module: str) -> bool:
    return module.startswith(FORBIDDEN_PREFIXES)


SIM = sorted((PKG / "sim").glob("*.py"))


def test_the_contract_sees_imports_in_every_form():
    source = (
        "import gcodemag.process\n"
        "from gcodemag import api\n"
        "def f():\n"
        "    from ..split import line_pieces\n"
        "    from ..process_analysis import ChunkAnalyser\n"
        "    from . import planner\n"
        "class C:\n"
        "    def g(self):\n"
        "        import gcodemag.files.inputs as inputs\n")
    found = imports(PKG / "sim" / "example.py", source)
    assert {"gcodemag.process", "gcodemag.api", "gcodemag.split", "gcodemag.process_analysis"} <= found
    assert {"gcodemag.sim.planner", "gcodemag.files.inputs"} <= found
    assert _forbidden("gcodemag.process_emit") and not _forbidden("gcodemag.profiles")


def test_sim_imports_neither_process_nor_split_nor_api():
    assert SIM, "no modules found in gcodemag/sim"
    for path in SIM:
        direct = {m for m in imports(path) if _forbidden(m)}
        assert not direct, f"{path.name} imports {sorted(direct)}"
    reach = closure(SIM)
    bad = {m: who for m, who in reach.items() if _forbidden(m)}
    assert not bad, f"reached through imports: {bad}"
