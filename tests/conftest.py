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
