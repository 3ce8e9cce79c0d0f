"""How fast is one closed-loop trial? TwoLinkISS-v0 against scipy's LSODA on plain Python; the suite.

Times ``env.step`` (one ISS-controlled trial of the paper's arm, default settings) and, in the
same run, the same trial integrated by ``scipy.integrate.solve_ivp(method="LSODA", rtol=1e-6)``
on the plain-numpy right-hand side of ``iac_gym.paper_model`` (what a user would write instead).
Both costs are compared with a Radau solution at rtol 1e-10, atol 1e-12.

Section ``overhead``: what ``env.step`` adds to the compiled trial (env.step against the kernel's
entry point called with that trial's arguments built once, alternated in rounds).

Section ``cvode``: the peer a control user would pick today instead of LSODA, SUNDIALS CVODE
(``scikit-sundae``: BDF, Newton with the dense linear solver) on the same closed loop, its
right-hand side and a finite-difference Jacobian compiled by numba (``cvode_rhs``, ``cvode_jac``:
written here from ``iac_gym.paper_model.closed_loop``, sharing no code with the package's
kernel). At equal accuracy on J: per estimate, the loosest rtol of ``--cvode-rtols`` (atol =
rtol / 100) at which CVODE's |J - J_Radau| is no larger than the env's, at that rtol and at
every tighter one of the sweep; then env.step and CVODE trials timed alternately.

Then, for every registered id: d, J at theta = 0, ms per trial (env.step) and the vector env's
trials/s at N = 256, in the same run.

Section ``robots``: per robot id (a URDF's kinematic tree, ``iac_gym.systems.rigid_body``), ms per
trial, the system evaluations a trial makes (counted by a wrapper that increments a counter) and
so the trial's time per evaluation, and one evaluation of the system's ``affine_terms`` (CRBA,
RNEA, H's LU and inverse) timed alone: in a compiled loop through the kernel's function pointer,
and called from Python, beside Pinocchio's ``crba`` + ``nonLinearEffects`` and ``aba`` called
from Python on the same URDF (Pinocchio's C++ is faster than its Python binding shows: most of a
call from Python is the binding's overhead).

    python benchmarks/sim_speed.py            # about a minute
    python benchmarks/sim_speed.py --noise-std 0.01 --batch-sizes 1 256   # the noisy cost's price

The printed report (Markdown) also goes to ``--out``/report.txt and to the run's results page,
``--out``/index.md (``--page DIR`` copies it there). With ``--noise-std`` the environment
computes its cost from noisy measurements (the timings include that) and ``env err`` compares
its exact ``info["J_noiseless"]`` with Radau.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np
import scipy.integrate
from common import (
    CommonArgs,
    ResultsPage,
    arg,
    env_settings,
    make_env,
    make_vec,
    markdown_row,
    markdown_table,
    median_seconds,
    page_field,
    parse_args,
    vector_text,
)

import iac_gym  # noqa: F401
from iac_gym.paper_model import PAPER, closed_loop, lyapunov_P, radau_cost, uncertainty_matrix

SECTIONS = ("single", "overhead", "cvode", "batched", "suite", "adapting", "robots")


@dataclasses.dataclass
class Args(CommonArgs):
    out: str = arg("results/sim_speed", "output folder for report.txt (results/ is git-ignored)")
    env_repeats: int = arg(200, "timed env.step calls per estimate", low=1)
    lsoda_repeats: int = arg(5, "timed LSODA trials per estimate", low=1)
    lsoda_rtol: float = arg(1e-6, "LSODA relative tolerance (the baseline)", positive=True)
    lsoda_tight_rtol: float = arg(1e-8, "a tighter LSODA rtol (atol = rtol / 100), closer to the env's accuracy",
                                  positive=True)
    estimates: list = arg(["0,0", "1,-1", "0.25,0.65", "0.3,0.6"],
                          "estimates (theta_hat_1,theta_hat_2) to time, each as 'a,b' in the box [-1, 1]^2",
                          parse=vector_text(2, -1.0, 1.0))
    batch_sizes: list = arg([1, 16, 256, 4096], "vector-env sizes N for the batched section", low=1)
    batch_repeats: int = arg(5, "timed vector steps per N", low=1)
    suite_repeats: int = arg(100, "timed env.step calls per id (suite)", low=1)
    suite_batch: int = arg(256, "vector-env size N for the suite's trials/s", low=1)
    adapt_repeats: int = arg(100, "timed env.step calls per estimate and mode in the adapting-trial section", low=1)
    cvode_rtols: list = arg([float(f"{10.0 ** (-k / 2):.1g}") for k in range(8, 21)],
                            "CVODE rtols swept for equal accuracy (atol = rtol / 100), loosest first", positive=True)
    cvode_err_floor: float = arg(1e-12, "CVODE's error target is max(env err, this): at the true estimate J is "
                                 "~1e-19 and both errors are rounding", low=0)
    cvode_repeats: int = arg(100, "timed alternated (env.step, CVODE trial) pairs per estimate", low=1)
    cvode_jacobian: str = arg("numba-fd", "CVODE's Jacobian: numba-fd (cvode_jac) or sundials-dq (CVODE's own "
                              "difference quotients, one rhs call per column)", choices=("numba-fd", "sundials-dq"))
    overhead_rounds: int = arg(30, "alternated rounds (100 calls each) of env.step and the bare kernel call", low=1)
    robot_repeats: int = arg(50, "timed env.step calls per robot id (robots)", low=1)
    robot_chunks: int = arg(300, "timed chunks of 100 evaluations of the system's terms per robot and way of calling",
                            low=1)
    sections: list = arg(list(SECTIONS), f"sections to run: {', '.join(SECTIONS)}", choices=SECTIONS)
    clock: str = arg("cpu", "the clock of one-trial timings: cpu (this thread's CPU time, which a busy machine "
                     "inflates less than wall time) or wall; batches are timed on the wall clock (they run on "
                     "every core)", choices=("cpu", "wall"))
    page: str = page_field()


CLOCKS = {"cpu": time.thread_time, "wall": time.perf_counter}


def lsoda_cost(theta_hat, rtol: float, atol: float = 1e-6) -> float:
    """J by LSODA on the plain-numpy closed loop (solve_ivp's default atol is 1e-6)."""
    f = closed_loop(theta_hat)
    sol = scipy.integrate.solve_ivp(f, (0.0, 2.0), np.zeros(5), method="LSODA", rtol=rtol, atol=atol)
    return float(sol.y[4, -1])


def estimate(text: str) -> np.ndarray:
    """An estimate of ``--estimates``, 'a,b', as (d,) floats."""
    return np.array([float(v) for v in text.split(",")])


def against_radau(env, text: str):
    """For the estimate ``text``: (theta (d,), J by Radau, the error of a J against it (relative;
    absolute where J_Radau < 1e-9), the env's exact J there, from one step)."""
    d = estimate(text)
    J_ref = radau_cost(d)
    scale = J_ref if abs(J_ref) >= 1e-9 else 1.0
    info = env.step(d)[4]
    return d, J_ref, (lambda J: abs(J - J_ref) / scale), info.get("J_noiseless", info["J"])


def main(args: Args, argv: list[str] | None = None) -> None:
    out = Path(args.out)
    robots_only = set(args.sections) <= {"robots", "suite"} and "robots" in args.sections
    page = ResultsPage("Speed of the robots' trials" if robots_only else "Speed and accuracy of a trial", __file__,
                       argv)
    with page.report(out / "report.txt"):
        print(f"One-trial times: {'CPU time of the timing thread' if args.clock == 'cpu' else 'wall time'}; "
              "batches: wall time.\n")
        headlines = [{"single": single, "overhead": overhead, "cvode": cvode, "batched": batched, "suite": suite,
                      "adapting": adapting, "robots": robots}[name](args) for name in args.sections]
    page.verdict("\n".join(f"- {line}" for line in headlines))
    page.write(out, args.page)


def single(args: Args) -> str:
    """One trial's time and accuracy, the env against LSODA, per estimate; returns the headline."""
    env = make_env(args)
    env.reset(seed=0)
    t0 = time.perf_counter()
    env.step(np.zeros(2, dtype=np.float32))
    print(f"## One trial against scipy\n\nnoise_std = {args.noise_std}; the first step (compiles the kernel, or "
          f"loads it from the on-disk cache): {time.perf_counter() - t0:.2f} s. err: |J - J_Radau| / J_Radau "
          f"(absolute where J_Radau < 1e-9); tight: LSODA at rtol={args.lsoda_tight_rtol:g}, "
          f"atol={args.lsoda_tight_rtol / 100:g}.\n")
    print(markdown_table(["estimate", "J (Radau)", "env [ms]", "env err", "LSODA [ms]", "speed-up", "LSODA err",
                          "tight [ms]", "speed-up", "tight err"]))
    rows = []
    for text in args.estimates:
        d, J_ref, err, J_env = against_radau(env, text)
        t_env = median_seconds(lambda: env.step(d), args.env_repeats, CLOCKS[args.clock])
        tight = (args.lsoda_tight_rtol, args.lsoda_tight_rtol / 100)
        J_ls, J_lt = lsoda_cost(d, args.lsoda_rtol), lsoda_cost(d, *tight)
        t_ls = median_seconds(lambda: lsoda_cost(d, args.lsoda_rtol), args.lsoda_repeats, CLOCKS[args.clock])
        t_lt = median_seconds(lambda: lsoda_cost(d, *tight), args.lsoda_repeats, CLOCKS[args.clock])
        rows.append((t_env, t_ls, t_lt))
        print(markdown_row([text, f"{J_ref:.3e}", f"{t_env * 1e3:.3f}", f"{err(J_env):.1e}", f"{t_ls * 1e3:.1f}",
                            f"{t_ls / t_env:.0f}x", f"{err(J_ls):.1e}", f"{t_lt * 1e3:.1f}", f"{t_lt / t_env:.0f}x",
                            f"{err(J_lt):.1e}"]))
    t_env, t_ls, t_lt = np.median(np.array(rows), axis=0)
    print(f"\nMedian over estimates: env {t_env * 1e3:.3f} ms per trial; LSODA rtol={args.lsoda_rtol:g}: "
          f"{t_ls * 1e3:.1f} ms ({t_ls / t_env:.0f}x); LSODA rtol={args.lsoda_tight_rtol:g}: "
          f"{t_lt * 1e3:.1f} ms ({t_lt / t_env:.0f}x)")
    return (f"One trial takes {t_env * 1e3:.3f} ms (median over estimates), scipy's LSODA {t_ls / t_env:.0f}x "
            f"as long at rtol={args.lsoda_rtol:g} and {t_lt / t_env:.0f}x at rtol={args.lsoda_tight_rtol:g}.")


def overhead(args: Args) -> str:
    """What ``env.step`` adds to the compiled trial: env.step against the kernel's entry point
    called with the same trial's bundles built once, alternated in rounds, per estimate."""
    clock = CLOCKS[args.clock]
    from iac_gym.engine import layout
    from iac_gym.engine.kernel import entry

    env = make_env(args).unwrapped
    env.reset(seed=0)
    trials, spec = env.core.trials, env.iss_spec
    print(f"\n## env.step overhead over the bare kernel call\n\n{args.overhead_rounds} alternated rounds of 100 "
          "calls each.\n")
    print(markdown_table(["estimate", "kernel [ms]", "env.step [ms]", "overhead (median of per-round ratios - 1)"]))
    ratios = []
    for text in args.estimates:
        theta = estimate(text)
        env.step(theta)  # compiles or loads
        true_E, E_hat = spec.E(env.true_theta), spec.E(theta)
        n = trials.system.n_states
        options = trials.options(spec.noise_std, spec.measurement_rate)
        problem = layout.Problem(model=trials.model(true_E), E_hat=E_hat[None], y0=np.zeros((1, n + 1)),
                                 seed=np.zeros(1, dtype=np.int64))
        out = layout.Output(J=np.empty(1), J_measured=np.empty(1), status=np.empty(1, dtype=np.int64),
                            steps=np.empty(1, dtype=np.int64), saturated=np.empty(1), max_abs_z=np.zeros((1, n)),
                            final=np.empty((1, n + 1)), nrec=np.empty(1, dtype=np.int64))
        kernel_args = (problem, None, None, options, out, trials._records(n + 1, False), 0, 1)
        calls = {"kernel": lambda: entry.run(trials._terms, *kernel_args), "step": lambda: env.step(theta)}
        times = {k: [] for k in calls}
        for round_ in range(args.overhead_rounds):
            for name, call in (calls.items() if round_ % 2 else reversed(calls.items())):  # order alternates
                t0 = clock()
                for _ in range(100):
                    call()
                times[name].append((clock() - t0) / 100)
        ratio = float(np.median(np.array(times["step"]) / np.array(times["kernel"])))
        ratios.append(ratio)
        print(f"| {text} | {np.median(times['kernel']) * 1e3:.3f} | {np.median(times['step']) * 1e3:.3f} | "
              f"{(ratio - 1) * 100:.1f} % |")
    print(f"\nMedian over estimates: env.step overhead {(np.median(ratios) - 1) * 100:.1f} % of the kernel's time")
    return f"`env.step` adds {(np.median(ratios) - 1) * 100:.1f} % to the bare kernel call (median over estimates)."


# The CVODE peer. The closed loop's constants packed in one float vector p, indices below. scikit-sundae
# calls back 3-argument Python functions (``rhsfn(t, y, yp)``; its 4-argument userdata form needs a
# truthy object, so a tuple (p,), and numba unboxes a tuple some 1.5 us slower per call than an array):
# CvodePeer hands it lambdas closing over p.
_E, _EH, _P, _KP, _KD, _Q1, _Q2, _QF, _TF, _PHYS = 0, 4, 8, 24, 26, 28, 32, 36, 37, 38
_PHYS_KEYS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g")


def cvode_params(theta_hat, true_theta=(0.3, 0.6), Kp=(10.0, 10.0), Kd=(5.0, 5.0), qf=1.5, tf=2.0) -> np.ndarray:
    """The closed loop's constants as ``cvode_rhs`` reads them: E, E_hat, P, Kp, Kd, Q1, Q2, qf, tf, the arm's.

    TwoLinkISS-v0's defaults (``closed_loop``'s): Q1 = Q2 = 100 I, the paper's arm and gravity.
    """
    p = np.zeros(_PHYS + len(_PHYS_KEYS))
    p[_E:_EH] = uncertainty_matrix(true_theta).ravel()
    p[_EH:_P] = uncertainty_matrix(theta_hat).ravel()
    p[_P:_KP] = lyapunov_P(Kp, Kd).ravel()
    p[_KP:_KD], p[_KD:_Q1] = Kp, Kd
    p[_Q1:_Q2] = p[_Q2:_QF] = (100 * np.eye(2)).ravel()
    p[_QF], p[_TF] = qf, tf
    p[_PHYS:] = [PAPER[k] for k in _PHYS_KEYS]
    return p


@numba.njit(cache=False)
def _field(t, y, p, out):
    """out = f(t, y) of the closed loop, the same equations as ``paper_model.closed_loop`` (gravity "paper")."""
    m1, m2, l1, l2, lc1, lc2 = p[_PHYS], p[_PHYS + 1], p[_PHYS + 2], p[_PHYS + 3], p[_PHYS + 4], p[_PHYS + 5]
    I1, I2, g = p[_PHYS + 6], p[_PHYS + 7], p[_PHYS + 8]
    qf, tf = p[_QF], p[_TF]
    q0, q1, qd0, qd1 = y[0], y[1], y[2], y[3]
    s = t / tf  # the quintic reference, the same for both joints
    qr = qf * (10 * s**3 - 15 * s**4 + 6 * s**5)
    qrd = qf * (30 * s**2 - 60 * s**3 + 30 * s**4) / tf
    qrdd = qf * (60 * s - 180 * s**2 + 120 * s**3) / tf**2
    c1 = np.cos(q1)
    H11 = m1 * lc1**2 + I1 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c1) + I2
    H12 = m2 * l1 * lc2 * c1 + m2 * lc2**2 + I2
    H22 = m2 * lc2**2 + I2
    h = m2 * l1 * lc2 * np.sin(q1)
    Cqd0 = -h * qd1 * qd0 + (-h * qd0 - h * qd1) * qd1
    Cqd1 = h * qd0 * qd0
    G0 = m1 * lc1 * g * np.cos(q0) + m2 * g * (l2 * np.cos(q0 + q1) + l1 * np.cos(q0))
    G1 = m2 * lc2 * g * np.cos(q0 + q1)
    e0, e1, ed0, ed1 = q0 - qr, q1 - qr, qd0 - qrd, qd1 - qrd
    z0, z1, z2, z3 = e0, ed0, e1, ed1
    a0 = qrdd - p[_KD] * ed0 - p[_KP] * e0  # nominal: C qd + G + H (q_ref'' - Kd e' - Kp e)
    a1 = qrdd - p[_KD + 1] * ed1 - p[_KP + 1] * e1
    tn0 = Cqd0 + G0 + H11 * a0 + H12 * a1
    tn1 = Cqd1 + G1 + H12 * a0 + H22 * a1
    GG = G0 * G0 + G1 * G1  # robust: -H (Bt^T P z ||G||^2 - E_hat G)
    w0 = (p[_P + 4] * z0 + p[_P + 5] * z1 + p[_P + 6] * z2 + p[_P + 7] * z3) * GG
    w1 = (p[_P + 12] * z0 + p[_P + 13] * z1 + p[_P + 14] * z2 + p[_P + 15] * z3) * GG
    v0 = w0 - (p[_EH] * G0 + p[_EH + 1] * G1)
    v1 = w1 - (p[_EH + 2] * G0 + p[_EH + 3] * G1)
    tau0 = tn0 - (H11 * v0 + H12 * v1)
    tau1 = tn1 - (H12 * v0 + H22 * v1)
    r0, r1 = tau0 - Cqd0 - G0, tau1 - Cqd1 - G1  # plant: H^-1 (tau - C qd - G) - E G
    det = H11 * H22 - H12 * H12
    out[0], out[1] = qd0, qd1
    out[2] = (H22 * r0 - H12 * r1) / det - (p[_E] * G0 + p[_E + 1] * G1)
    out[3] = (H11 * r1 - H12 * r0) / det - (p[_E + 2] * G0 + p[_E + 3] * G1)
    out[4] = (p[_Q1] * e0 * e0 + (p[_Q1 + 1] + p[_Q1 + 2]) * e0 * e1 + p[_Q1 + 3] * e1 * e1
              + p[_Q2] * ed0 * ed0 + (p[_Q2 + 1] + p[_Q2 + 2]) * ed0 * ed1 + p[_Q2 + 3] * ed1 * ed1)


