"""The measured cost's statistics under measurement noise, against their closed forms.

With ``noise_std = s`` the environment samples the errors x_k = [e(t_k), e'(t_k)] at
``t_k = k / measurement_rate`` (k = 0 .. K, t_K = t_final), adds independent N(0, s^2) noise to
every component, and returns the trapezoid sum ``J_meas = sum_k w_k Y_k`` with
``Y_k = (x_k + n_k)^T W (x_k + n_k)``, ``W = blkdiag(Q1, Q2)``, ``w_0 = w_K = dt / 2`` and
``w_k = dt`` otherwise (so ``sum_k w_k = K dt = t_final`` exactly).

For a Gaussian ``n ~ N(0, s^2 I)`` the quadratic form has the cumulants
``kappa_r(Y) = 2^(r-1) (r-1)! [s^(2r) tr(W^r) + r s^(2r-2) x^T W^r x]`` (for W = w, a scaled
non-central chi-square with one degree of freedom; Mathai and Provost, *Quadratic Forms in
Random Variables*, 1992, ch. 3), and cumulants of independent terms add:

    E[J_meas]   = sum_k w_k x_k^T W x_k + s^2 tr(W) t_final
    Var[J_meas] = sum_k w_k^2 (2 s^4 tr(W^2) + 4 s^2 x_k^T W^2 x_k)
    kappa_4     = sum_k w_k^4 48 (s^8 tr(W^4) + 4 s^6 x_k^T W^4 x_k)

The noiseless samples x_k come from an independent scipy Radau solution of the paper's closed
loop (``iac_gym.paper_model``, dense output), sharing no code with the compiled simulator.
Over M independent trials the sample mean has standard error sqrt(Var / M), and the sample
variance has standard error sqrt(kappa_4 / M + 2 Var^2 / (M - 1)) (exact for i.i.d. samples);
both are tested with a z-score bound of 5 (a false alarm about once in 1.7 million runs for a
normal statistic), so the tolerance follows from M, not from a chosen slack.
"""

import gymnasium as gym
import numpy as np
import pytest

import iac_gym  # noqa: F401
from iac_gym.paper_model import radau_cost, state_to_z

NOISE_STD = 0.01  # rad, rad/s
RATE = 500.0  # Hz (not the default 1000, so that the rate must reach the vector env): 1000 intervals
N_TRIALS = 2000  # M, independent noise seeds
Z_BOUND = 5.0
ZERO, EYE = np.zeros((2, 2)), 100.0 * np.eye(2)


@pytest.fixture(scope="module")
def noiseless_samples():
    """x_k = [e1, e2, e1', e2'] at t_k = k / RATE from a Radau solution at theta_hat = 0, (K + 1, 4)."""
    _, sol = radau_cost((0.0, 0.0), rtol=1e-10, atol=1e-12, dense=True)
    t = np.arange(int(round(2.0 * RATE)) + 1) / RATE
    x = sol.sol(t)
    z = state_to_z(x[0:2].T, x[2:4].T, t)  # [e1, e1', e2, e2']
    return t, z[:, [0, 2, 1, 3]]


def closed_form(t, x, W, s):
    """(mean, variance, fourth cumulant) of the trapezoid sum of the noisy samples' x^T W x."""
    dt = np.diff(t)
    w = np.zeros(t.size)
    w[:-1] += dt / 2
    w[1:] += dt / 2  # trapezoid weights: half at both ends
    assert w.sum() == pytest.approx(t[-1], rel=1e-14)
    W2, W4 = W @ W, np.linalg.matrix_power(W, 4)
    quad = lambda A: np.einsum("ki,ij,kj->k", x, A, x)  # noqa: E731
    mean = w @ quad(W) + s**2 * np.trace(W) * w.sum()
    var = (w**2) @ (2 * s**4 * np.trace(W2) + 4 * s**2 * quad(W2))
    kappa4 = (w**4) @ (48 * (s**8 * np.trace(W4) + 4 * s**6 * quad(W4)))
    return mean, var, kappa4


@pytest.mark.slow
@pytest.mark.parametrize("Q1, Q2", [(EYE, ZERO), (ZERO, EYE),
                                    ([[60.0, 20.0], [20.0, 30.0]], [[2.0, -1.0], [-1.0, 5.0]])],
                         ids=["angles-only", "velocities-only", "both"])
def test_measured_cost_mean_and_variance_match_the_closed_form(noiseless_samples, Q1, Q2):
    t, x = noiseless_samples
    W = np.zeros((4, 4))
    W[:2, :2], W[2:, 2:] = Q1, Q2
    mean, var, kappa4 = closed_form(t, x, W, NOISE_STD)
    cost_weight = np.zeros((4, 4))  # z = [e1, e1', e2, e2']
    cost_weight[0::2, 0::2], cost_weight[1::2, 1::2] = Q1, Q2
    vec = gym.make_vec("TwoLinkISS-v0", num_envs=N_TRIALS, cost_weight=cost_weight, noise_std=NOISE_STD,
                       measurement_rate=RATE)
    vec.reset(seed=2024)
    info = vec.step(np.zeros((N_TRIALS, 2), dtype=np.float32))[4]["final_info"]
    J = info["J"]
    assert not info["diverged"].any() and np.unique(J).size == N_TRIALS  # independent noise per env
    # The noise term is not negligible: it is many standard errors of the mean.
    noise_term = NOISE_STD**2 * np.trace(W) * t[-1]
    assert noise_term > 50 * np.sqrt(var / N_TRIALS)
    z_mean = (J.mean() - mean) / np.sqrt(var / N_TRIALS)
    assert abs(z_mean) < Z_BOUND, (J.mean(), mean, z_mean)
    se_var = np.sqrt(kappa4 / N_TRIALS + 2 * var**2 / (N_TRIALS - 1))
    z_var = (J.var(ddof=1) - var) / se_var
    assert abs(z_var) < Z_BOUND, (J.var(ddof=1), var, z_var)
