"""Mutation testing: apply plausible one-line bugs one at a time and check that the tests catch them.

    python tests/mutations.py              # every mutation (minutes: each runs only its tests)
    python tests/mutations.py --list       # the mutations and the tests each one runs
    python tests/mutations.py --only NAME [NAME ...]

The repository (its tracked and untracked, not ignored, files) is copied once into a private
temporary folder; each mutation replaces its exact original text (which must occur exactly once
in its file: a missing or ambiguous text is reported as an error, so entries that went stale
after a refactor are noticed) in that copy, runs ``pytest -x -q`` on its tests there, and
restores the file. The working tree is never touched. The compiled kernels of the copy are
cached inside it (``IAC_GYM_KERNEL_DIR``; the engine's cache is keyed on its sources, so a
mutated kernel never meets the unmutated one's machine code).

A mutation is *caught* when its tests fail, *survived* when they pass. Before the mutations the
selected tests run once on the unmutated copy (they must pass, or "caught" would mean nothing;
``--no-baseline`` skips that). Exit status: 0 if every mutation was caught, 1 if any survived,
2 on an error (stale entry, failing baseline, pytest not running the tests).

Add a row for each new feature: the bug a user would meet, and the tests that must catch it.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutation:
    """One single-line change: ``original`` (exact text, once in ``file``) becomes ``replacement``."""

    name: str
    file: str
    original: str
    replacement: str
    tests: tuple[str, ...]  # pytest node ids or files, relative to the repository root


MUTATIONS = [
    # The six of issue 13.
    Mutation("ask-does-not-clip", "agents/base.py",
             "actions = np.clip(actions, box.low, box.high).astype(box.dtype)",
             "actions = actions.astype(box.dtype)",
             ("tests/unit/test_agents_contract.py",)),
    Mutation("noise-on-angles-only", "iac_gym/engine/kernel.py",
             "+ sd * np.random.standard_normal())",
             "+ sd * (1 - j % 2) * np.random.standard_normal())",
             ("tests/integration/test_noise_statistics.py",)),
    Mutation("noise-std-times-1.3", "iac_gym/engine/kernel.py",
             "+ sd * np.random.standard_normal())",
             "+ 1.3 * sd * np.random.standard_normal())",
             ("tests/integration/test_noise_statistics.py",)),
    Mutation("env-drops-atol", "iac_gym/envs/spec.py",
             "check_trial_settings(m, self.t_final, self.rtol, self.atol, max_steps=self.max_steps,",
             "check_trial_settings(m, self.t_final, self.rtol, max_steps=self.max_steps,",
             ("tests/integration/test_env_arguments.py",)),
    Mutation("env-ignores-measurement-rate", "iac_gym/envs/core.py",
             "record, spec.noise_std, spec.measurement_rate, noise_seeds)",
             "record, spec.noise_std, 1000.0, noise_seeds)",
             ("tests/integration/test_env_arguments.py",)),
    Mutation("vector-env-ignores-measurement-rate", "iac_gym/envs/core.py",
             "spec.E(thetas), spec.noise_std, spec.measurement_rate, seeds)",
             "spec.E(thetas), spec.noise_std, 1000.0, seeds)",
             ("tests/integration/test_noise_statistics.py",)),
    Mutation("quadgp-ignores-seed", "agents/quadgp.py",
             "super().__init__(action_space, seed)",
             "super().__init__(action_space, 0)",
             ("tests/unit/test_agents_contract.py",)),
    Mutation("mes-integrator-not-projected", "agents/mes.py",
             "self.x_ = np.clip(self.x_ + step, self._low, self._high)",
             "self.x_ = self.x_ + step",
             ("tests/unit/test_agents_unit.py::test_mes_integrator_is_projected_onto_the_box_and_recovers_from_a_divergence_penalty",)),
    Mutation("orphaned-worker-keeps-running", "benchmarks/runqueue.py",
             "return owner_pid is None or owner_pid in (os.getpid(), os.getppid())",
             "return True",
             ("tests/e2e/test_benchmark_faults.py::test_owner_alive_only_in_the_benchmark_and_its_children",
              "tests/e2e/test_benchmark_faults.py::test_an_orphaned_worker_starts_no_queued_run",
              "tests/e2e/test_benchmark_faults.py::test_a_guarded_worker_ends_when_its_benchmark_is_killed")),
    # Already caught when issue 13 was filed.
    Mutation("robust-term-sign", "iac_gym/control.py",
             "u[i] = v_s[i] - b[i] - bpz * q_sq - eq",
             "u[i] = v_s[i] - b[i] + bpz * q_sq - eq",
             ("tests/integration/test_accuracy.py",)),
    Mutation("mes-phase-not-aligned", "agents/mes.py",
             'dither_phase = k + 1 if self.phase == "aligned" else k',
             "dither_phase = k",
             ("tests/integration/test_agents_env.py::test_mes_with_the_paper_settings_converges",)),
    Mutation("vector-env-one-seed-for-all", "iac_gym/envs/vector.py",
             "seeds = [first + i for i in range(self.num_envs)]",
             "seeds = [first for i in range(self.num_envs)]",
             ("tests/integration/test_vector.py::test_vector_env_matches_sync_vector_env_trial_for_trial",)),
    Mutation("jacobian-wrong-term", "iac_gym/engine/kernel.py",
             "ds += 2.0 * q0[j] * dQ[j, k]",
             "ds += q0[j] * dQ[j, k]",
             ("tests/integration/test_accuracy.py",)),
    Mutation("jacobian-drops-E-term", "iac_gym/engine/kernel.py",
             "jac[row, k] = -s * P[row, k] - acc_w * ds + de",
             "jac[row, k] = -s * P[row, k] - acc_w * ds",
             ("tests/integration/test_accuracy.py",)),
    Mutation("linear-not-hermite-samples", "iac_gym/engine/kernel.py",
             "zs[j] = (c0 * y_a[j] + c1 * span * f_a[j] + c2 * y_b[j] + c3 * span * f_b[j]",
             "zs[j] = ((1.0 - r) * y_a[j] + r * y_b[j]",
             ("tests/integration/test_env_api.py::test_sampled_cost_matches_the_integral_without_noise",
              "tests/integration/test_noise_statistics.py")),
    Mutation("gpucb-beta-not-square-rooted", "agents/gpucb.py",
             "score = mu - np.sqrt(self.beta(t)) * sigma\n        if self.safe_",
             "score = mu - self.beta(t) * sigma\n        if self.safe_",
             ("tests/integration/test_gpucb_paper.py",)),
    Mutation("gpucb-length-scale-not-halved-on-the-unit-cube", "agents/gpucb.py",
             "GaussianProcess(SquaredExponential(1.0, UnitBox.length(length_scale))",
             "GaussianProcess(SquaredExponential(1.0, length_scale)",
             ("tests/unit/test_gpucb_box.py::test_the_kernels_length_scale_is_the_papers_in_normalised_coordinates",)),
    Mutation("gpucb-estimate-where-the-mean-is-the-prior", "agents/gpucb.py",
             "supported = sd <= SUPPORTED_STD",
             "supported = sd <= np.inf",
             ("tests/unit/test_gpucb_box.py", "tests/integration/test_gpucb_paper.py")),
    Mutation("kernel-loop-out-of-bounds", "iac_gym/engine/kernel.py",
             "for i in range(n + 1):\n        ft[i] = 0.0",
             "for i in range(n + 2):\n        ft[i] = 0.0",
             ("tests/e2e/test_bounds_check.py",)),
    # The tests tightened by issue 13.
    Mutation("env-rtol-10x-looser", "iac_gym/envs/spec.py",
             "    rtol: float = 1e-6\n",
             "    rtol: float = 1e-5\n",
             ("tests/integration/test_accuracy.py::test_cost_matches_radau",)),
    Mutation("noise-std-times-1.1", "iac_gym/engine/kernel.py",
             "+ sd * np.random.standard_normal())",
             "+ 1.1 * sd * np.random.standard_normal())",
             ("tests/integration/test_env_api.py::test_measurement_noise_is_seeded",)),
    Mutation("env-noise-seed-ignored", "iac_gym/envs/core.py",
             "return int(rng.integers(2**32)) if self.spec.noise_std > 0 else 0",
             "return 0",
             ("tests/integration/test_env_api.py::test_same_seed_same_result",)),
    Mutation("registered-twice", "iac_gym/__init__.py",
             "    if _id not in registry:",
             "    if True:",
             ("tests/integration/test_env_api.py::test_registered_once_and_importable",)),
    Mutation("sb3-vec-env-reseeds-every-reset", "iac_gym/envs/sb3_vec.py",
             "self._seed = None  # seed once, like SB3's own VecEnvs",
             "pass",
             ("tests/integration/test_vector.py::test_sb3_vec_env_matches_the_single_env",)),
    Mutation("compare-regret-is-a-mean", "benchmarks/compare_agents.py",
             'best_J=r["cost"].min(), regret=r["cost"].sum(),',
             'best_J=r["cost"].min(), regret=r["cost"].mean(),',
             ("tests/e2e/test_benchmarks.py::test_compare_agents_writes_everything_and_resumes",)),
    Mutation("reproduce-paper-literal-mes", "benchmarks/reproduce_paper.py",
             "mes = agents.MES(env.action_space)  # the paper's a, omega, t_f, x(0) = 0",
             'mes = agents.MES(env.action_space, phase="literal")',
             ("tests/e2e/test_benchmarks.py::test_reproduce_paper",)),
    # Closer to a real robot (issue 12).
    Mutation("hold-not-held", "iac_gym/engine/kernel.py",
             "        u = uh",
             "        u = w.u if control(y, model, E_hat, w) >= 0.0 else uh",
             ("tests/integration/test_realism.py::test_each_hold_interval_agrees_with_radau_of_the_held_torque_ode",)),
    Mutation("noise-not-in-the-loop", "iac_gym/engine/kernel.py",
             "        if noisy:",
             "        if False:",
             ("tests/integration/test_realism.py::test_noise_in_the_loop_changes_the_trial_and_is_seeded",)),
    Mutation("limit-twice-too-loose", "iac_gym/engine/kernel.py",
             "        if u[i] > u_max[i]:",
             "        if u[i] > 2.0 * u_max[i]:",
             ("tests/integration/test_realism.py::test_torques_never_exceed_tau_max",)),
    Mutation("step-change-one-trial-late", "iac_gym/envs/drift.py",
             "return base.copy() if k < self.trial else self.to.copy()",
             "return base.copy() if k <= self.trial else self.to.copy()",
             ("tests/integration/test_realism.py::test_step_change_gives_the_stated_truths_and_costs",)),
    Mutation("window-ignored", "agents/forgetting.py",
             "return values if window is None else values[-int(window):]",
             "return values",
             ("tests/integration/test_realism.py::test_a_window_fits_on_the_last_observations_only",)),
    # Issue 9: the recommended learner under noise, its stability, the credible region.
    Mutation("quadgp-interpolates-noise", "agents/surrogate.py",
             "NOISE_BOUNDS = (1e-13, 1.0)",
             "NOISE_BOUNDS = (1e-13, 1e-12)",
             ("tests/unit/test_quadgp.py::test_noisy_quadratic_estimate_error_is_within_the_noise_bound",)),
    Mutation("quadgp-estimate-is-best-observed", "agents/quadgp.py",
             "                    self.estimate_ = self._trusted_minimiser()",
             "                    self.estimate_ = self._to_box(self.U_[int(np.argmin(self.y_))])",
             ("tests/unit/test_quadgp.py::test_under_noise_the_estimate_is_the_posterior_mean_minimiser_not_the_best_observed_point",)),
    Mutation("bound-without-the-trace", "benchmarks/minimiser_bound.py",
             "return sigma**2 * np.trace(inverse) * inverse / (n * radius**2)",
             "return sigma**2 * inverse / (n * radius**2)",
             ("tests/unit/test_minimiser_bound.py",)),
    Mutation("quadgp-likelihood-gradient-sign", "agents/surrogate.py",
             "grad = -0.5 * np.r_[kernel.likelihood_gradient(X, W), noise * np.trace(W)]",
             "grad = 0.5 * np.r_[kernel.likelihood_gradient(X, W), noise * np.trace(W)]",
             ("tests/unit/test_quadgp.py::test_marginal_likelihood_matches_scikit_learn_and_its_gradient_matches_finite_differences",)),
    Mutation("credible-region-ignores-the-spread", "agents/quadgp.py",
             "            spread = np.maximum(3.0 * minimisers.std(axis=0), 1e-9)",
             "            spread = np.full(d, 1e-9)",
             ("tests/unit/test_quadgp.py::test_credible_regions_cover_the_truth_at_their_nominal_rate",)),
    # The identifier's projection (one implementation: the field and the Jacobian both read it).
    Mutation("identifier-without-its-projection", "iac_gym/engine/kernel.py",
             "        mv[k] = 0.0 if (v >= high[k] and acc > 0.0) or (v <= low[k] and acc < 0.0) else 1.0",
             "        mv[k] = 1.0",
             ("tests/integration/test_adaptation.py::test_projection_holds_the_estimate_on_either_face_at_no_extra_cost",)),
    # The engine's cache: every ancestor is checked, and group access counts.
    Mutation("cache-checks-only-the-parent", "iac_gym/engine/cache.py",
             "    for parent in real.parents:",
             "    for parent in real.parents[:1]:",
             ("tests/unit/test_engine_cache.py::test_private_dir_checks",)),
    Mutation("cache-ignores-group-access", "iac_gym/engine/cache.py",
             "    private = stat.S_IMODE(os.stat(folder).st_mode) & 0o077 == 0",
             "    private = stat.S_IMODE(os.stat(folder).st_mode) & 0o007 == 0",
             ("tests/e2e/test_kernel_cache.py::test_group_accessible_folder_with_a_group_writable_file_is_refused",)),
    # The checks are made on the real path, and what numba reads later is the folder checked.
    Mutation("cache-checks-the-path-as-given", "iac_gym/engine/cache.py",
             "    real = Path(os.path.realpath(path))",
             "    real = path.absolute()",
             ("tests/unit/test_engine_cache.py::test_private_dir_checks_follow_symbolic_links_to_the_real_path",
              "tests/e2e/test_kernel_cache.py::test_a_folder_reached_through_a_symbolic_link_is_checked_at_its_real_path")),
    Mutation("cache-read-by-name-after-the-check", "iac_gym/engine/cache.py",
             "    return path if os.path.isdir(path) else None",
             "    return None",
             ("tests/e2e/test_kernel_cache.py::test_a_folder_swapped_after_the_check_is_never_read",)),
    Mutation("cache-read-unchecked-without-a-descriptor", "iac_gym/engine/cache.py",
             "        return super().load_overload(sig, target_context) if self._still_trusted() else None",
             "        return super().load_overload(sig, target_context)",
             ("tests/e2e/test_kernel_cache.py::test_a_folder_swapped_after_the_check_is_never_read",)),
    Mutation("cache-damage-not-discarded", "iac_gym/engine/kernel.py",
             "                    discard_damaged(exc)\n",
             "                    raise\n",
             ("tests/e2e/test_kernel_cache.py::test_damaged_numba_cache_is_discarded_and_rebuilt",)),
    Mutation("xswapping-not-projected", "iac_gym/engine/kernel.py",
             "            y[n + 1 + k] = min(max(y[n + 1 + k], low[k]), high[k])",
             "            pass",
             ("tests/integration/test_adaptation.py::test_projection_holds_the_estimate_on_either_face_at_no_extra_cost",)),
    Mutation("run-hands-every-info-key", "agents/run.py",
             "            agent.observe({key: info[key] for key in keys})",
             "            agent.observe(dict(info))",
             ("tests/integration/test_adaptation.py::test_run_hands_a_model_based_learner_only_what_it_names",)),
    # One vocabulary: the truth is true_theta on every id, every id's info has the generic keys.
    Mutation("preset-ignores-true-theta", "iac_gym/envs/spec.py",
             'if name not in constants and name != "y_final"}',
             'if name not in constants and name not in ("y_final", "true_theta")}',
             ("tests/integration/test_vocabulary.py::test_every_id_takes_true_theta_and_its_plant_runs_with_it",)),
    Mutation("arm-info-renames-theta-hat", "iac_gym/envs/core.py",
             "info[name] = info[source][..., index].copy()",
             "info[name] = info.pop(source)[..., index].copy()",
             ("tests/integration/test_vocabulary.py::test_every_id_info_has_the_generic_keys_and_values",)),
    Mutation("old-spelling-accepted-silently", "iac_gym/deprecations.py",
             "            warn(old, new, where, stacklevel + 1)\n",
             "",
             ("tests/integration/test_vocabulary.py::test_true_delta_is_true_theta",)),
    Mutation("preset-ignores-unknown-arguments", "iac_gym/envs/spec.py",
             '    check_arguments(arguments, (*spec_fields(), *constants, *PRESET_ARGUMENTS), "this environment")',
             "    pass",
             ("tests/integration/test_env_contract.py::test_unknown_arguments_name_the_closest_valid_ones",)),
    Mutation("old-weights-in-the-wrong-blocks", "iac_gym/deprecations.py",
             '(("Q1", slice(0, None, 2)), ("Q2", slice(1, None, 2)))',
             '(("Q1", slice(0, 2)), ("Q2", slice(2, 4)))',
             ("tests/integration/test_vocabulary.py::test_each_old_argument_warns_and_gives_the_same_environment",)),
    Mutation("cli-lower-bound-ignored", "benchmarks/common.py",
             "if self.low is not None and value < self.low:",
             "if False:",
             ("tests/unit/test_benchmark_cli.py",)),
    Mutation("cli-check-ignored", "benchmarks/common.py",
             "check = f.metadata.get(\"check\")",
             "check = None",
             ("tests/unit/test_benchmark_cli.py",)),
    Mutation("worker-outlives-its-benchmark", "benchmarks/runqueue.py",
             "threading.Thread(target=_end_without, args=(owner_pid, poll), daemon=True",
             "threading.Thread(target=lambda *a: None, args=(owner_pid, poll), daemon=True",
             ("tests/e2e/test_benchmark_faults.py::test_a_guarded_worker_ends_when_its_benchmark_is_killed",)),
    Mutation("suite-resume-ignores-the-learner-code", "benchmarks/learner_suite.py",
             'key = {"config": CONFIGS[config_name].key(), "learner": learner, "seed": seed, "code": code_version(learner),',  # noqa: E501
             'key = {"config": CONFIGS[config_name].key(), "learner": learner, "seed": seed,',
             ("tests/unit/test_benchmark_functions.py::test_editing_agents_makes_a_finished_run_rerun",)),
    Mutation("queue-results-in-the-order-they-finish", "benchmarks/runqueue.py",
             "    return {key: done[key] for key in keys}",
             "    return done",
             ("tests/unit/test_runqueue.py::test_results_come_in_the_jobs_order_whatever_order_they_finish",)),
    Mutation("queue-error-names-no-job", "benchmarks/runqueue.py",
             'raise JobError(job.key, f"on {where}: {type(exc).__name__}: {exc}\\n\\n{traceback.format_exc()}") from exc',  # noqa: E501
             "raise",
             ("tests/unit/test_runqueue.py::test_a_failing_job_raises_naming_the_job_the_worker_and_the_error",)),
    Mutation("queue-scheduler-ignored-on-loky", "benchmarks/runqueue.py",
             "if scheduler and args.backend in LOCAL:",
             "if False:",
             ("tests/unit/test_runqueue.py::test_a_queue_argument_that_cannot_work_is_refused_saying_why",)),
    Mutation("dask-workers-not-sent-the-benchmarks", "benchmarks/runqueue.py",
             "            upload_benchmarks(client)",
             "            pass",
             ("tests/e2e/test_run_queue.py::test_a_sweep_on_a_local_dask_cluster_writes_the_runs_loky_writes",)),
    Mutation("trials-to-target-off-by-one", "benchmarks/model_based_vs_model_free.py",
             "return int(hits[0]) + 1 if hits.size else None",
             "return int(hits[0]) if hits.size else None",
             ("tests/unit/test_benchmark_functions.py::test_first_counts_the_trials_until_the_target",
              "tests/unit/test_benchmark_functions.py::test_summary_reports_the_trials_to_the_targets")),
    # Each pinned by a test of its own (the audit of the newer code).
    Mutation("batch-least-squares-forgets-the-gram", "agents/model_based.py",
             'self.gram_ += np.einsum("t,tik,til->kl", w, reg, reg)',
             'self.gram_ = np.einsum("t,tik,til->kl", w, reg, reg)',
             ("tests/unit/test_agents_unit.py::test_batch_least_squares_accumulates_every_trial_and_is_exact_after_each",)),
    Mutation("payload-without-the-links-parallel-axis-term", "iac_gym/systems/two_link.py",
             "I2 = self.I2 + self.m2 * (lc2 - self.lc2) ** 2 + payload * (self.l2 - lc2) ** 2",
             "I2 = self.I2 + payload * (self.l2 - lc2) ** 2",
             ("tests/unit/test_physics.py::test_a_payload_adds_a_point_mass_at_the_tip",)),
    Mutation("credible-interval-tail-not-halved", "agents/quadgp.py",
             "tail = (1 - level) / 2",
             "tail = 1 - level",
             ("tests/unit/test_quadgp.py::test_credible_intervals_are_the_equal_tailed_order_statistics_of_the_draws",)),
    Mutation("posterior-draws-scaled-by-the-scale-not-its-square", "agents/surrogate.py",
             "cov = self.y_scale_**2 * (prior - v.T @ v)",
             "cov = self.y_scale_ * (prior - v.T @ v)",
             ("tests/unit/test_quadgp.py::test_posterior_draws_have_the_posterior_spread_on_a_cost_scale_far_from_one",)),
    # The one GP layer and QuadGP's stages (Rules): each rule, and the derivatives behind them.
    Mutation("quadgp-append-failure-stops-the-run", "agents/quadgp.py",
             "            except np.linalg.LinAlgError:  # no factor with these hyperparameters",
             "            except ZeroDivisionError:  # no factor with these hyperparameters",
             ("tests/unit/test_quadgp.py::test_a_trial_whose_append_does_not_factorise_is_fitted_instead",)),
    Mutation("quadgp-stuck-fit-stops-the-run", "agents/quadgp.py",
             "        except np.linalg.LinAlgError:  # the previous optimum fits no longer",
             "        except ZeroDivisionError:  # the previous optimum fits no longer",
             ("tests/unit/test_quadgp.py::test_a_fit_stuck_where_the_kernel_matrix_does_not_factorise_starts_afresh",)),
    Mutation("quadgp-fit-without-its-hyperprior", "agents/quadgp.py",
             "return QuadraticGP(self.length_scale_bounds, self.noise_bounds, prior=self.rules_.hyperprior)",
             "return QuadraticGP(self.length_scale_bounds, self.noise_bounds, prior=False)",
             ("tests/unit/test_quadgp.py::test_the_worst_of_twenty_bowls_with_minimisers_near_edges_and_corners_is_close_after_fifteen_trials",)),
    Mutation("quadgp-queries-the-lower-confidence-bound", "agents/quadgp.py",
             'if self.acquisition == "auto" and self.rules_.locate:',
             'if self.acquisition == "auto" and False:',
             ("tests/unit/test_quadgp.py::test_the_worst_of_twenty_bowls_with_minimisers_near_edges_and_corners_is_close_after_fifteen_trials",)),
    Mutation("quadgp-no-mirrored-pairs", "agents/quadgp.py",
             "if self.rules_.mirror and np.all((mirror >= 0.0) & (mirror <= 1.0)):",
             "if False:",
             ("tests/unit/test_quadgp.py::test_the_worst_of_twenty_bowls_with_minimisers_near_edges_and_corners_is_close_after_fifteen_trials",)),
    Mutation("quadgp-no-centre-points", "agents/quadgp.py",
             "if self.rules_.centre and self.model_.std(c[None])[0] > self.model_.noise_std:",
             "if False:",
             ("tests/unit/test_quadgp.py::test_a_nine_parameter_bowl_is_solved_within_eighty_trials",)),
    Mutation("quadgp-query-region-is-the-box", "agents/quadgp.py",
             "        if rules.region_max is not None:\n            r = self._region_radius(u)",
             "        if False:\n            r = self._region_radius(u)",
             ("tests/unit/test_quadgp.py::"
              "test_under_noise_the_query_region_keeps_the_worst_seed_close_at_a_hundred_trials",)),
    Mutation("quadgp-estimate-outside-its-trust-region", "agents/quadgp.py",
             "        if radius is None:\n            return self._minimise(-float(self.kappa_estimate))",
             "        if True:\n            return self._minimise(-float(self.kappa_estimate))",
             ("tests/unit/test_quadgp.py::test_the_estimate_stays_within_the_trust_radius_of_the_best_observation",)),
    Mutation("locate-score-without-the-hessian", "agents/quadgp.py",
             "    c = c @ (vectors / values) @ vectors.T  # (m, d): H^-1 c(x)",
             "    c = c  # (m, d): H^-1 c(x)",
             ("tests/unit/test_surrogate.py::test_the_locating_score_is_the_drop_in_the_minimisers_variance_from_one_more_observation",)),
    Mutation("locate-score-without-the-noise", "agents/quadgp.py",
             "return np.sum(c**2, axis=1) / (var + model.noise_variance)",
             "return np.sum(c**2, axis=1) / np.maximum(var, 1e-300)",
             ("tests/unit/test_surrogate.py::test_the_locating_score_is_the_drop_in_the_minimisers_variance_from_one_more_observation",)),
    Mutation("gradient-covariance-without-the-data", "agents/surrogate.py",
             "covariance = prior - W.T @ self.kernel.gradient(u, self.X_)",
             "covariance = prior",
             ("tests/unit/test_surrogate.py::test_the_gradient_covariance_is_the_derivative_of_the_posterior_covariance",)),
    Mutation("matern-slope-of-the-squared-exponential", "agents/surrogate.py",
             "return self.variance * (5.0 / 3.0) * (1.0 + K) * np.exp(-K)",
             "return self.variance * (5.0 / 3.0) * np.exp(-K)",
             ("tests/unit/test_surrogate.py::test_kernel_derivatives_match_finite_differences",
              "tests/unit/test_surrogate.py::test_likelihood_matches_scikit_learn_and_its_gradient_matches_finite_differences")),
    Mutation("quadratic-kernel-about-the-origin", "agents/surrogate.py",
             "return self.offset**2 + (np.atleast_2d(A) - 0.5) @ (np.atleast_2d(B) - 0.5).T",
             "return self.offset**2 + np.atleast_2d(A) @ np.atleast_2d(B).T",
             ("tests/unit/test_surrogate.py::test_likelihood_matches_scikit_learn_and_its_gradient_matches_finite_differences",)),
    Mutation("hessian-of-the-squared-exponential-without-its-diagonal", "agents/surrogate.py",
             "return (W.T * weights) @ W - np.sum(weights) * np.diag(1.0 / self.length_scale**2)",
             "return (W.T * weights) @ W",
             ("tests/unit/test_surrogate.py::test_kernel_derivatives_match_finite_differences",)),
    Mutation("append-keeps-the-old-weights", "agents/surrogate.py",
             "self.n + 1, L\n            self.alpha_ = cho_solve((L, True), z)",
             "self.n + 1, L\n            self.alpha_ = np.r_[self.alpha_, 0.0]",
             ("tests/unit/test_surrogate.py::test_append_gives_the_posterior_of_a_refit_with_the_hyperparameters_kept",)),
    Mutation("safety-model-length-scale-not-halved", "agents/safety.py",
             "kernel = Matern52(1.0, UnitBox.length(length_scale), AMPLITUDE_BOUNDS, tuple(UnitBox.length(ls_bounds)))",
             "kernel = Matern52(1.0, length_scale, AMPLITUDE_BOUNDS, tuple(UnitBox.length(ls_bounds)))",
             ("tests/unit/test_gpucb_box.py::test_the_kernels_length_scale_is_the_papers_in_normalised_coordinates",
              "tests/unit/test_safeopt.py", "tests/unit/test_safe_learners.py")),
    Mutation("quadgp-starts-from-the-best-of-all-data", "agents/quadgp.py",
             "starts = [U[int(np.argmin(y))], self._to_unit(self.estimate_)]",
             "starts = [self.U_[int(np.argmin(self.y_))], self._to_unit(self.estimate_)]",
             ("tests/unit/test_quadgp.py::test_with_a_window_the_inner_minimisation_starts_from_the_windows_best_point",)),
    Mutation("final-e-from-the-first-columns-of-z", "iac_gym/envs/core.py",
             '"final_e": fin[..., out],',
             '"final_e": fin[..., :len(out)],',
             ("tests/integration/test_vocabulary.py::test_generic_output_errors_are_each_joints_angle_error_on_the_recorded_trajectory",)),
    Mutation("projection-upper-face-only", "iac_gym/engine/kernel.py",
             "mv[k] = 0.0 if (v >= high[k] and acc > 0.0) or (v <= low[k] and acc < 0.0) else 1.0",
             "mv[k] = 0.0 if v >= high[k] and acc > 0.0 else 1.0",
             ("tests/integration/test_adaptation.py::test_projection_holds_the_estimate_on_either_face_at_no_extra_cost",)),
    Mutation("hold-interval-one-over-the-rate", "iac_gym/validate.py",
             "control_dt = t_final / intervals",
             "control_dt = 1.0 / rate",
             ("tests/integration/test_realism.py::test_a_rate_that_does_not_divide_t_final_holds_for_t_final_over_the_rounded_count",)),
    # Bounded work per trial and per step.
    Mutation("default-budget-ignores-hold-intervals", "iac_gym/validate.py",
             "return min(MAX_STEPS_LIMIT, DEFAULT_MAX_STEPS + hold_intervals)",
             "return DEFAULT_MAX_STEPS",
             ("tests/integration/test_bounded_work.py",)),
    Mutation("adapting-trial-always-records", "iac_gym/engine/trials.py",
             "options, rec = self.options(noise_std, measurement_rate, record), self._records(y0.shape[1], record)",
             "options, rec = self.options(noise_std, measurement_rate, True), self._records(y0.shape[1], True)",
             ("tests/integration/test_bounded_work.py",)),
    Mutation("record-room-unchecked", "iac_gym/engine/trials.py",
             "        if size > MAX_RECORD_BYTES:",
             "        if size > 1000 * MAX_RECORD_BYTES:",
             ("tests/integration/test_bounded_work.py",)),
    Mutation("truth-box-width-unchecked", "iac_gym/validate.py",
             "    if not np.all(np.isfinite(width)):",
             "    if False:",
             ("tests/integration/test_error_contract.py",)),
    Mutation("reference-accepts-strings", "iac_gym/reference.py",
             'arr = real_array("reference coefficients", coeffs)',
             'arr = np.asarray(coeffs, dtype=np.float64)',
             ("tests/integration/test_error_contract.py",)),
    # The learners as Optuna samplers, and the lab's command line.
    Mutation("sampler-tells-a-point-not-asked", "agents/optuna.py",
             "        if not np.array_equal(x, asked.astype(np.float64)):\n            return False",
             "        if False:\n            return False",
             ("tests/unit/test_optuna_sampler.py",)),
    Mutation("sampler-ignores-running-trials", "agents/optuna.py",
             "running, trial.number) if running",
             "running, trial.number) if False",
             ("tests/unit/test_optuna_sampler.py::test_running_trials_are_hallucinated_so_concurrent_trials_get_distinct_points",)),
    Mutation("sampler-running-trials-do-not-defer", "agents/optuna.py",
             "            if trial.number > number:",
             "            if False:",
             ("tests/unit/test_optuna_sampler.py::test_two_trials_sampled_at_once_do_not_both_step_aside",)),
    Mutation("sampler-cache-kept-out-of-order", "agents/optuna.py",
             " or [t.number for t in complete[:len(chain.fed)]] != chain.fed:",
             ":",
             ("tests/unit/test_optuna_sampler.py::test_trials_completed_out_of_order_give_the_cached_learner_a_fresh_one_would_have",)),
    Mutation("sampler-always-minimises", "agents/optuna.py",
             "sign = -1.0 if study.direction == StudyDirection.MINIMIZE else 1.0",
             "sign = -1.0",
             ("tests/unit/test_optuna_sampler.py::test_maximising_the_negated_cost_asks_the_same_points",)),
    Mutation("sampler-fallback-in-process-state", "agents/optuna.py",
             "return RandomSampler(seed=int(seed)).sample_independent(",
             "return RandomSampler().sample_independent(",
             ("tests/unit/test_optuna_sampler.py::test_the_fallback_holds_no_state_outside_the_storage",)),
    # Plausible bugs in the newest code that no behaviour test caught: each now has a test of its own.
    Mutation("safe-expander-index-without-chunk-offset", "agents/safety.py",
             "first = start + int(np.argmax(hits))",
             "first = int(np.argmax(hits))",
             ("tests/unit/test_safeopt.py::test_the_expanders_match_a_refit_with_the_optimistic_observation",)),
    Mutation("sampler-liar-is-the-best-value", "agents/optuna.py",
             "chain.worst = reward if chain.worst is None else min(chain.worst, reward)",
             "chain.worst = reward if chain.worst is None else max(chain.worst, reward)",
             ("tests/unit/test_optuna_sampler.py::"
              "test_a_trial_sampled_beside_a_running_one_gets_the_point_after_the_worst_value_so_far",)),
    Mutation("sampler-fed-in-completion-order", "agents/optuna.py",
             "                          key=lambda t: t.number)\n        key = (id(study._storage)",
             "                          key=lambda t: t.datetime_complete)\n        key = (id(study._storage)",
             ("tests/unit/test_optuna_sampler.py::"
              "test_running_trials_completing_in_reverse_order_are_both_told_in_number_order",)),
    Mutation("diverged-noisy-trial-reports-j-noiseless", "iac_gym/envs/core.py",
             'present["J_noiseless"] = ~diverged',
             'present["J_noiseless"] = everywhere',
             ("tests/integration/test_env_api.py::test_a_diverged_noisy_trial_reports_no_noiseless_cost",)),
    Mutation("lab-ask-never-gives-a-trial-back", "agents/study.py",
             "    if running and not args.concurrent:  #",
             "    if False:  #",
             ("tests/unit/test_study_cli.py::test_the_loop_proposes_the_points_of_agents_run_and_gives_back_an_untold_trial",)),
    Mutation("lab-tell-not-idempotent", "agents/study.py",
             "    if trial.state == TrialState.COMPLETE and not args.fail:",
             "    if False:",
             ("tests/unit/test_study_cli.py::test_a_tell_retried_after_a_crash_is_a_no_op_and_another_value_is_refused",)),
    Mutation("crba-parallel-axis-sign", "iac_gym/systems/_tree_dynamics.py",
             "s[op + 1] += hx + m * px",
             "s[op + 1] += hx - m * px",
             ("tests/unit/test_rigid_body.py::test_shipped_robots_agree_with_pinocchio_at_random_states",)),
    Mutation("rnea-gyroscopic-moment-dropped", "iac_gym/systems/_tree_dynamics.py",
             "s[o + _S_F] = n1 + c1x + c2x",
             "s[o + _S_F] = n1 + c2x",
             ("tests/unit/test_rigid_body.py::test_a_random_branching_tree_of_12_joints_agrees_with_pinocchio",)),
    Mutation("rnea-gravity-upside-down", "iac_gym/systems/_tree_dynamics.py",
             "_motion_from_parent(s, o + _S_R, 0.0, 0.0, 0.0, -gx, -gy, -gz)",
             "_motion_from_parent(s, o + _S_R, 0.0, 0.0, 0.0, gx, gy, gz)",
             ("tests/unit/test_rigid_body.py::test_shipped_robots_agree_with_pinocchio_at_random_states",)),
    Mutation("b-not-solved-through-H", "iac_gym/systems/_tree_dynamics.py",
             "    lu_solve(LU, piv, nle)",
             "    pass",
             ("tests/unit/test_rigid_body.py::test_the_class_form_is_pinocchio_dynamics",)),
    Mutation("velocity-regressor-sign", "iac_gym/systems/_tree_dynamics.py",
             "            Q[k] = -xi[2 * j + 1]",
             "            Q[k] = xi[2 * j + 1]",
             ("tests/unit/test_rigid_body.py::test_the_class_form_is_pinocchio_dynamics",)),
    Mutation("locked-joints-not-locked", "iac_gym/systems/rigid_body.py",
             "        if ids:",
             "        if False:",
             ("tests/unit/test_rigid_body.py::test_a_urdf_with_continuous_prismatic_fixed_and_locked_joints",)),
]


def repository_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=ROOT,
                         capture_output=True, check=True)
    return [f for f in out.stdout.decode().split("\0") if f and (ROOT / f).is_file()]


def copy_repository(dest: Path) -> None:
    for rel in repository_files():
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, target)


def run_pytest(copy: Path, tests: tuple[str, ...]) -> tuple[int, str, float]:
    env = dict(os.environ, PYTHONPATH=str(copy), IAC_GYM_KERNEL_DIR=str(copy / ".kernels"),
               PYTHONDONTWRITEBYTECODE="1")
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                         cwd=copy, env=env, capture_output=True, text=True)
    return out.returncode, out.stdout + out.stderr, time.perf_counter() - t0


def first_failure(output: str) -> str:
    for line in output.splitlines():
        if line.startswith(("FAILED ", "ERROR ")):
            return line[:160]
    return output.strip().splitlines()[-1][:160] if output.strip() else ""


def apply(copy: Path, m: Mutation) -> str | None:
    """Write the mutant into the copy; returns the original text of the file, or None if stale."""
    path = copy / m.file
    if not path.exists():
        return None
    text = path.read_text()
    if text.count(m.original) != 1 or m.original == m.replacement:
        return None
    path.write_text(text.replace(m.original, m.replacement))
    return text


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    parser.add_argument("--only", nargs="+", metavar="NAME", help="run only these mutations")
    parser.add_argument("--no-baseline", action="store_true", help="skip the run of the tests on unmutated code")
    args = parser.parse_args()
    chosen = MUTATIONS
    if args.only:
        unknown = set(args.only) - {m.name for m in MUTATIONS}
        if unknown:
            parser.error(f"unknown mutations {sorted(unknown)}; see --list")
        chosen = [m for m in MUTATIONS if m.name in args.only]
    if args.list:
        for m in chosen:
            print(f"{m.name:34s} {m.file}: {m.original!r} -> {m.replacement!r}\n{'':34s} tests: {' '.join(m.tests)}")
        return 0
    results = []
    with tempfile.TemporaryDirectory(prefix="iac_gym_mutants_") as tmp:
        copy = Path(tmp)
        copy_repository(copy)
        if not args.no_baseline:
            tests = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
            code, output, seconds = run_pytest(copy, tests)
            print(f"baseline: the {len(tests)} test selections on unmutated code: "
                  f"{'pass' if code == 0 else 'FAIL'} ({seconds:.0f} s)", flush=True)
            if code != 0:
                print(output[-3000:])
                return 2
        for m in chosen:
            original = apply(copy, m)
            if original is None:
                results.append((m, "ERROR", f"original text not found exactly once in {m.file} (stale entry?)", 0.0))
            else:
                try:
                    code, output, seconds = run_pytest(copy, m.tests)
                finally:
                    (copy / m.file).write_text(original)
                verdict = {0: "SURVIVED", 1: "caught"}.get(code, "ERROR")
                detail = first_failure(output) if code != 0 else "all selected tests pass"
                if verdict == "ERROR":
                    detail = f"pytest exit code {code}: {detail}"
                results.append((m, verdict, detail, seconds))
            m_, verdict, detail, seconds = results[-1]
            print(f"{verdict:8s} {m.name:34s} {seconds:6.0f} s  {detail}", flush=True)
    survived = [m.name for m, v, _, _ in results if v == "SURVIVED"]
    errors = [m.name for m, v, _, _ in results if v == "ERROR"]
    caught = len(results) - len(survived) - len(errors)
    print(f"\n{caught} of {len(results)} mutations caught; survived: {survived or 'none'}; errors: {errors or 'none'}")
    return 2 if errors else 1 if survived else 0


if __name__ == "__main__":
    sys.exit(main())