@numba.njit(cache=False)
def cvode_rhs(t, y, yp, p):
    """yp = f(t, y) of the closed loop with constants p (``cvode_params``)."""
    _field(t, y, p, yp)


@numba.njit(cache=False)
def cvode_jac(t, y, yp, JJ, p):
    """JJ = df/dy at (t, y) by forward differences, given yp = f(t, y) (one _field call per column)."""
    n = y.shape[0]
    x = y.copy()
    f = np.empty(n)
    for j in range(n):
        dx = 1.4901161193847656e-08 * max(abs(y[j]), 1.0)  # sqrt(eps) * scale
        x[j] = y[j] + dx
        _field(t, x, p, f)
        for i in range(n):
            JJ[i, j] = (f[i] - yp[i]) / dx
        x[j] = y[j]


class CvodePeer:
    """One CVODE solver (BDF, Newton, dense) at one tolerance, reused for every trial (CVodeReInit)."""

    def __init__(self, rtol: float, atol: float, jacobian: str = "numba-fd", t_final: float = 2.0):
        import sksundae

        if jacobian not in ("numba-fd", "sundials-dq"):
            raise ValueError(f"jacobian must be numba-fd or sundials-dq, got {jacobian!r}")
        self.p = cvode_params((0.0, 0.0), tf=t_final)
        self.t_final = t_final
        self.y0 = np.zeros(5)
        p = self.p  # updated in place per trial
        rhs = lambda t, y, yp: cvode_rhs(t, y, yp, p)  # noqa: E731
        jac = lambda t, y, yp, JJ: cvode_jac(t, y, yp, JJ, p)  # noqa: E731
        self.solver = sksundae.cvode.CVODE(rhs, method="BDF", linsolver="dense", rtol=rtol, atol=atol,
                                           jacfn=jac if jacobian == "numba-fd" else None, max_num_steps=100_000)
        self.last = None

    def cost(self, theta_hat) -> float:
        """J of one trial at the estimate ``theta_hat`` (E's first row)."""
        self.p[_EH:_P] = uncertainty_matrix(theta_hat).ravel()
        self.solver.init_step(0.0, self.y0)
        self.last = res = self.solver.step(self.t_final, tstop=self.t_final)
        if not res.success or res.t != self.t_final:
            raise RuntimeError(f"CVODE failed at t = {res.t}: {res.message}")
        return float(res.y[4])


