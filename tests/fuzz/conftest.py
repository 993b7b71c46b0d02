"""Fuzz settings: a modest count in CI, many more by hand (docs/fuzzing.md):

    GCODEMAG_FUZZ_EXAMPLES=5000 python -m pytest tests/fuzz -q -p no:cacheprovider
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "gcodemag-fuzz",
    max_examples=int(os.environ.get("GCODEMAG_FUZZ_EXAMPLES", "40")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                           HealthCheck.function_scoped_fixture, HealthCheck.filter_too_much],
    derandomize=os.environ.get("GCODEMAG_FUZZ_SEED") is None and os.environ.get("CI") == "true",
)
FUZZ = settings.get_profile("gcodemag-fuzz")
