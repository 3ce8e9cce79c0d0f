from pathlib import Path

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


def pytest_collection_modifyitems(config, items):
    """Every test under tests/e2e/ is an end-to-end run (``-m "not e2e"`` skips them)."""
    e2e = Path(__file__).parent / "e2e"
    for item in items:
        if item.path.is_relative_to(e2e):
            item.add_marker(pytest.mark.e2e)
