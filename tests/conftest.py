from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

import iac_gym  # noqa: F401  (registers the environments)
from iac_gym.envs import TwoLinkISSEnv

# Hypothesis. The default profile, "ci" (`make test`, `make test-fast`, .ci/run, a bare pytest), draws
# the same examples on every run and machine (derandomized: seeded from each test's own code; no
# example database; no deadline and no too-slow health check, which depend on the machine's
# load), so a randomised draw never blocks a landing. `make fuzz` (--hypothesis-profile=fuzz)
# draws fresh random examples, --fuzz-factor times as many per test (default 10): found failures
# are kept there as @example rows of the test.
settings.register_profile("ci", derandomize=True, database=None, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("fuzz", derandomize=False, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("ci")  # pytest's --hypothesis-profile, read after this file, can choose another
FUZZ_FACTOR = 10


def pytest_addoption(parser):
    parser.addoption("--fuzz-factor", type=int, default=FUZZ_FACTOR,
                     help="with --hypothesis-profile=fuzz: examples per property test, times its own count")


@pytest.fixture(scope="session")
def env() -> TwoLinkISSEnv:
    """A default environment, compiled once for the whole session."""
    e = TwoLinkISSEnv()
    e.reset(seed=0)
    return e


def delta_matrix(d) -> np.ndarray:
    return np.array([[d[0], d[1]], [0.0, 0.0]])


def pytest_collection_modifyitems(config, items):
    """Every test under tests/e2e/ is an end-to-end run (``-m "not e2e"`` skips them); under the
    fuzz profile each property test draws ``--fuzz-factor`` times its examples."""
    e2e = Path(__file__).parent / "e2e"
    fuzz = settings.get_current_profile_name() == "fuzz"
    scaled = set()
    for item in items:
        if item.path.is_relative_to(e2e):
            item.add_marker(pytest.mark.e2e)
        test = getattr(item, "obj", None)
        if fuzz and getattr(test, "is_hypothesis_test", False) and id(test) not in scaled:
            scaled.add(id(test))  # parametrized items share the function: scale it once
            own = test._hypothesis_internal_use_settings  # what @settings gave it (Hypothesis's own attribute)
            test._hypothesis_internal_use_settings = settings(own, max_examples=own.max_examples
                                                              * config.getoption("--fuzz-factor"))
