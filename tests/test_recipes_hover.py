"""The shipped hover recipes, each trained once here (its module fixture) on the budget its test states, judged on
held-out suite seeds; their exported C and ONNX policies fly as the torch policy does.

Every training of the hover recipes is in this file, so that each is made once: pytest's workers take a file
each (``--dist loadfile``), and a fixture shared by several files would train once per worker.
"""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest
import torch

import agents.train as train_cli
from agents.config import CONFIG_DIR, apply_overrides, load_config
from agents.evaluate import EVAL_SEED, ROBUST_SEED, SUITES, evaluate_controller, judge, rollout, suite_env_kwargs
from agents.export import CPolicyController, OnnxPolicyController, main, record_observations
from agents.policies import load_controller
from agents.train import train, train_once
from tests.run_helpers import NOTEBOOK_RUNS

pytestmark = pytest.mark.slow

#: The bounded budget of the cf2x recipe here (env steps).
CF2X_TEST_TIMESTEPS = 1_048_576


@pytest.fixture(scope="module")
def shipped(tmp_path_factory):
    """The README's recipe as its command runs it with ``--stop-at-criterion``: the summary and what it printed."""
    root = tmp_path_factory.mktemp("hover")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        summary = train_cli.main(["--seed", "0", "--stop-at-criterion", "--output-dir", str(root), "--no-progress-bar"])
    return summary, out.getvalue()


@pytest.fixture(scope="module")
def cf2x_recipe_run(tmp_path_factory):
    """``configs/ppo_hover_cf2x.yaml`` trained for :data:`CF2X_TEST_TIMESTEPS` steps, seed 0; its run folder."""
    torch.set_num_threads(1)
    config = apply_overrides(
        load_config(CONFIG_DIR / "ppo_hover_cf2x.yaml"),
        [f"n_timesteps={CF2X_TEST_TIMESTEPS}", f"eval_freq={CF2X_TEST_TIMESTEPS}"],
    )
    root = tmp_path_factory.mktemp("cf2x")
    return train(config, output_dir=root, run_name="ppo_hover_cf2x", config_name="ppo_hover_cf2x").run_dir


