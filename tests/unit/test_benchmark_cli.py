"""Every benchmark script's command line: a value that cannot work is refused before any work, in
argparse's format (the usage line, ``error: argument --name: ...``, exit status 2), and the values
that can work parse to themselves.

The refusals are written here per script and option, independently of the declarations in the
scripts (so removing a constraint there fails a test), and every option of every script is either
listed with the values it refuses or declared free (any text); a new option must be added to one
of the two.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import iac_gym

ROOT = Path(__file__).resolve().parents[2]
BENCH = ROOT / "benchmarks"
sys.path.insert(0, str(BENCH))

import common  # noqa: E402

SCRIPTS = sorted(p.stem for p in BENCH.glob("*.py") if "parse_args(Args" in p.read_text())
BASE_ARGV = {"build_speed": ["--other", str(ROOT)]}  # its one required option


def module(script: str):
    return importlib.import_module(script)


def options(script: str) -> dict[str, dataclasses.Field]:
    return {common.option(f.name): f for f in dataclasses.fields(module(script).Args)}


def valued(script: str) -> set[str]:
    """The options that take a value (not the --x / --no-x switches)."""
    return {o for o, f in options(script).items() if not isinstance(f.default, bool)}


def parse(script: str, argv: list[str]):
    """``(args, None)`` or ``(None, (exit status, stderr))``."""
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            return common.parse_args(module(script).Args, "", BASE_ARGV.get(script, []) + argv), None
        except SystemExit as exc:
            return None, (exc.code, err.getvalue())


# ---- values that cannot work -------------------------------------------------------------------

NOT_AN_INT = st.sampled_from(["1.5", "x", "", "1e3", "nan", "0x10"])
NOT_A_NUMBER = st.sampled_from(["nan", "inf", "-inf", "x", "", "1,2"])


def one(strategy):
    """A refused value given as ``--option=value`` (so a value starting with '-' stays a value)."""
    return strategy.map(lambda v: [v])


def count(low: int):
    """An integer option refusing everything below ``low`` (and non-integers)."""
    return one(st.integers(-10**9, low - 1).map(str) | NOT_AN_INT)


NONNEGATIVE = one(st.floats(max_value=-1e-300).map(repr) | NOT_A_NUMBER)
POSITIVE = one(st.floats(max_value=0.0).map(repr) | NOT_A_NUMBER)


def name_not_in(names) -> st.SearchStrategy:
    return one(st.text(min_size=1, max_size=12).filter(lambda t: t not in names and not t.startswith("-"))
               | st.sampled_from([n.upper() for n in names if n.upper() not in names]))


BOX_VALUES = st.floats(-1.0, 1.0).map(repr)
BAD_ESTIMATE = one(st.one_of(
    st.lists(BOX_VALUES, min_size=1, max_size=5).filter(lambda v: len(v) != 2).map(",".join),  # wrong length
    st.tuples(BOX_VALUES, st.floats(1.0, exclude_min=True).map(repr) | st.sampled_from(["nan", "inf"]))
    .flatmap(lambda pair: st.permutations(pair)).map(",".join),  # a coordinate outside the box
    st.sampled_from(["a,b", "", "0.5", "0.5;0.5", "0.5,", ",0.5", "0.5 0.5"])))
JSON_VALUES = st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=4),
                           lambda inner: st.lists(inner, max_size=3), max_leaves=4)
BAD_ENV_KWARGS = one(st.one_of(
    st.text(max_size=12).filter(lambda t: not _is_json(t)),  # not JSON
    JSON_VALUES.map(json.dumps),  # JSON, not an object
    st.text(min_size=1, max_size=8).map(lambda k: json.dumps({f"bogus_{k}": 1})),  # no such argument
    st.sampled_from([{"noise_std": -1}, {"gains": [[1]]}, {"max_steps": 0}, {"rtol": "x"}, {"true_theta": [9, 9, 9]}])
    .map(json.dumps)))  # an argument the environment refuses
NOT_A_CHECKOUT = one(st.sampled_from(["", "/nonexistent/iac-gym", "/tmp", str(BENCH), str(ROOT / "iac_gym")]))


def _is_json(text: str) -> bool:
    try:
        json.loads(text)
    except ValueError:
        return False
    return True


def with_valid(option: str, good: list[str], bad):
    """A list option with a fixed number of items: one refused item among valid ones."""
    return bad.flatmap(lambda v: st.sampled_from([[option, *good[:-1], v[0]], [option, v[0], *good[1:]]]))


ENV = name_not_in(iac_gym.ENV_IDS)
AGENTS = ["a2c", "best", "gpucb", "mes", "ppo", "quadgp", "random", "sac", "td3", "gp_minimize", "bayes_opt", "optuna",
          "botorch"]
COMMON = {"--noise-std": NONNEGATIVE}
BACKENDS = ["loky", "threading", "dask", "ray"]
ADDRESS = st.text(min_size=1, max_size=20).filter(lambda t: "\x00" not in t)
QUEUE = {"--n-jobs": count(1), "--backend": name_not_in(BACKENDS),
         "--scheduler": one(ADDRESS)}  # an address, refused with the default local back-end (loky)
INVALID = {
    "build_speed": {"--other": NOT_A_CHECKOUT, "--rounds": count(1)},
    "compile_time": {"--repeats": count(1), "--source": NOT_A_CHECKOUT},
    "system_configs": {"--repeats": count(1), "--samples": count(0), "--corners": count(0), "--step": POSITIVE},
    "compare_agents": {**COMMON, **QUEUE, "--env": ENV, "--agents": name_not_in(AGENTS), "--seeds": count(0),
                       "--budget": count(1), "--env-kwargs": BAD_ENV_KWARGS},
    "demo": {**COMMON, "--estimates": BAD_ESTIMATE, "--seed": count(0)},
    "learner_suite": {**QUEUE, "--seeds": count(0),
                      "--learners": name_not_in(["best", "gpucb", "mes", "gp_minimize", "bayes_opt", "optuna",
                                                 "botorch"] + [
                          f"best-no-{rule}" for rule in ("hyperprior", "locate", "region-max", "mirror", "centre",
                                                         "trust-radius")]),
                      "--configs": name_not_in(["default", "truth-edge", "noise-0.01", "three-link-d9"] + [
                          "truth-corner", "truth-corner-2", "truth-interior", "stiff-gains", "soft-gains-weights",
                          "weights-velocity", "noise-0.05", "noise-0.01-corner", "full-E-d4", "truth-edge-2",
                          "actuator", "actuator-noise-0.01", "three-link-d3", "three-link-d3-noise-0.01",
                          "three-link-d3-noise-0.05", "full-E-d4-noise-0.01", "full-E-d4-noise-0.05", "edge-soft",
                          "edge-stiff", "corner-velocity", "corner-soft", "edge-velocity-stiff",
                          "noise-0.01-edge-stiff", "noise-0.05-corner-velocity", "actuator-edge", "actuator-corner",
                          "three-link-d3-edge", "full-E-d4-edge", "panda-d7", "ur5-d6", "panda-d49",
                          "panda-d49-10d"])},
    "learner_overhead": {**COMMON, "--seeds": count(0), "--learners": name_not_in(["best", "optuna"]),
                         "--runs": one(st.sampled_from(
        ["2", "2:", ":5", "a:5", "0:10", "2:1", "2:-5", "2:5:7", "2.5:10", "x"]))
        | st.just(["--runs", "2:10", "2:20"])},
    "model_based_vs_model_free": {
        **COMMON, **QUEUE, "--trials": count(1), "--seeds": count(0), "--viscous": NONNEGATIVE,
        "--coulomb": NONNEGATIVE,
        "--payload": NONNEGATIVE | one(st.just("1.7e308")),  # the arm's lc2 overflows
        "--gradient-gain": POSITIVE, "--ls-gain": POSITIVE,
        "--methods": name_not_in(["xswap-gradient", "xswap-ls", "batch-ls", "mes", "gpucb", "best"]),
        "--floor-points": count(2)},
    "realism": {
        **COMMON, **QUEUE, "--rates": POSITIVE | one(st.floats(1e-300, 0.2).map(repr))  # no hold interval in 2 s
        | one(st.floats(5.1e6, 1e300).map(repr)),  # more than 1e7
        "--n-estimates": count(1), "--loop-noise": NONNEGATIVE,
        "--input-limit": with_valid("--input-limit", ["1000", "300"], POSITIVE) | st.just(["--input-limit", "5"]),
        "--seeds": count(0), "--change-at": count(1), "--trials": count(2), "--window": count(1),
        "--episode-trials": count(1), "--timesteps": count(1), "--curve-points": count(1), "--eval-truths": count(1)},
    "reproduce_paper": {**COMMON, "--mes-iterations": count(1), "--gpucb-iterations": count(1), "--seed": count(0)},
    "safe_learning": {**QUEUE, "--envs": ENV, "--seeds": count(0), "--limit-factors": POSITIVE, "--noise": NONNEGATIVE,
                      "--trials-per-parameter": count(2)},
    "sample_efficiency": {**COMMON, **QUEUE, "--env": ENV, "--seeds": count(0), "--budgets": count(1),
                          "--learners": name_not_in(AGENTS), "--gpucb-observations": count(0)},
    "sim_speed": {
        **COMMON, **{o: count(1) for o in ("--env-repeats", "--lsoda-repeats", "--batch-sizes", "--batch-repeats",
                                           "--suite-repeats", "--suite-batch", "--adapt-repeats", "--cvode-repeats",
                                           "--overhead-rounds", "--robot-repeats", "--robot-chunks")},
        "--lsoda-rtol": POSITIVE, "--lsoda-tight-rtol": POSITIVE, "--estimates": BAD_ESTIMATE,
        "--cvode-rtols": POSITIVE, "--cvode-err-floor": NONNEGATIVE,
        "--cvode-jacobian": name_not_in(["numba-fd", "sundials-dq"]), "--clock": name_not_in(["cpu", "wall"]),
        "--sections": name_not_in(["single", "overhead", "cvode", "batched", "suite", "adapting", "robots"])},
}
FREE = {"--out", "--page"}  # any text (a folder)
CASES = [(s, o) for s in sorted(INVALID) for o in sorted(INVALID[s])]


def test_every_script_and_every_option_has_its_refusals_listed():
    assert SCRIPTS == sorted(INVALID), "a script with a command line is missing from INVALID"
    for script in SCRIPTS:
        assert valued(script) - FREE == set(INVALID[script]), script


def argv_of(option: str, value: list[str]) -> list[str]:
    return [f"{option}={value[0]}"] if len(value) == 1 else list(value)


@pytest.mark.parametrize("script, option", CASES)
@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_a_value_that_cannot_work_is_refused_naming_its_option(script, option, data):
    value = data.draw(INVALID[script][option], label="value")
    args, refused = parse(script, argv_of(option, value))
    assert refused is not None, f"{script} {option} {value} parsed to {args}"
    code, stderr = refused
    assert code == 2 and stderr.startswith("usage: ") and f"error: argument {option}: " in stderr, stderr


@pytest.mark.parametrize("argv, option", [(["--trials", "10", "--change-at", "10"], "--change-at"),
                                          (["--trials", "20", "--change-at", "35"], "--change-at"),
                                          (["--quick", "--trials", "12"], "--change-at"),  # --quick's change at 12
                                          (["--change-at", "95"], "--change-at")])
def test_realism_refuses_a_change_after_the_last_trial(argv, option):
    args, refused = parse("realism", argv)
    assert refused is not None and refused[0] == 2 and f"error: argument {option}: must be below --trials" in \
        refused[1], args


@pytest.mark.parametrize("env_id, kwargs", [("ThreeLinkISS-v0", {"gains": [[20, 5], [20, 5]]}),  # two joints of three
                                            ("SoftLandingISS-v0", {"true_theta": [0.1, 0.2, 0.3]}),
                                            ("TwoLinkISSFull-v0", {"true_theta": [0.3, 0.6]})])
def test_env_kwargs_are_checked_against_the_chosen_env(env_id, kwargs):
    args, refused = parse("compare_agents", ["--env", env_id, "--env-kwargs", json.dumps(kwargs)])
    assert refused is not None and refused[0] == 2 and "error: argument --env-kwargs: " in refused[1], args
    assert env_id in refused[1]  # the message says which environment refuses


EXAMPLES = [  # script, argv, the option named
    ("compare_agents", "--budget -5"), ("compare_agents", "--seeds -1"), ("compare_agents", "--n-jobs 0"),
    ("compare_agents", "--env-kwargs {bad"), ("compare_agents", '--env-kwargs {"bogus":1}'),
    ("compare_agents", "--env-kwargs [1]"), ("compare_agents", "--noise-std -1"), ("compare_agents", "--env Nope-v0"),
    ("compare_agents", "--agents nope"), ("compare_agents", "--backend nope"),
    ("compare_agents", "--scheduler tcp://host:8786"), ("compare_agents", "--seeds 1 1"),
    ("compare_agents", "--agents best random best"), ("learner_suite", "--configs default default"),
    ("learner_suite", "--backend nope"), ("sample_efficiency", "--learners mes mes"),
    ("sample_efficiency", "--n-jobs 0"), ("model_based_vs_model_free", "--methods mes mes"),
    ("model_based_vs_model_free", "--scheduler auto"), ("realism", "--seeds 0 0"), ("realism", "--backend Dask"),
    ("learner_suite", "--seeds -1"), ("learner_suite", "--n-jobs 0"), ("learner_suite", "--learners sac"),
    ("learner_suite", "--configs nope"), ("learner_overhead", "--runs 2"), ("learner_overhead", "--runs 2:10 2:20"),
    ("learner_overhead", "--runs 0:10"),
    ("sample_efficiency", "--gpucb-observations -3"), ("sample_efficiency", "--seeds -1"),
    ("sample_efficiency", "--budgets -1"), ("sample_efficiency", "--learners nope"),
    ("sample_efficiency", "--budgets 0"), ("sample_efficiency", "--env Nope-v0"),
    ("realism", "--rates -1"), ("realism", "--rates 0"), ("realism", "--rates 0.1"), ("realism", "--trials 0"),
    ("realism", "--window 0"), ("realism", "--episode-trials 0"), ("realism", "--timesteps -1"),
    ("realism", "--change-at -1"), ("realism", "--loop-noise nan"), ("realism", "--input-limit -5 1"),
    ("realism", "--input-limit 5"), ("realism", "--input-limit 1 nan"), ("realism", "--seeds -1"),
    ("realism", "--n-estimates 0"), ("realism", "--curve-points 0"), ("realism", "--eval-truths 0"),
    ("sim_speed", "--env-repeats 0"), ("sim_speed", "--batch-sizes 0"), ("sim_speed", "--lsoda-rtol -1"),
    ("sim_speed", "--lsoda-tight-rtol 0"), ("sim_speed", "--sections nope"), ("sim_speed", "--estimates a,b"),
    ("sim_speed", "--estimates 1,2,3"), ("sim_speed", "--estimates 5,5"), ("sim_speed", "--cvode-rtols -1"),
    ("sim_speed", "--cvode-jacobian nope"), ("sim_speed", "--suite-batch 0"), ("sim_speed", "--overhead-rounds 0"),
    ("reproduce_paper", "--seed -1"), ("reproduce_paper", "--mes-iterations -1"),
    ("reproduce_paper", "--gpucb-iterations 0"), ("reproduce_paper", "--noise-std nan"),
    ("demo", "--seed -1"), ("demo", "--estimates 1,2,3"), ("demo", "--estimates 0.5"), ("demo", "--noise-std -1"),
    ("model_based_vs_model_free", "--floor-points 0"), ("model_based_vs_model_free", "--trials 0"),
    ("model_based_vs_model_free", "--viscous -1"), ("model_based_vs_model_free", "--payload nan"),
    ("model_based_vs_model_free", "--payload 1.7e308"), ("model_based_vs_model_free", "--methods nope"),
    ("model_based_vs_model_free", "--seeds -1"), ("model_based_vs_model_free", "--ls-gain 0"),
    ("safe_learning", "--trials-per-parameter 1"), ("safe_learning", "--limit-factors 0"),
    ("safe_learning", "--noise -0.01"), ("safe_learning", "--envs Nope-v0"), ("safe_learning", "--seeds 2 2"),
    ("build_speed", "--rounds 0"), ("build_speed", "--other /nonexistent"), ("compile_time", "--repeats 0"),
    ("compile_time", "--source /nonexistent"), ("system_configs", "--step 0"), ("system_configs", "--repeats 0"),
]


@pytest.mark.parametrize("script, argv", EXAMPLES, ids=[f"{s} {a}" for s, a in EXAMPLES])
def test_each_example_is_refused(script, argv):
    """Bad values met in use, each refused before the script starts."""
    option, *values = argv.split(" ")
    _, refused = parse(script, [option, *values])
    assert refused is not None and refused[0] == 2 and f"error: argument {option}: " in refused[1], refused


def test_a_refusal_says_why():
    messages = {("compare_agents", "--budget=-5"): "must be >= 1, got -5",
                ("compare_agents", "--env-kwargs={bad"): "not valid JSON",
                ("compare_agents", "--env-kwargs=[1]"): "must be a JSON object",
                ("compare_agents", '--env-kwargs={"bogus": 1}'):
                    "TwoLinkISS-v0 refuses it: unknown argument of this environment: 'bogus'",
                ("realism", "--loop-noise=nan"): "must be a finite number, got 'nan'",
                ("realism", "--rates=0.1"): "control_rate * t_final must be between 1 and",
                ("sim_speed", "--sections=nope"): "invalid choice: 'nope' (choose from single, overhead",
                ("demo", "--estimates=1,2,3"): "expected 2 comma-separated numbers, got 3",
                ("build_speed", "--other=/nonexistent"): "must be a checkout holding an iac_gym package",
                ("sample_efficiency", "--scheduler=tcp://host:8786"): "give it with --backend dask or ray, not loky",
                ("realism", "--backend=Dask"): "invalid choice: 'Dask' (choose from loky, threading, dask, ray)"}
    for (script, argv), message in messages.items():
        _, refused = parse(script, [argv])
        assert refused is not None and message in refused[1], (script, argv, refused)
    _, refused = parse("compare_agents", ["--seeds", "3", "1", "3"])
    assert "error: argument --seeds: each value once, got 3 more than once" in refused[1], refused


QUEUED = [s for s in INVALID if "--backend" in INVALID[s]]


def test_the_sweeps_take_the_run_queue_arguments():
    assert QUEUED == ["compare_agents", "learner_suite", "model_based_vs_model_free", "realism", "safe_learning",
                      "sample_efficiency"]


@pytest.mark.parametrize("script", QUEUED)
@settings(max_examples=10, deadline=None)
@given(backend=st.sampled_from(["dask", "ray"]), address=ADDRESS)
def test_a_cluster_address_parses_with_a_cluster_backend(script, backend, address):
    args, refused = parse(script, ["--backend", backend, f"--scheduler={address}"])
    assert refused is None, refused[1]
    assert (args.backend, args.scheduler) == (backend, address)


# ---- values that can work ----------------------------------------------------------------------

def ints(low: int, high: int = 10**6):
    return st.integers(low, high).map(lambda n: (str(n), n))


def floats(low: float, high: float = 1e6, positive: bool = False):
    return st.floats(low, high, exclude_min=positive).map(lambda x: (repr(x), x))


def names(choices):
    return st.sampled_from(list(choices)).map(lambda n: (n, n))


TEXT = st.text(min_size=1, max_size=12).filter(lambda t: "\x00" not in t).map(lambda t: (t, t))
ESTIMATE = st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)).map(lambda p: (f"{p[0]!r},{p[1]!r}",) * 2)
ENV_KWARGS = names(['{}', '{"noise_std": 0.01}', '{"max_steps": 50000}', '{"rtol": 1e-07, "atol": 1e-09}'])
CHECKOUT = names([str(ROOT), str(BENCH.parent)])
# Options whose valid values depend on another option: kept within what every value of the other allows.
VALID = {
    "--out": TEXT, "--page": TEXT, "--scheduler": names([""]),  # an address: with --backend dask or ray only
    "--noise-std": floats(0.0, 1.0),
    "--env": names(iac_gym.ENV_IDS), "--envs": names(iac_gym.ENV_IDS),
    "--limit-factors": floats(0.0, 100.0, positive=True), "--noise": floats(0.0, 1.0),
    "--trials-per-parameter": ints(2),
    "--runs": st.tuples(st.integers(1, 12), st.integers(2, 600)).map(lambda t: (f"{t[0]}:{t[1]}", t)),
    "--seeds": ints(0), "--seed": ints(0), "--budget": ints(1), "--budgets": ints(1), "--n-jobs": ints(1, 64),
    "--env-kwargs": ENV_KWARGS, "--estimates": ESTIMATE, "--rates": floats(1.0, 1e6),
    "--input-limit": floats(0.0, 1e4, positive=True), "--loop-noise": floats(0.0, 1.0),
    "--change-at": ints(1, 29), "--trials": ints(31, 10**6),  # realism: the default change is at trial 30
    "--other": CHECKOUT, "--source": CHECKOUT, "--step": floats(1e-6, 0.5, positive=True),
    "--samples": ints(0), "--floor-points": ints(2), "--gpucb-observations": ints(0),
    "--viscous": floats(0.0, 100.0), "--coulomb": floats(0.0, 100.0), "--payload": floats(0.0, 100.0),
    "--gradient-gain": floats(0.0, 1e4, positive=True), "--ls-gain": floats(0.0, 1e4, positive=True),
    "--lsoda-rtol": floats(0.0, 0.1, positive=True), "--lsoda-tight-rtol": floats(0.0, 0.1, positive=True),
    "--cvode-rtols": floats(0.0, 0.1, positive=True), "--cvode-err-floor": floats(0.0, 1e-3),
    "--cvode-jacobian": names(["numba-fd", "sundials-dq"]), "--clock": names(["cpu", "wall"]),
    "--sections": names(["single", "overhead", "cvode", "batched", "suite", "adapting"]),
    "--backend": names(BACKENDS),
    "--methods": names(["xswap-gradient", "xswap-ls", "batch-ls", "mes", "gpucb", "best"]),
}
VALID_NAMES = {("compare_agents", "--agents"): AGENTS, ("sample_efficiency", "--learners"): AGENTS,
               ("learner_suite", "--learners"): ["best", "gp_minimize", "bayes_opt", "optuna", "botorch",
                                                 "best-no-centre", "gpucb", "mes"],
               ("learner_overhead", "--learners"): ["best", "optuna"],
               ("learner_suite", "--configs"): ["default", "noise-0.01", "full-E-d4", "three-link-d9", "panda-d7"]}


def valid_value(script: str, option: str):
    if (script, option) in VALID_NAMES:
        return names(VALID_NAMES[script, option])
    return VALID.get(option, ints(1))  # the remaining options are counts >= 1


@st.composite
def valid_argv(draw, script: str):
    """Some of the script's options with valid values, and the values they must parse to."""
    fields = options(script)
    chosen = draw(st.lists(st.sampled_from(sorted(fields)), unique=True, max_size=6))
    argv, expected = [], {}
    for option in chosen:
        field = fields[option]
        default = field.default_factory() if field.default is dataclasses.MISSING else field.default
        if isinstance(default, bool):
            on = draw(st.booleans())
            argv.append(option if on else "--no-" + option[2:])
            expected[field.name] = on
        elif isinstance(default, list):
            n = field.metadata.get("nargs")
            unique = (lambda item: item[1]) if field.metadata.get("distinct") else None  # a run each
            unique = (lambda item: item[1][0]) if option == "--runs" else unique  # D:N: each d once
            items = draw(st.lists(valid_value(script, option), min_size=n or 1, max_size=n or 3, unique_by=unique))
            if option == "--estimates":  # a value starting with '-' must follow '='
                items = items[:1]
                argv.append(f"{option}={items[0][0]}")
            else:
                argv += [option, *(text for text, _ in items)]
            expected[field.name] = [value for _, value in items]
        else:
            text, value = draw(valid_value(script, option))
            argv.append(f"{option}={text}")
            expected[field.name] = value
    return argv, expected