def cvode(args: Args) -> str:
    """CVODE (scikit-sundae) on the same closed loop at the env's accuracy on J, timed alternately with env.step."""
    clock = CLOCKS[args.clock]
    try:
        import sksundae  # noqa: F401
    except ImportError:
        print("\n## CVODE\n\nscikit-sundae is not installed (pip install scikit-sundae, or the bench extra); skipped")
        return "CVODE: not measured (scikit-sundae is not installed)."
    from importlib.metadata import version

    env = make_env(args)
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))  # compiles or loads the kernel
    rtols = sorted((float(r) for r in args.cvode_rtols), reverse=True)
    peers = {r: CvodePeer(r, r / 100, args.cvode_jacobian) for r in rtols}
    peers[rtols[0]].cost((0.0, 0.0))  # compiles the numba rhs and Jacobian
    print(f"\n## CVODE at equal accuracy\n\nSUNDIALS CVODE (scikit-sundae {version('scikit-sundae')}; "
          f"BDF, Newton, dense linear solver; rhs compiled by numba, Jacobian: {args.cvode_jacobian}) "
          "on the same closed loop, at equal accuracy on J")
    print(f"rtol: the loosest of {', '.join(f'{r:g}' for r in rtols)} (atol = rtol / 100) at which CVODE's err <= "
          f"target = max(env err, {args.cvode_err_floor:g}), there and at every tighter rtol; err: |J - J_Radau| / "
          f"J_Radau (absolute where J_Radau < 1e-9); ms: medians of {args.cvode_repeats} alternated (env.step, CVODE "
          "trial) pairs; rhs: CVODE's rhs calls (Jacobian evaluations).\n")
    print(markdown_table(["estimate", "J (Radau)", "env err", "target", "CVODE rtol", "CVODE err", "rhs (jac)",
                          "env [ms]", "CVODE [ms]", "CVODE / env"]))
    ratios, missed = [], []
    for text in args.estimates:
        d, J_ref, err, J_env = against_radau(env, text)
        e_env = err(J_env)
        target = max(e_env, args.cvode_err_floor)
        errs = {r: err(peers[r].cost(d)) for r in rtols}
        ok = [r for i, r in enumerate(rtols) if all(errs[s] <= target for s in rtols[i:])]
        rtol = ok[0] if ok else rtols[-1]
        peer = peers[rtol]
        peer.cost(d)
        calls = f"{peer.last.nfev} ({peer.last.njev})"
        t_env, t_cv = [], []
        for _ in range(args.cvode_repeats):
            t0 = clock()
            env.step(d)
            t1 = clock()
            peer.cost(d)
            t2 = clock()
            t_env.append(t1 - t0)
            t_cv.append(t2 - t1)
        te, tc = np.median(t_env), np.median(t_cv)
        ratios.append(tc / te)
        if not ok:
            missed.append(text)
        print(markdown_row([text, f"{J_ref:.3e}", f"{e_env:.1e}", f"{target:.1e}", f"{rtol:.0e}", f"{errs[rtol]:.1e}",
                            calls, f"{te * 1e3:.3f}", f"{tc * 1e3:.2f}",
                            f"{tc / te:.1f}x" + ("" if ok else " (target missed)")]))
    print(f"\nMedian over estimates: CVODE / env = {np.median(ratios):.1f}x (range {min(ratios):.1f}x-"
          f"{max(ratios):.1f}x) at equal accuracy on J" + (f"; target missed at {', '.join(missed)}: CVODE at the "
                                                           "tightest rtol of the sweep" if missed else ""))
    return (f"SUNDIALS CVODE (numba right-hand side) takes {np.median(ratios):.1f}x the env's time at equal accuracy "
            f"on J (median over estimates, range {min(ratios):.1f}x-{max(ratios):.1f}x)"
            + (f"; its target was missed at {', '.join(missed)}." if missed else "."))


