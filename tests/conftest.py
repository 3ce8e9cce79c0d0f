import numpy as np
import pytest

import iac_gym  # noqa: F401  (registers the environments)
from iac_gym.envs import TwoLinkISSEnv


@pytest.fixture(scope="session")
def env() -> TwoLinkISSEnv:
    """A default environment, compiled once for the whole session."""
    e = TwoLinkISSEnv()
    e.reset(seed=0)
    return e


def delta_matrix(d) -> np.ndarray:
    return np.array([[d[0], d[1]], [0.0, 0.0]])


# End-to-end test files written before the ``e2e`` marker existed: their tests run the benchmark
# scripts as the command line does (subprocesses, joblib workers). New end-to-end tests mark
# themselves with ``@pytest.mark.e2e``.
E2E_FILES = {"test_benchmarks.py", "test_benchmark_faults.py"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in E2E_FILES:
            item.add_marker(pytest.mark.e2e)
