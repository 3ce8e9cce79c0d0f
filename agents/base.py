"""The ask/tell contract every learner follows, and its checks."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces


def check_box(action_space) -> spaces.Box:
    """The action space must be a 1-D gymnasium Box with finite bounds."""
    if not isinstance(action_space, spaces.Box):
        raise ValueError(f"action_space must be a gymnasium.spaces.Box, got {type(action_space).__name__}")
    if len(action_space.shape) != 1:
        raise ValueError(f"action_space must be 1-D, got shape {action_space.shape}")
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise ValueError("action_space must have finite bounds")
    return action_space


def real_array(name: str, value) -> np.ndarray:
    """``value`` as a float64 array; ``ValueError`` naming ``name`` unless it holds real numbers
    (the argument order of ``iac_gym.validate.real_array``, which the learners do not import).

    Integers and floats pass; None, dicts, strings, booleans, complex numbers, dates, ragged
    nestings and integers beyond float range (object arrays) are refused.
    """
    try:
        arr = np.asarray(value)
    except Exception as exc:  # ragged nesting, objects whose __array__ fails
        raise ValueError(f"{name} must be an array of real numbers, got {value!r:.200}") from exc
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers, got {type(value).__name__} {value!r:.200}")
    return arr.astype(np.float64)


def _is_real(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def check_real(name: str, value, low: float = -np.inf, high: float = np.inf, low_open: bool = False,
               high_open: bool = False) -> float:
    """``value`` as a float: a finite real number in [low, high] (``low_open`` / ``high_open``: the
    bound excluded); ``ValueError`` naming ``name`` otherwise (strings, None, booleans included)."""
    ok = _is_real(value) and np.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and (value < high if high_open else value <= high)
    if not ok:
        bounds = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ValueError(f"{name} must be a finite number in {bounds}, got {value!r:.100}")
    return float(value)


def check_int(name: str, value, low: int = 0, high: int | None = None) -> int:
    """``value`` as an int in [low, high] (an integral type: 2.5, "2" and True are refused)."""
    if (isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < low
            or (high is not None and value > high)):
        bounds = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be an integer {bounds}, got {value!r:.100}")
    return int(value)


def check_seed(seed) -> int | None:
    """A learner's seed: None or an integer >= 0."""
    return None if seed is None else check_int("seed", seed, 0)


