"""Reading the trials' results from a vector environment's step infos, whatever its autoreset mode.

Every episode of ``TwoLinkISS-v0`` is one trial, so where a step's per-trial info lands depends
on how the vector env resets:

- the native vector env (``gym.make_vec("TwoLinkISS-v0", num_envs=N)``) and ``SyncVectorEnv`` /
  ``AsyncVectorEnv`` with ``autoreset_mode=SAME_STEP``: in ``infos["final_info"]["J"]``, with the
  mask ``infos["final_info"]["_J"]``;
- ``SyncVectorEnv`` / ``AsyncVectorEnv`` in their default ``NEXT_STEP`` mode (what
  ``vectorization_mode="sync"`` or ``"async"`` gives): flat, ``infos["J"]`` with ``infos["_J"]``;
  and every other step only resets the finished envs, runs no trial and returns reward 0 and
  empty infos.

``trial_costs`` reads both layouts.
"""

from __future__ import annotations

import numpy as np

from ..validate import check_integer


def _layer(infos: dict, key: str) -> dict | None:
    """The dict that holds ``key`` and its mask ``_key``: ``final_info`` (SAME_STEP) or ``infos`` itself."""
    final = infos.get("final_info")
    if isinstance(final, dict) and key in final:
        return final
    if key in infos:
        return infos
    return None


def trial_costs(infos: dict, num_envs: int | None = None, key: str = "J") -> np.ndarray:
    """The cost J of the trial each sub-env ran in this step, from a vector env's ``step`` infos.

    Args:
        infos: the fifth value returned by ``VectorEnv.step``: the native vector env's or a
            ``SyncVectorEnv``/``AsyncVectorEnv``'s (SAME_STEP ``final_info`` layout or the
            NEXT_STEP flat layout), wrapped or not.
        num_envs: the number of sub-envs, N. Needed only for a step that ran no trial (a
            NEXT_STEP reset step, whose infos are empty); otherwise read from the mask and checked.
        key: the per-trial info to read; another numeric one such as ``"max_abs_e"`` (N, 2) or
            ``"J_noiseless"`` works too.

    Returns:
        float64 array of shape (N,) (or (N, ...) for a vector-valued key): the trials' J, NaN for
        a sub-env that ran no trial in this step.

    Raises:
        ValueError: ``infos`` is not a step's info dict, ``num_envs`` is not a positive integer
            or disagrees with the infos, or a step with no trial comes without ``num_envs``.
    """
    if not isinstance(infos, dict):
        raise ValueError(f"infos must be the dict returned by a vector env's step, got {type(infos).__name__}")
    if not isinstance(key, str):
        raise ValueError(f"key must be a str, got {key!r}")
    n = None if num_envs is None else check_integer("num_envs", num_envs, 1, None, integral_floats=False)
    layer = _layer(infos, key)
    if layer is None:
        if n is None:
            raise ValueError(f"these infos hold no {key!r} (a step that ran no trial): pass num_envs")
        return np.full(n, np.nan)
    mask = np.asarray(layer.get("_" + key, True), dtype=bool)
    try:
        values = np.array(layer[key], dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"infos[{key!r}] is not numeric: {exc}") from None
    if values.ndim == 0 or (mask.ndim and mask.shape != values.shape[:1]):
        raise ValueError(f"infos[{key!r}] has shape {values.shape}, its mask {mask.shape}: not one entry per env")
    if n is not None and values.shape[0] != n:
        raise ValueError(f"num_envs is {n} but infos[{key!r}] has {values.shape[0]} entries")
    values[~np.broadcast_to(mask, values.shape[:1])] = np.nan
    return values