@pytest.mark.parametrize("script", SCRIPTS)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_values_that_can_work_parse_to_themselves(script, data):
    argv, expected = data.draw(valid_argv(script), label="argv")
    args, refused = parse(script, argv)
    assert refused is None, refused[1]
    for name, value in expected.items():
        assert getattr(args, name) == value, name


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_defaults_parse(script):
    args, refused = parse(script, [])
    assert refused is None, refused[1]
    assert args == module(script).Args(**({"other": str(ROOT)} if script == "build_speed" else {}))


# ---- parsing is only parsing -------------------------------------------------------------------

def test_parsing_runs_no_trial_and_writes_nothing(tmp_path, monkeypatch):
    """Every script's parser with its defaults and with options checked against the environment:
    no trial, no learner, no worker, no subprocess, no script body, no file."""
    import joblib

    import agents
    from iac_gym.envs.iss_bandit import ISSBanditEnv
    from iac_gym.simulate import TrialSimulator

    def forbidden(*args, **kwargs):
        raise AssertionError("parsing did work")

    for script in SCRIPTS:
        module(script)  # imported before the patches
    for owner, name in [(TrialSimulator, "run"), (TrialSimulator, "run_batch"), (ISSBanditEnv, "step"),
                        (ISSBanditEnv, "simulate"), (agents, "run"), (agents, "make"), (joblib.Parallel, "__call__"),
                        (subprocess, "run"), (subprocess, "Popen")]:
        monkeypatch.setattr(owner, name, forbidden)
    monkeypatch.chdir(tmp_path)
    checked = {"compare_agents": ["--env-kwargs", '{"gains": [[20, 5], [20, 5]]}', "--noise-std", "0.01"],
               "realism": ["--rates", "1000", "20000"], "model_based_vs_model_free": ["--payload", "2"]}
    for script in SCRIPTS:
        monkeypatch.setattr(module(script), "main", forbidden)
        t0 = time.perf_counter()
        for argv in ([], checked.get(script, [])):
            args, refused = parse(script, argv)
            assert refused is None, (script, refused)
        assert time.perf_counter() - t0 < 10, script
    assert list(tmp_path.iterdir()) == []


