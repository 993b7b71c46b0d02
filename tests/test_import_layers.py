"""Import costs a user can see: the package root and the stream protocol load no numpy.

The layering contracts of ``sim`` are in ``tests/sim/test_import_contract.py``.
"""

import subprocess
import sys

import pytest


@pytest.mark.parametrize("module", ["gcodemag", "gcodemag.stream.protocol", "gcodemag.gcode.lexer",
                                    "gcodemag.errors", "gcodemag._entry"])
def test_module_imports_without_numpy(module):
    code = f"import sys, {module}; print('numpy' in sys.modules, 'gcodemag.process' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"], (module, out.stdout, out.stderr)


def test_lazy_names_resolve_to_the_api():
    import gcodemag
    from gcodemag.api import process
    from gcodemag.process import Processor  # the submodule of the same name
    assert gcodemag.process is process and callable(gcodemag.process)
    assert Processor.__module__ == "gcodemag.process"
    for name in gcodemag.__all__:
        assert getattr(gcodemag, name) is not None, name
    with pytest.raises(AttributeError):
        gcodemag.no_such_name
