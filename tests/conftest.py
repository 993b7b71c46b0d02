import fcntl
import hashlib
import os
import pathlib
import pickle
from typing import Any, NamedTuple

import pytest

# One BLAS thread per test process (before anything imports numpy; child processes inherit it).
# OpenBLAS otherwise starts a thread per core for every matrix product, and on a 2-core machine
# those threads spin while they wait: the point-in-polytope oracles cost three times the CPU.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

ROOT = pathlib.Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
CORPUS = ROOT / "tests" / "corpus"


@pytest.fixture
def samples_dir():
    return SAMPLES


_FORKS = [0]  # forks made by this (pytest) process, counted in the parent after each fork
os.register_at_fork(after_in_parent=lambda: _FORKS.__setitem__(0, _FORKS[0] + 1))


class Processed(NamedTuple):
    path: pathlib.Path
    summary: Any      # gcodemag.ProcessSummary
    forks: int        # processes the run forked (0 in one process, 1 with the worker)


@pytest.fixture(scope="session")
def processed(tmp_path_factory):
    """processed(src, pole_map, **options) -> Processed(output path, summary, forks):
    ``gcodemag.process`` of a file, run once per session for each set of arguments.

    Several tests read the same sample processed the same way (the sample checks, the reprocess
    checks); processing is deterministic, so they share one run. Options left at None are the
    defaults, and the default jobs is one process for a file under 2 MB (documented), so those
    calls share a run too. The output is for reading only: a test that changes it copies it first.
    Under pytest-xdist the workers share the runs through one folder (a lock per run).
    """
    import gcodemag
    from gcodemag.api import AUTO_JOBS_MIN_BYTES

    if os.environ.get("PYTEST_XDIST_WORKER"):   # the workers' base folders share a parent
        folder = tmp_path_factory.getbasetemp().parent / "processed"
        folder.mkdir(exist_ok=True)
    else:
        folder = tmp_path_factory.mktemp("processed")
    runs = {}

    def make(key, options) -> Processed:
        name = hashlib.sha1(repr(key).encode()).hexdigest()[:12] + "-" + pathlib.Path(key[0]).stem
        out, made = folder / f"{name}.gcode", folder / f"{name}.pickle"
        with open(folder / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)       # another worker may be making this run
            if made.exists():
                return Processed(out, *pickle.loads(made.read_bytes()))
            before = _FORKS[0]
            summary = gcodemag.process(key[0], key[1], output=str(out), **options)
            run = Processed(out, summary, _FORKS[0] - before)
            made.write_bytes(pickle.dumps(run[1:]))
            return run

    def run(src, pole_map, **options):
        options = {k: v for k, v in options.items() if v is not None}
        if options.get("jobs") == 1 and pathlib.Path(src).stat().st_size < AUTO_JOBS_MIN_BYTES:
            del options["jobs"]
        key = (str(src), None if pole_map is None else str(pole_map), tuple(sorted(options.items())))
        if key not in runs:
            runs[key] = make(key, options)
        return runs[key]

    return run


# -- CPU time per test (opt-in): the machine is shared, so CPU seconds say more than wall seconds --
def pytest_addoption(parser):
    parser.addoption("--cpu-durations", type=int, default=None, metavar="N",
                     help="show the N tests that used most CPU time (this process and the child "
                          "processes it waited for), 0 for all; serial runs only")


_CPU_S: dict[str, float] = {}


def _cpu_now_s() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if item.config.getoption("--cpu-durations") is None:
        yield
        return
    start = _cpu_now_s()
    yield
    _CPU_S[item.nodeid] = _cpu_now_s() - start


def pytest_terminal_summary(terminalreporter, config):
    n = config.getoption("--cpu-durations")
    if n is None or not _CPU_S:
        return
    worst = sorted(_CPU_S.items(), key=lambda kv: -kv[1])
    terminalreporter.write_sep("=", f"CPU seconds per test (setup + call + teardown), total "
                                    f"{sum(_CPU_S.values()):.1f} s")
    for nodeid, cpu_s in worst[:n or None]:
        terminalreporter.write_line(f"{cpu_s:8.2f}s {nodeid}")