def _recipe_as_its_header_runs_it(tmp_path_factory, name: str, stop_at_criterion: bool = True):
    """``configs/<name>.yaml`` as its header runs it (seed 0, its own budget, ``--stop-at-criterion`` or not)."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp(name)
    config = load_config(CONFIG_DIR / f"{name}.yaml")
    return train(config, output_dir=root, config_name=name, stop_at_criterion=stop_at_criterion)


@pytest.fixture(scope="module")
def fast_recipe_summary():
    """The fast recipe as its header runs it (seed 0, ``--stop-at-criterion``): notebook 05's run, trained once for
    both (:func:`agents.train.train_once`)."""
    torch.set_num_threads(1)
    name = "ppo_hover_cf2x_fast"
    config = load_config(CONFIG_DIR / f"{name}.yaml")
    return train_once(
        config, output_dir=NOTEBOOK_RUNS, run_name="notebook-cf2x", config_name=name, stop_at_criterion=True
    )


@pytest.fixture(scope="module")
def ctbr_recipe_summary(tmp_path_factory):
    return _recipe_as_its_header_runs_it(tmp_path_factory, "ppo_hover_cf2x_ctbr", stop_at_criterion=False)


def _stops_and_hovers_the_held_out_suites(summary, name: str) -> None:
    """Stopped at a periodic evaluation with all 100 passing, before the budget, and the stopped policy hovers
    the held-out robust and nominal cf2x suites (the bound, 90, leaves room for other CPUs' floating point)."""
    assert summary.status == "stopped_at_criterion", summary.evaluations[-3:]
    assert (
        summary.criterion_timesteps <= summary.stop_timesteps < load_config(CONFIG_DIR / f"{name}.yaml")["n_timesteps"]
    )
    policy, own = load_controller(summary.run_dir)
    for suite in ("robust", "nominal"):
        result = evaluate_controller(policy, suite_env_kwargs(SUITES[suite], own), seed=SUITES[suite].seed)
        assert result.successes >= 90, (suite, result)


# ----------------------------------------------------------------------------------------------------
# Learning


def test_shipped_config_learns_to_hover_from_a_fixed_seed(shipped):
    """The README's recipe with --stop-at-criterion: it stops at the criterion and passes on fresh seeds."""
    summary, out = shipped
    assert summary.status == "stopped_at_criterion", out
    assert summary.criterion_met and summary.num_timesteps <= load_config()["n_timesteps"]
    assert "hover criterion first met after" in out
    fresh = json.loads((summary.run_dir / "metrics.json").read_text())["evaluation"]["results"]
    assert fresh["ppo"]["seed"] == EVAL_SEED  # seeds neither training nor its evaluations used
    assert fresh["ppo"]["successes"] >= 95 and fresh["ppo"]["passed"], out
    assert fresh["lqr"]["passed"] and not fresh["balanced"]["passed"]


def test_the_cf2x_recipe_learns_on_the_robust_suite(cf2x_recipe_run):
    """A bounded budget (a sixth of the recipe's) already hovers most of the robust suite's episodes.

    Measured: 79/100 (the whole budget: 95-99/100 over seeds 0-2); 11/100 before the recipe observed the
    position error integral. The bound leaves room for other CPUs' floating point.
    """
    policy, own = load_controller(cf2x_recipe_run)
    kwargs = suite_env_kwargs(SUITES["robust"], own)
    ppo = evaluate_controller(policy, kwargs, seed=ROBUST_SEED)
    balanced, _ = load_controller("balanced", kwargs)  # the open-loop hover command falls within about a second
    hover = evaluate_controller(balanced, kwargs, seed=ROBUST_SEED)
    assert ppo.mean_return > 1.5 * hover.mean_return, (ppo, hover)
    assert ppo.successes >= 50, ppo


def test_the_fast_cf2x_recipe_stops_at_the_criterion_and_flies_the_held_out_suites(fast_recipe_summary):
    """configs/ppo_hover_cf2x_fast.yaml as its header runs it. Measured on the AMD EPYC: stopped after
    1,114,112 env steps, robust 97/100, nominal 98/100."""
    _stops_and_hovers_the_held_out_suites(fast_recipe_summary, "ppo_hover_cf2x_fast")


def test_the_ctbr_recipe_meets_the_criterion_halfway_and_flies_the_held_out_suites(ctbr_recipe_summary):
    """configs/ppo_hover_cf2x_ctbr.yaml as its header runs it (its whole budget). Measured on the AMD EPYC: the
    criterion first met after 491,520 of 1,048,576 env steps, robust 100/100, nominal 100/100."""
    summary = ctbr_recipe_summary
    assert summary.status == "finished" and summary.criterion_met, summary.evaluations[-3:]
    assert summary.criterion_timesteps <= 786_432, summary.evaluations
    policy, own = load_controller(summary.run_dir)
    assert own["action"] == "ctbr"
    for suite in ("robust", "nominal"):
        result = evaluate_controller(policy, suite_env_kwargs(SUITES[suite], own), seed=SUITES[suite].seed)
        assert result.successes >= 90, (suite, result)


# ----------------------------------------------------------------------------------------------------
# The exported policies fly


def test_the_c_policy_flies_the_hover_criterion_as_the_torch_policy_does(shipped, tmp_path):
    run_dir = shipped[0].run_dir
    main([str(run_dir), "--format", "c", "--output", str(tmp_path), "--no-check"])
    c_policy = CPolicyController(tmp_path / "policy.h")
    torch_policy, env_kwargs = load_controller(run_dir)
    obs = record_observations(torch_policy, env_kwargs, episodes=20, steps=50, seed=11)
    np.testing.assert_allclose(c_policy(obs), torch_policy(obs), rtol=0, atol=1e-5)
    torch_result = evaluate_controller(torch_policy, env_kwargs, name="torch")
    c_result = evaluate_controller(c_policy, env_kwargs, name="c")
    assert torch_result.passed, torch_result  # a policy that hovers, so the comparison means something
    assert c_result.successes == torch_result.successes
    np.testing.assert_array_equal(c_result.success, torch_result.success)
    assert c_result.ss_error_mean_m == pytest.approx(torch_result.ss_error_mean_m, abs=1e-5)


def test_the_c_policy_flies_the_robust_suite_as_the_torch_policy_does(cf2x_recipe_run, tmp_path):
    main([str(cf2x_recipe_run), "--format", "c", "--output", str(tmp_path), "--no-check"])
    c_policy = CPolicyController(tmp_path / "policy.h")
    torch_policy, own = load_controller(cf2x_recipe_run)
    env_kwargs = suite_env_kwargs(SUITES["robust"], own)
    torch_run = rollout(torch_policy, env_kwargs, 100, ROBUST_SEED)
    c_run = rollout(c_policy, env_kwargs, 100, ROBUST_SEED)
    torch_result, c_result = judge(torch_run, seed=ROBUST_SEED), judge(c_run, seed=ROBUST_SEED)
    assert torch_result.mean_return > 0, torch_result
    assert c_result.successes == torch_result.successes
    np.testing.assert_array_equal(c_result.success, torch_result.success)
    np.testing.assert_array_equal(c_run.steps_flown, torch_run.steps_flown)
    np.testing.assert_allclose(c_run.error_m, torch_run.error_m, rtol=0, atol=1e-4)


@pytest.mark.parametrize("fmt", ["c", "onnx"])
@pytest.mark.parametrize("recipe", ["fast_recipe_summary", "ctbr_recipe_summary"])
def test_the_fast_recipes_exported_policy_flies_the_robust_suite_as_the_torch_policy_does(
    fmt, recipe, request, tmp_path
):
    """The fast recipes' policies (a residual on the mean of 8 past actions; motor speeds, and thrust + body
    rates) exported to C and to ONNX fly the held-out robust suite episode for episode as the torch policy does."""
    if fmt == "onnx":
        pytest.importorskip("onnxruntime")
    run_dir = request.getfixturevalue(recipe).run_dir
    main([str(run_dir), "--format", fmt, "--output", str(tmp_path), "--no-check"])
    if fmt == "c":
        exported = CPolicyController(tmp_path / "policy.h")
    else:
        exported = OnnxPolicyController(tmp_path / "policy.onnx")
    torch_policy, own = load_controller(run_dir)
    suite = SUITES["robust"]
    env_kwargs = suite_env_kwargs(suite, own)
    torch_run = rollout(torch_policy, env_kwargs, 100, suite.seed)
    exported_run = rollout(exported, env_kwargs, 100, suite.seed)
    torch_result, exported_result = judge(torch_run, seed=suite.seed), judge(exported_run, seed=suite.seed)
    assert torch_result.successes >= 90, torch_result  # a policy that hovers, so the comparison means something
    assert exported_result.successes == torch_result.successes
    np.testing.assert_array_equal(exported_run.steps_flown, torch_run.steps_flown)
    np.testing.assert_allclose(exported_run.error_m, torch_run.error_m, rtol=0, atol=1e-4)
