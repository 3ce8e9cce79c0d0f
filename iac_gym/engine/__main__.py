"""``python -m iac_gym.engine``: compile the trial engine and the package's systems into the cache.

The first trial of an installation compiles the kernel (about half a minute of CPU on a small machine);
this runs that compilation up front, with one plain trial, one batch, one adapting trial and
one batched adapting trial of every registered id, so that the first ``env.step`` of a session
costs only loading. Prints what it did and how long it took; a second run only loads.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np


def main() -> None:
    import iac_gym
    from iac_gym.adaptation import XSwapping
    from iac_gym.engine.cache import active_folder

    start = time.perf_counter()
    print(f"compiled-kernel cache: {active_folder()}", flush=True)
    for env_id in iac_gym.ENV_IDS:
        t0 = time.perf_counter()
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        d = env.action_space.shape[0]
        vec = gym.make_vec(env_id, num_envs=2)
        vec.reset(seed=0)
        vec.step(np.zeros((2, d), dtype=np.float32))
        print(f"{env_id}: {time.perf_counter() - t0:.1f} s", flush=True)
    t0 = time.perf_counter()
    adapting = gym.make("TwoLinkISS-v0", adaptation=XSwapping())
    adapting.reset(seed=0)
    adapting.step(np.zeros(2, dtype=np.float32))
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=2, adaptation=XSwapping())
    vec.reset(seed=0)
    vec.step(np.zeros((2, 2), dtype=np.float32))
    print(f"adapting trials: {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"ready in {time.perf_counter() - start:.1f} s", flush=True)


if __name__ == "__main__":
    main()
