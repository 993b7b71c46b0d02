"""The two-process pipeline tests: every test ends with no child process left behind."""

from __future__ import annotations

import os
import signal

import pytest

from .support import _children_of, _workers


@pytest.fixture(autouse=True)
def no_stray_processes():
    """Every test ends with no child of this process that it started (running or unreaped)."""
    before = _children_of(os.getpid())
    yield
    left = _children_of(os.getpid()) - before
    for pid in left:  # never leave them behind, even when failing
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
    assert not left, f"child processes left behind: {sorted(left)}"
    assert not _workers()
