"""Imports run one way (issue "One way to do each thing"), read from the source with ``ast``:

- ``gcode`` and ``polemap`` (the readers and the map model) import nothing of gcodemag but ``errors``;
- ``stream`` reaches neither ``emulate`` nor the CLI, directly or through another module;
- nothing below the CLI imports it.

``sim`` reaching neither ``process``, ``split`` nor ``api`` is in tests/sim/test_import_contract.py,
and "only the CLI prints, exits or uses click" in tests/test_cli_boundary.py.
"""

from __future__ import annotations

import pytest

from tests.importgraph import PKG, closure, imports, module_name, modules


@pytest.mark.parametrize("layer", ["gcode", "polemap"])
def test_readers_and_map_import_only_errors(layer):
    own = f"gcodemag.{layer}"
    for path in modules(layer):
        bad = {m for m in imports(path) if m.startswith("gcodemag")
               and not (m == own or m.startswith(own + ".") or m.startswith("gcodemag.errors"))}
        assert not bad, f"{module_name(path)} imports {sorted(bad)}"


def test_stream_reaches_neither_emulate_nor_the_cli():
    reach = closure(modules("stream"))
    bad = {m: who for m, who in reach.items() if m.startswith(("gcodemag.emulate", "gcodemag.cli"))}
    assert not bad, f"reached through imports: {bad}"


def test_nothing_below_the_cli_imports_it():
    below = [p for p in sorted(PKG.rglob("*.py"))
             if not module_name(p).startswith("gcodemag.cli") and p.name != "_entry.py"]
    for path in below:
        bad = {m for m in imports(path) if m.startswith("gcodemag.cli")}
        assert not bad, f"{module_name(path)} imports {sorted(bad)}"


def test_the_reader_of_imports_sees_every_form():
    source = ("import gcodemag.process\nfrom gcodemag import api\ndef f():\n    from ..frame import part_offset\n"
              "    from . import lexer\nclass C:\n    def g(self):\n"
              "        import gcodemag.files.inputs as inputs\n")
    found = imports(PKG / "gcode" / "example.py", source)
    assert {"gcodemag.process", "gcodemag.api", "gcodemag.frame", "gcodemag.frame.part_offset",
            "gcodemag.gcode.lexer", "gcodemag.files.inputs"} <= found
