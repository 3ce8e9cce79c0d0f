"""Learners behind one ask/tell interface, and the loop that drives them.

```python
import gymnasium as gym, iac_gym, agents
env = gym.make("TwoLinkISS-v0")
learner = agents.make("best", env.action_space, seed=0)
history = agents.run(learner, env, n_trials=15, seed=0)
history.estimates[-1]      # -> close to (0.3, 0.6)
```

The package imports nothing from ``iac_gym``: any Gymnasium environment with a Box action space
works.
"""

from .base import Agent
from .gpucb import GPUCB
from .mes import MES
from .model_based import BatchLeastSquares, OnlineIdentifier
from .quadgp import QuadGP
from .random_search import RandomSearch
from .registry import BEST, make, names, register
from .run import History, run
from .safeopt import SafeOpt
from .sb3 import SB3Agent

__all__ = ["Agent", "BEST", "BatchLeastSquares", "GPUCB", "History", "MES", "OnlineIdentifier", "QuadGP",
           "RandomSearch", "SB3Agent", "SafeOpt", "make", "names", "register", "run"]
