import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
SAMPLES = ROOT / "samples"
CORPUS = ROOT / "tests" / "corpus"


@pytest.fixture
def samples_dir():
    return SAMPLES


@pytest.fixture(scope="session")
def processed(tmp_path_factory):
    """processed(src, pole_map, **options) -> (output path, summary): ``gcodemag.process`` of a
    file, run once per session for each set of arguments.

    Several tests read the same sample processed the same way (the sample checks, the reprocess
    checks); processing is deterministic, so they share one run. Options left at None are the
    defaults, and the default jobs is one process for a file under 2 MB (documented), so those
    calls share a run too. The output is for reading only: a test that changes it copies it first.
    """
    import gcodemag
    from gcodemag.api import AUTO_JOBS_MIN_BYTES

    folder = tmp_path_factory.mktemp("processed")
    runs = {}

    def run(src, pole_map, **options):
        options = {k: v for k, v in options.items() if v is not None}
        if options.get("jobs") == 1 and pathlib.Path(src).stat().st_size < AUTO_JOBS_MIN_BYTES:
            del options["jobs"]
        key = (str(src), None if pole_map is None else str(pole_map), tuple(sorted(options.items())))
        if key not in runs:
            out = folder / f"{len(runs)}-{pathlib.Path(src).stem}.gcode"
            summary = gcodemag.process(str(src), key[1], output=str(out), **options)
            runs[key] = (out, summary)
        return runs[key]

    return run