def check_point(name: str, value, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """``value`` as a float64 point of the box [low, high] (one finite entry per parameter)."""
    x = real_array(name, value)
    if x.shape != low.shape or not np.all(np.isfinite(x)) or np.any(x < low) or np.any(x > high):
        raise ValueError(f"{name} must be {low.size} finite numbers inside the action space, got {value!r:.200}")
    return x


class Agent:
    """Base class of the learners: an ask/tell optimiser that never owns the loop.

    ``ask()`` returns the next estimate to try (inside the action space, in its dtype);
    ``tell(action, reward)`` reports the reward the environment gave for it (``-J``);
    ``estimate`` is the current best estimate of the unknown parameters (float64).

    Subclasses implement ``_ask() -> np.ndarray`` (float64, any value: it is clipped to the box)
    and ``_tell(action, reward)`` with the validated float64 action and float reward, and, for a
    batch rule, ``_ask_batch(n)`` (and ``_tell_batch`` if telling row by row is not right); they set
    up their learned state (names ending in ``_``) in ``_setup()``, called on the first ``ask``,
    so that constructors only store their arguments (scikit-learn's convention).

    ``info_keys`` names what a learner sees beyond the rewards: empty for the model-free learners
    (``agents.run`` then hands them nothing of the environment's info), e.g. ``("trajectory",)``
    for a model-based one, which ``run`` gives ``observe({key: info[key]})`` after each step,
    before ``tell``.
    """

    info_keys: tuple[str, ...] = ()

    def __init__(self, action_space, seed: int | None = None):
        self.action_space = action_space
        self.seed = seed

    # -- the public contract ------------------------------------------------------------------
    def ask(self, n: int | None = None) -> np.ndarray:
        """The next action(s) to try, in the action space's dtype, always inside the box.

        ``ask()`` returns one action (d,); ``ask(n)`` a batch (n, d) of distinct actions for n
        trials run together (learners with a batch rule only: GPUCB, RandomSearch, SB3Agent).
        """
        self._ensure_setup()
        if self.pending_:
            raise RuntimeError("ask() called twice without tell(): report the previous action's reward first")
        box = self.action_space
        if n is None:
            actions = np.asarray(self._ask(), dtype=np.float64)[None, :]
        else:
            if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 1:
                raise ValueError(f"ask(n) needs a positive integer n, got {n!r}")
            actions = np.asarray(self._ask_batch(int(n)), dtype=np.float64).reshape(int(n), -1)
        if not np.all(np.isfinite(actions)):
            raise RuntimeError(f"{type(self).__name__} proposed a non-finite action {actions.tolist()}")
        actions = np.clip(actions, box.low, box.high).astype(box.dtype)
        self.pending_.extend(a.copy() for a in actions)
        return actions[0] if n is None else actions

    def tell(self, action, reward) -> None:
        """Report the reward(s) (``-J``) for the action(s) returned by the last ``ask``.

        A batch from ``ask(n)`` is told at once: ``tell(actions (n, d), rewards (n,))``. Any
        action that is not the one asked (of another shape or type, None, ...) and any reward
        that is not a finite real number raise ``ValueError``, leaving the agent as it was.
        """
        self._ensure_setup()
        d = self._low.size
        actions = real_array("action", action)
        if actions.ndim not in (1, 2) or actions.shape[-1] != d:
            raise ValueError(f"action must have shape ({d},) or (n, {d}), got shape {actions.shape}")
        batch = actions.ndim == 2
        actions = actions.reshape(-1, d)
        rewards = real_array("reward", reward)
        if rewards.size != len(actions):
            raise ValueError(f"reward must be {'one number per action' if batch else 'a number'}, "
                             f"got shape {rewards.shape} for {len(actions)} action(s)")
        rewards = rewards.reshape(len(actions))
        if not np.all(np.isfinite(rewards)):
            raise ValueError(f"reward must be finite, got {rewards.tolist() if batch else rewards[0]!r}")
        if len(actions) != len(self.pending_):
            raise ValueError(f"tell() got an action that was not asked: {len(actions)} action(s) for "
                             f"{len(self.pending_)} pending (call ask() first)")
        with np.errstate(over="ignore", invalid="ignore"):  # a huge told action: inf, then unequal
            for a, asked in zip(actions, self.pending_):
                if not np.array_equal(a.astype(asked.dtype), asked):
                    raise ValueError(f"tell() got an action that was not asked: {a.tolist()} (asked {asked.tolist()})")
        asked = [a.astype(np.float64) for a in self.pending_]
        self.pending_ = []
        self.n_told_ += len(asked)
        if batch:
            self._tell_batch(np.array(asked), rewards)
        else:
            self._tell(asked[0], float(rewards[0]))

    @property
    def estimate(self) -> np.ndarray:
        """Current best estimate of the unknown parameters, float64 of the action's shape."""
        self._ensure_setup()
        return np.asarray(self._estimate(), dtype=np.float64)

    def close(self) -> None:
        """Release resources (threads, models); a no-op for most learners."""

    def observe(self, info: dict) -> None:
        """Receive the step's info entries named by ``info_keys`` (model-based learners only)."""
        raise RuntimeError(f"{type(self).__name__} declares no info_keys: it sees rewards only")

    # -- for subclasses -----------------------------------------------------------------------
    def _ensure_setup(self) -> None:
        if not hasattr(self, "pending_"):  # set last: a _setup that raises is retried, not half done
            check_box(self.action_space)
            self.n_told_ = 0
            self.rng_ = np.random.default_rng(check_seed(self.seed))
            self._setup()
            self.pending_: list[np.ndarray] = []

    def _setup(self) -> None:
        pass

    def _ask(self) -> np.ndarray:
        raise NotImplementedError

    def _tell(self, action: np.ndarray, reward: float) -> None:
        raise NotImplementedError

    def _ask_batch(self, n: int) -> np.ndarray:
        raise NotImplementedError(f"{type(self).__name__} proposes one estimate at a time: use ask() without n")

    def _tell_batch(self, actions: np.ndarray, rewards: np.ndarray) -> None:
        for a, r in zip(actions, rewards):
            self._tell(a, float(r))

    def _estimate(self) -> np.ndarray:
        raise NotImplementedError

    @property
    def _low(self) -> np.ndarray:
        return self.action_space.low.astype(np.float64)

    @property
    def _high(self) -> np.ndarray:
        return self.action_space.high.astype(np.float64)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(seed={self.seed!r})"