def suite(args: Args) -> str:
    """Per registered id: d, J(theta = 0), ms per trial, and vector trials/s at N = suite_batch; returns
    the headline."""
    clock = CLOCKS[args.clock]
    N = int(args.suite_batch)
    print(f"\n## Every registered id\n\nEach with its defaults; ms per trial: median env.step over "
          f"{args.suite_repeats} uniform random estimates; vector: one make_vec step of N = {N} such estimates "
          f"(median of {args.batch_repeats}).\n")
    print(markdown_table(["id", "system", "d", "J(theta = 0)", "ms per trial", f"vector N={N} [trials/s]"]))
    rng = np.random.default_rng(0)
    per_trial = {}
    for env_id in iac_gym.ENV_IDS:
        env = gym.make(env_id, **env_settings(args))
        env.reset(seed=0)
        spec = env.unwrapped.iss_spec
        d = spec.n_parameters
        J0 = env.unwrapped.simulate(np.zeros(d))["J"]  # also compiles (or loads) the kernel
        space = env.action_space
        actions = rng.uniform(space.low, space.high, (max(N, args.suite_repeats), d)).astype(np.float32)
        times = []
        for a in actions[: args.suite_repeats]:
            t0 = clock()
            env.step(a)
            times.append(clock() - t0)
        vec = gym.make_vec(env_id, num_envs=N, **env_settings(args))
        vec.reset(seed=0)
        vec.step(actions[:N])
        t_vec = median_seconds(lambda: vec.step(actions[:N]), args.batch_repeats)
        print(markdown_row([f"`{env_id}`", spec.system_name, d, f"{J0:.4g}", f"{np.median(times) * 1e3:.3f}",
                            f"{N / t_vec:.0f}"]))
        per_trial[env_id] = np.median(times) * 1e3
    fast, slow = min(per_trial, key=per_trial.get), max(per_trial, key=per_trial.get)
    return (f"Over the registered ids a trial takes {per_trial[fast]:.3f} ms (`{fast}`) to {per_trial[slow]:.3f} ms "
            f"(`{slow}`).")


