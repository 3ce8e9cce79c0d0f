"""Multi-parametric extremum seeking (the paper's eq. esa)."""

from __future__ import annotations

import itertools

import numpy as np

from .base import Agent, check_point, check_real

PHASES = ("aligned", "literal")


def check_frequencies(omega: np.ndarray, sample_period: float, tol: float = 1e-9) -> None:
    """The paper's conditions on the dither frequencies (Lemma case1), for the sampled dithers too.

    omega_i > 0 distinct, omega_i + omega_j != omega_k for all i, j, k (i = j included), and the
    same for the sampled frequencies omega_i * sample_period folded into [0, pi] (aliases of each
    other would make two dithers indistinguishable to the demodulation).
    """
    if np.any(omega <= 0) or not np.all(np.isfinite(omega)):
        raise ValueError(f"dither frequencies omega must be positive and finite, got {omega.tolist()}")
    folded = np.abs(np.angle(np.exp(1j * omega * sample_period)))  # sampled frequency in [0, pi]
    for name, w in (("omega", omega), ("omega * sample_period (mod 2 pi, folded)", folded)):
        for i, j in itertools.combinations(range(w.size), 2):
            if abs(w[i] - w[j]) < tol:
                raise ValueError(f"dither frequencies must be distinct: {name} {i} and {j} are both {w[i]:.6g}")
        for i, j, k in itertools.product(range(w.size), repeat=3):
            s = w[i] + w[j]
            if name.startswith("omega *"):
                s = abs(np.angle(np.exp(1j * s)))
            if abs(s - w[k]) < tol:
                raise ValueError(f"dither frequencies must satisfy omega_i + omega_j != omega_k: "
                                 f"{name} {i} + {j} = {k} ({w[i]:.6g} + {w[j]:.6g} = {w[k]:.6g})")
    if np.any(folded < tol) or np.any(np.abs(folded - np.pi) < tol):
        raise ValueError("a dither frequency is sampled at a multiple of pi / sample_period: its sampled "
                         "dither does not oscillate usefully "
                         f"(omega * sample_period = {(omega * sample_period).tolist()})")


PAPER_OMEGA = (7.0, 5.0)
"""The paper's dither frequencies for d = 2, rad/s."""
MAX_PHASE_STEP = 1e6
"""The largest phase a dither advances per iteration, ``omega_i * sample_period`` (rad). The
phase after k iterations, ``k omega_i t_f``, is a float: at 1e6 rad per iteration its spacing
stays below 1e-3 rad for 10^7 iterations, while far beyond it the dither is no sinusoid (and
past 1.8e308 the phase overflows and the dither is NaN: ``sample_period=1.3e307``)."""


def choose_frequencies(d: int, sample_period: float, margin: float = 0.05,
                       candidates=None) -> np.ndarray:
    """d dither frequencies (rad/s) meeting the paper's conditions with a safety ``margin``.

    Greedy: the paper's (7, 5) first, then 1, 1.05, ..., 19.95 rad/s (or ``candidates``, in order),
    keeping each frequency with which the set still passes ``check_frequencies(omega,
    sample_period, tol=margin)``: distinct, no omega_i + omega_j within ``margin`` of an omega_k,
    for the continuous and for the sampled (folded) frequencies, none sampled near 0 or pi.

    Raises:
        ValueError: fewer than d such frequencies among the candidates (pass ``omega`` to MES).
    """
    pool = ([*PAPER_OMEGA, *np.round(np.arange(1.0, 20.0, 0.05), 2)] if candidates is None
            else [float(c) for c in candidates])
    chosen: list[float] = []
    for w in dict.fromkeys(pool):
        if len(chosen) == d:
            break
        try:
            check_frequencies(np.array([*chosen, w]), sample_period, tol=margin)
        except ValueError:
            continue
        chosen.append(w)
    if len(chosen) < d:
        raise ValueError(f"found only {len(chosen)} of {d} dither frequencies satisfying the paper's conditions "
                         f"(margin {margin} rad/s, sample period {sample_period} s) among {len(pool)} candidates; "
                         "pass omega=... explicitly")
    return np.array(chosen)