# ---- the scripts themselves ----------------------------------------------------------------------

@pytest.mark.e2e
@pytest.mark.parametrize("argv", [["realism.py", "--rates", "-1"], ["sim_speed.py", "--env-repeats", "0"],
                                  ["compare_agents.py", "--budget", "-5"], ["learner_suite.py", "--n-jobs", "0"]])
def test_a_script_refuses_before_it_starts(argv, tmp_path):
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, str(BENCH / argv[0]), *argv[1:]], capture_output=True, text=True,
                         cwd=tmp_path, timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.returncode == 2 and f"error: argument {argv[1]}: " in out.stderr, out.stderr[-2000:]
    assert out.stderr.startswith("usage: ") and out.stdout == "" and list(tmp_path.iterdir()) == []
    assert time.perf_counter() - t0 < 60


# ---- the commands a script's docstring lists -----------------------------------------------------

def docstring_commands(script: str) -> list[list[str]]:
    """The arguments of each ``python benchmarks/SCRIPT.py ...`` line of the script's docstring."""
    import shlex

    lines = [line.strip() for line in module(script).__doc__.splitlines()]
    return [shlex.split(line.split(" #")[0])[2:] for line in lines if line.startswith(f"python benchmarks/{script}.py")]


@pytest.mark.parametrize("script", QUEUED)
def test_the_commands_in_a_sweeps_docstring_parse_and_show_the_clusters(script):
    commands = docstring_commands(script)
    for argv in commands:
        _, refused = parse(script, argv)
        assert refused is None, (argv, refused[1])
    assert ["--backend", "dask", "--scheduler", "tcp://HOST:8786"] in commands
    assert ["--backend", "ray", "--scheduler", "auto"] in commands
