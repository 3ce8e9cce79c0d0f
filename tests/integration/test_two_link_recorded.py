"""TwoLinkISS-v0 stays bitwise what it was: rewards and step counts recorded from commit b8958af.

``tests/data/two_link_v0_recorded.json`` holds, for five configurations (default, noise, other
gains/reference, textbook gravity with another truth, coarser noisy sampling) and six actions each,
the reward as a float hex string and the integrator's step count, from one env per configuration
reset with seed 3 and stepped through the actions in order (the configurations are written in
today's argument names). Any refactoring of the environment, the controller or the kernel must
reproduce them exactly.
"""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import iac_gym  # noqa: F401

ROWS = json.loads((Path(__file__).parents[1] / "data" / "two_link_v0_recorded.json").read_text())
CONFIGS = list(dict.fromkeys(json.dumps(r["config"], sort_keys=True) for r in ROWS))


@pytest.mark.parametrize("config", CONFIGS)
def test_rewards_are_bitwise_the_recorded_ones(config):
    rows = [r for r in ROWS if json.dumps(r["config"], sort_keys=True) == config]
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(config).items()}
    env = gym.make("TwoLinkISS-v0", **kwargs)
    env.reset(seed=3)
    for r in rows:
        _, reward, *_, info = env.step(np.array(r["action"], dtype=np.float32))
        assert (float(reward).hex(), int(info["n_steps"])) == (r["reward"], r["n_steps"]), r