class MES(Agent):
    """Discrete multi-parametric extremum seeking of eq. (esa), one iteration per trial.

    ``x(k+1) = P(x(k) + gain * a t_f sin(omega t_f k + pi/2) J(k))``, and the trial ``k`` is run at
    ``theta_hat(k) = x(k) + a sin(omega t_f k - pi/2)`` (clipped to the box by ``ask``), starting
    from ``x(0) = theta_hat(0) = x0``.

    ``P`` is the projection onto the action box, the anti-windup of the integrator ``x``: the
    update is then projected gradient descent on the demodulated gradient estimate, and one
    huge cost (a divergence penalty of 1e6, say) moves ``x`` at most to a bound, from where
    the next iterations descend again, instead of winding it up far outside the admissible
    estimates, which the dither cannot bring back. Inside the box ``P`` is the identity and the
    law is the paper's. Near a bound the dithered probe is clipped, so the applied dither is
    not the nominal sinusoid there (a bias of the gradient estimate within ``a`` of a bound).

    Args:
        action_space: Box of the estimates (any dimension d, the paper's m^2).
        seed: unused (MES is deterministic), kept for the common interface.
        a: dither amplitudes, shape (d,), in action units. Default None: (0.1, 0.05) (the
            paper's) for d = 2, else 0.1 times each half-width of the box.
        omega: dither frequencies, rad/s, shape (d,), checked against the paper's conditions
            (``check_frequencies``). Default None: (7, 5) (the paper's) for d = 2, else
            ``choose_frequencies(d, sample_period)``.
        sample_period: t_f, s: the time between iterations (one trial). Default 2.0. With
            ``omega``, ``omega_i * sample_period`` may not exceed ``MAX_PHASE_STEP``.
        x0: initial estimate x(0) = theta_hat(0), inside the box. Default the box's centre
            (zeros, the paper's, on a box symmetric about 0).
        phase: ``"aligned"`` (default) demodulates each cost with the dither phase its trial
            was run with, as the continuous law (eq. mes) does. ``"literal"`` reads eq. (esa)
            literally: theta_hat(k+1) carries the phase-k dither while x(k+1) demodulates
            J(theta_hat(k)), one iteration late; the averaged update then scales with
            cos(omega_i t_f), so with the paper's omega_2 t_f = 10 (cos = -0.84) theta_hat_2 climbs.
        gain: extra factor on the update (the paper has none: 1.0).
        washout: None (default, the paper) or h in (0, 1]: high-pass J with the filter
            eta(k) = eta(k-1) + h (J(k) - eta(k-1)) and demodulate J(k) - eta(k-1).
        dither_decay: the amplitude at iteration k is a * dither_decay ** k (default 1: constant).

    Attributes (after the first ask): ``x_`` the un-dithered estimate (the ``estimate``),
    ``k_`` the iteration index.
    """

    def __init__(self, action_space, seed: int | None = None, a=None, omega=None,
                 sample_period: float = 2.0, x0=None, phase: str = "aligned", gain: float = 1.0,
                 washout: float | None = None, dither_decay: float = 1.0):
        super().__init__(action_space, seed)
        self.a, self.omega, self.sample_period, self.x0 = a, omega, sample_period, x0
        self.phase, self.gain, self.washout, self.dither_decay = phase, gain, washout, dither_decay

    def _setup(self) -> None:
        d = self.action_space.shape[0]
        check_real("sample_period", self.sample_period, 0.0, low_open=True)
        if self.a is None:
            a = np.array([0.1, 0.05]) if d == 2 else 0.05 * (self._high - self._low)
        else:
            a = np.asarray(self.a, dtype=np.float64)
        if self.omega is None:
            omega = np.array(PAPER_OMEGA) if d == 2 else choose_frequencies(d, self.sample_period)
        else:
            omega = np.asarray(self.omega, dtype=np.float64)
        for name, v in (("a", a), ("omega", omega)):
            if v.shape != (d,):
                raise ValueError(f"{name} must have one entry per parameter ({d}), got {v.tolist()}")
        if np.any(a <= 0) or not np.all(np.isfinite(a)):
            raise ValueError(f"dither amplitudes a must be positive and finite, got {a.tolist()}")
        check_frequencies(omega, self.sample_period)
        if not np.all(omega * self.sample_period <= MAX_PHASE_STEP):
            raise ValueError(f"sample_period times the dither frequencies omega must be at most {MAX_PHASE_STEP:g} "
                             f"rad per iteration (the dither's phase), got sample_period={self.sample_period!r} s "
                             f"with omega={omega.tolist()} rad/s")
        if self.phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}, got {self.phase!r}")
        check_real("gain", self.gain, 0.0, low_open=True)
        if self.washout is not None:
            check_real("washout", self.washout, 0.0, 1.0, low_open=True)
        check_real("dither_decay", self.dither_decay, 0.0, 1.0, low_open=True)
        self.a_, self.omega_ = a, omega
        x0 = 0.5 * (self._low + self._high) if self.x0 is None else self.x0
        self.x_ = check_point("x0", x0, self._low, self._high).copy()
        self.k_ = 0
        self.eta_ = None
        self.next_ = self.x_.copy()  # theta_hat(0) = x(0)

    def _ask(self) -> np.ndarray:
        return self.next_

    def _tell(self, action: np.ndarray, reward: float) -> None:
        J = -reward
        k, tf = self.k_, self.sample_period
        signal = J
        if self.washout is not None:
            if self.eta_ is None:
                self.eta_ = J
            signal = J - self.eta_
            self.eta_ = (1.0 - self.washout) * self.eta_ + self.washout * J  # a mean: finite for any costs
        amp = self.a_ * self.dither_decay ** k
        with np.errstate(over="ignore", invalid="ignore"):  # a huge cost: the step overflows to inf, projected
            step = self.gain * amp * tf * np.sin(self.omega_ * tf * k + np.pi / 2) * signal  # to a bound
        step[np.isnan(step)] = 0.0  # a zero signal times a gain that overflowed (inf * 0): no step
        self.x_ = np.clip(self.x_ + step, self._low, self._high)
        dither_phase = k + 1 if self.phase == "aligned" else k
        amp_next = self.a_ * self.dither_decay ** (k + 1)
        self.next_ = self.x_ + amp_next * np.sin(self.omega_ * tf * dither_phase - np.pi / 2)
        self.k_ = k + 1

    def _estimate(self) -> np.ndarray:
        return self.x_
