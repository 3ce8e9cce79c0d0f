"""``python -m agents.study``, called in-process: the lab's loop proposes the points
``agents.run`` proposes, an untold trial is given back by the next ``ask``, ``tell`` is
idempotent, and every bad argument is a clean error (exit status 2) naming the option.
tests/e2e/test_lab.py runs the commands as processes, with crashes."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_optuna_sampler import BOWL, native

from agents import study as cli

BOX = ["--low", "-1", "-1", "--high", "1", "1", "--dtype", "float32"]  # FunctionBandit's box


@pytest.fixture
def run(tmp_path, capsys):
    url = f"sqlite:///{tmp_path / 'arm.db'}"

    def call(command, *args):
        assert cli.main([command, "--storage", url, "--study", "arm", *args]) == 0
        return json.loads(capsys.readouterr().out)

    return call


def failure(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def test_the_loop_proposes_the_points_of_agents_run_and_gives_back_an_untold_trial(run):
    asked = []
    for k in range(8):
        trial = run("ask", *BOX) if k == 0 else run("ask")
        if k == 3:  # the lab crashed after this ask: the next ask gives the same trial back
            again = run("ask")
            assert again["reissued"] and (again["trial"], again["params"]) == (trial["trial"], trial["params"])
        x = np.array(list(trial["params"].values()))
        told = run("tell", "--trial", str(trial["trial"]), "--value", repr(BOWL(x)), "--safety", f"max_abs_e={k}")
        assert told == {"study": "arm", "trial": k, "state": "COMPLETE", "value": BOWL(x), "already": False}
        asked.append(x)
    history = native("best", 0, 8)
    np.testing.assert_array_equal(asked, history.actions)
    status = run("status")
    assert status["trials"]["complete"] == 8 and status["told"] == 8 and status["running"] == []
    np.testing.assert_array_equal(list(status["estimate"].values()), history.estimates[-1])
    best = int(np.argmin(history.costs))
    assert status["best"]["trial"] == best and status["best"]["safety"] == {"max_abs_e": float(best)}


def test_a_tell_retried_after_a_crash_is_a_no_op_and_another_value_is_refused(run, capsys, tmp_path):
    trial = run("ask", *BOX)["trial"]
    run("tell", "--trial", str(trial), "--value", "0.5")
    assert run("tell", "--trial", str(trial), "--value", "0.5")["already"]
    err = failure(capsys, ["tell", "--storage", f"sqlite:///{tmp_path / 'arm.db'}", "--study", "arm", "--trial",
                           str(trial), "--value", "0.7"])
    assert "--trial" in err and "already COMPLETE" in err


def test_concurrent_asks_start_new_trials_and_a_failed_trial_is_proposed_again(run):
    first = run("ask", *BOX)
    second = run("ask", "--concurrent")
    assert second["trial"] == first["trial"] + 1 and second["params"] != first["params"]
    assert run("tell", "--trial", str(first["trial"]), "--fail", "--safety", "max_abs_e=9")["state"] == "FAIL"
    run("tell", "--trial", str(second["trial"]), "--value", "1.0")
    retry = run("ask")
    assert not retry["reissued"] and retry["params"] == first["params"]


def test_an_option_given_again_must_be_what_the_study_was_made_with(run, capsys, tmp_path):
    run("ask", *BOX)
    url = f"sqlite:///{tmp_path / 'arm.db'}"
    for option, value in (("--learner", "gpucb"), ("--seed", "3"), ("--names", "a b")):
        err = failure(capsys, ["ask", "--storage", url, "--study", "arm", option, *value.split()])
        assert option in err and "was made with" in err
    assert run("ask", "--learner", "best", "--seed", "0")["reissued"]


MAKE = ["ask", "--storage", "sqlite:///{db}", "--study", "s"]
BAD = [  # (arguments after MAKE, the option the error names)
    (["--low", "0", "0"], "--low and --high"),
    (["--high", "1"], "--low and --high"),
    (["--low", "0", "0", "--high", "1"], "--low and --high"),
    (["--low", "1", "--high", "0"], "low < high"),
    (["--low", "0", "--high", "inf"], "low < high"),
    (["--low", "0", "0", "--high", "1", "1", "--names", "a"], "--names"),
    (["--low", "0", "0", "--high", "1", "1", "--names", "a", "a"], "--names"),
    (["--low", "0", "--high", "1", "--learner", "nope"], "learner"),
    (["--low", "0", "--high", "1", "--seed", "-1"], "--seed"),
    (["--low", "0", "--high", "1", "--learner-kwargs", "[1]"], "--learner-kwargs"),
    (["--low", "0", "--high", "1", "--learner-kwargs", "{bad"], "--learner-kwargs"),
    (["--low", "0", "--high", "1", "--learner-kwargs", '{"kapa": 1}'], "--learner-kwargs"),
    (["--low", "0", "--high", "1", "--learner-kwargs", '{"kappa": -1}'], "kappa"),
    (["--low", "0", "--high", "1", "--dtype", "int8"], "--dtype"),
]


@pytest.mark.parametrize("args, named", BAD)
def test_a_bad_ask_is_a_clean_error_naming_the_option(args, named, capsys, tmp_path):
    argv = [a.format(db=tmp_path / "s.db") for a in MAKE] + args
    err = failure(capsys, argv)
    assert named in err and "Traceback" not in err


def test_a_bad_storage_or_study_or_trial_is_a_clean_error_naming_it(run, capsys, tmp_path):
    url = f"sqlite:///{tmp_path / 'arm.db'}"
    assert "--storage" in failure(capsys, ["ask", "--storage", "arm.db", "--study", "arm", *BOX])
    assert "--study" in failure(capsys, ["status", "--storage", url, "--study", "nope"])
    run("ask", *BOX)
    tell = ["tell", "--storage", url, "--study", "arm", "--trial"]
    assert "--trial" in failure(capsys, [*tell, "9", "--value", "1"])
    assert "--value" in failure(capsys, [*tell, "0", "--value", "nan"])
    assert "--value" in failure(capsys, [*tell, "0"])  # neither --value nor --fail
    assert "--safety" in failure(capsys, [*tell, "0", "--value", "1", "--safety", "max_abs_e"])


@settings(max_examples=60, deadline=None)
@given(pairs=st.lists(st.text(max_size=8), max_size=3))
def test_safety_signals_are_named_finite_numbers_or_refused_naming_safety(pairs):
    try:
        signals = cli._safety(pairs)
    except ValueError as exc:
        assert "--safety" in str(exc)
    else:
        assert list(signals) == [p.partition("=")[0] for p in pairs] and all(np.isfinite(list(signals.values())))