def batched(args: Args) -> str:
    """Trials per second of gym.make_vec steps against N sequential single-env steps, same actions;
    returns the headline."""
    import tracemalloc

    print("\n## Batched trials\n\nOne `gym.make_vec('TwoLinkISS-v0', num_envs=N)` step against N env.step calls "
          "(uniform random estimates in the box, the same for both).\n")
    print(markdown_table(["N", "vector [trials/s]", "sequential [trials/s]", "speed-up", "peak memory of a step"]))
    env = make_env(args)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    speed_ups = {}
    for N in (int(n) for n in args.batch_sizes):
        vec = make_vec(args, N)
        vec.reset(seed=0)
        actions = rng.uniform(-1, 1, (N, 2)).astype(np.float32)
        vec.step(actions)  # compile
        t_vec = median_seconds(lambda: vec.step(actions), args.batch_repeats)
        n_seq = min(N, 256)  # sequential time per trial from up to 256 trials
        t_seq = median_seconds(lambda: [env.step(a) for a in actions[:n_seq]], max(1, args.batch_repeats // 2)) / n_seq
        tracemalloc.start()
        vec.step(actions)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        print(markdown_row([N, f"{N / t_vec:.0f}", f"{1 / t_seq:.0f}", f"{t_seq * N / t_vec:.2f}x",
                            f"{peak / 1024:.0f} KiB ({peak / N:.0f} B/trial)"]))
        speed_ups[N] = t_seq * N / t_vec
    return ("A `make_vec` step of N trials against N single steps: "
            + ", ".join(f"{s:.2f}x as fast at N = {N}" for N, s in speed_ups.items()) + ".")


def adapting(args: Args) -> str:
    """An adapting trial (X-swapping identifier, extra states of the trial) against a plain one.

    Per id and law: the median of ``env.step`` over the same estimates for the plain env and for
    the env with ``adaptation=XSwapping(law)``, timed alternately (one plain, one adapting) so
    that the machine's drift hits both alike; the ratio is adapting / plain.
    """
    clock = CLOCKS[args.clock]
    from iac_gym.adaptation import XSwapping

    print(f"\n## Adapting trials\n\nenv.step with adaptation=XSwapping(law) against the plain env.step, median of "
          f"{args.adapt_repeats} alternated steps at uniform random estimates.\n")
    print(markdown_table(["id", "law", "plain [ms]", "adapting [ms]", "ratio", "steps plain / adapting"]))
    rng = np.random.default_rng(0)
    ratios = {}
    for env_id in ("TwoLinkISS-v0", "TwoLinkISSFull-v0"):
        plain = gym.make(env_id)
        plain.reset(seed=0)
        d = plain.action_space.shape[0]
        actions = rng.uniform(-1, 1, (args.adapt_repeats, d)).astype(np.float32)
        for law in ("filters", "gradient", "least_squares"):
            env = gym.make(env_id, adaptation=XSwapping(law=law))
            env.reset(seed=0)
            env.step(actions[0])  # compiles (or loads) the adapting kernel
            t_plain, t_adapt, s_plain, s_adapt = [], [], [], []
            for a in actions:
                env.reset(seed=0)  # every adapting trial from Gamma(0) (least squares), untimed
                t0 = clock()
                s_plain.append(plain.step(a)[4]["n_steps"])
                t1 = clock()
                s_adapt.append(env.step(a)[4]["n_steps"])
                t2 = clock()
                t_plain.append(t1 - t0)
                t_adapt.append(t2 - t1)
            tp, ta = np.median(t_plain), np.median(t_adapt)
            print(markdown_row([f"`{env_id}`", law, f"{tp * 1e3:.3f}", f"{ta * 1e3:.3f}", f"{ta / tp:.2f}x",
                                f"{np.median(s_plain):.0f} / {np.median(s_adapt):.0f}"]))
            ratios[env_id, law] = ta / tp
    low, high = min(ratios, key=ratios.get), max(ratios, key=ratios.get)
    return (f"An adapting trial takes {ratios[low]:.2f}x ({low[1]}, `{low[0]}`) to {ratios[high]:.2f}x ({high[1]}, "
            f"`{high[0]}`) a plain one.")


ROBOT_IDS = ("PandaISS-v0", "PandaISSFull-v0", "UR5ISS-v0")


@numba.njit
def _terms_loop(terms, xi, params, b, A, Q, calls):
    """``calls`` evaluations of ``terms`` through the function pointer (xi[0] moves: no hoisting)."""
    acc = 0.0
    for k in range(calls):
        xi[0] = 1e-9 * k
        terms(xi, 0.0, params, b, A, Q)
        acc += b[0]
    return acc


def _counting_system(system):
    """``system`` with an affine_terms that counts its calls in one extra entry of params."""
    from iac_gym.systems._tree_dynamics import rigid_body_affine_terms
    from iac_gym.systems.rigid_body import RigidBodySystem

    def counting_terms(xi, t, p, b, A, Q):
        rigid_body_affine_terms(xi, t, p[:-1], b, A, Q)
        try:  # the dry run of a new system passes read-only params: nothing to count there
            p[p.shape[0] - 1] += 1.0
        except Exception:  # noqa: BLE001
            pass

    class Counting(RigidBodySystem):
        affine_terms = counting_terms

    counting = Counting(system.tree, system.regressor)
    counting.params = np.append(system.params, 0.0)
    return counting


CHUNK = 100
"""Evaluations per timed chunk: each way of calling is timed in the same chunks (the median over
chunks, per call), so that a loaded machine's interruptions hit them alike."""


def per_call(chunk, chunks: int, clock=time.perf_counter) -> float:
    """Median over ``chunks`` calls of ``chunk()`` (``CHUNK`` evaluations) of the time per evaluation by
    ``clock``, s."""
    return median_seconds(chunk, chunks, clock) / CHUNK


def robots(args: Args) -> str:
    """Per robot id: ms per trial, evaluations per trial, and one evaluation of the system's terms
    three ways (compiled through the function pointer, from Python, Pinocchio from Python)."""
    from iac_gym.contract import TERMS
    from iac_gym.systems.base import system_terms
    from iac_gym.systems.rigid_body import robot_files

    clock = CLOCKS[args.clock]

    try:
        import pinocchio as pin
    except ImportError:
        pin = None
    print(f"\n## Robots from their URDFs\n\nms per trial: median env.step over {args.robot_repeats} uniform random "
          "estimates; evaluations: the system's affine_terms calls per trial (median), and the trial's time divided "
          f"by them; one evaluation alone at one random state, per call, the median over {args.robot_chunks} "
          f"chunks of {CHUNK} calls: compiled "
          "(a numba loop through the kernel's function pointer) and from Python (the compiled function called with "
          "arrays), and Pinocchio " + (f"{pin.__version__}" if pin else "(not installed)") + " from Python on the "
          "same URDF.\n")
    print(markdown_table(["id", "n", "d", "ms per trial", "steps", "evaluations", "us per evaluation in a trial",
                          "affine_terms compiled [us]", "affine_terms from Python [us]",
                          "Pinocchio crba + nle from Python [us]", "Pinocchio aba from Python [us]"]))
    rng = np.random.default_rng(0)
    loop = _terms_loop.compile(numba.float64(TERMS, numba.float64[::1], numba.float64[::1], numba.float64[::1],
                                             numba.float64[:, ::1], numba.float64[::1], numba.int64))
    rows = {}
    for env_id in ROBOT_IDS:
        env = gym.make(env_id)
        env.reset(seed=0)
        spec = env.unwrapped.iss_spec
        system, d, n = spec.system, spec.n_parameters, spec.system.n_outputs
        actions = rng.uniform(-1, 1, (args.robot_repeats, d)).astype(np.float32)
        env.step(actions[0])
        times, steps = [], []
        for a in actions:
            t0 = clock()
            steps.append(env.step(a)[4]["n_steps"])
            times.append(clock() - t0)
        counting = spec.replace(system=_counting_system(system)).simulator()
        calls = []
        for a in actions[:10]:
            before = counting.system.params[-1]
            counting.run(spec.E(spec.true_theta), spec.E(a))
            calls.append(counting.system.params[-1] - before)
        q = rng.uniform(np.maximum(system.lower, -np.pi), np.minimum(system.upper, np.pi))
        qd = rng.uniform(-1, 1, n)
        xi = np.empty(2 * n)
        xi[0::2], xi[1::2] = q, qd
        b, A, Q, params = np.empty(n), np.empty((n, n)), np.empty(system.n_regressors), np.array(system.params)
        terms = system_terms(type(system).affine_terms)
        loop(terms, xi, params, b, A, Q, 10)
        chunks = args.robot_chunks
        t_loop = per_call(lambda: loop(terms, xi, params, b, A, Q, CHUNK), chunks, clock)
        t_py = per_call(lambda: [terms(xi, 0.0, params, b, A, Q) for _ in range(CHUNK)], chunks, clock)
        t_crba = t_aba = float("nan")
        if pin is not None:
            model = pin.buildModelFromUrdf(str(robot_files(system.tree.name)["urdf"]))
            if system.tree.locked:
                model = pin.buildReducedModel(model, [model.getJointId(j) for j in system.tree.locked],
                                              pin.neutral(model))
            data = model.createData()
            tau = rng.uniform(-1, 1, n)
            t_crba = per_call(lambda: [(pin.crba(model, data, q), pin.nonLinearEffects(model, data, q, qd))
                                       for _ in range(CHUNK)], chunks, clock)
            t_aba = per_call(lambda: [pin.aba(model, data, q, qd, tau) for _ in range(CHUNK)], chunks, clock)
        ms = np.median(times) * 1e3
        per_eval = np.median(times) / np.median(calls)
        print(markdown_row([f"`{env_id}`", n, d, f"{ms:.2f}", f"{np.median(steps):.0f}", f"{np.median(calls):.0f}",
                            f"{per_eval * 1e6:.2f}", f"{t_loop * 1e6:.2f}", f"{t_py * 1e6:.2f}",
                            f"{t_crba * 1e6:.2f}", f"{t_aba * 1e6:.2f}"]))
        rows[env_id] = (ms, t_loop * 1e6, t_crba * 1e6)
    ms, t_loop, t_crba = rows["PandaISS-v0"]
    pinocchio = f", Pinocchio's crba + nle from Python {t_crba:.2f} us" if pin is not None else ""
    return (f"A trial of the 7-joint Panda (`PandaISS-v0`) takes {ms:.2f} ms; one evaluation of its dynamics "
            f"{t_loop:.2f} us compiled{pinocchio}.")


if __name__ == "__main__":
    main(parse_args(Args, __doc__.splitlines()[0]))
