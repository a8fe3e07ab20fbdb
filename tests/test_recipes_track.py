"""The shipped tracking recipes, each trained once here as its header runs it (seed 0, ``--stop-at-criterion``,
its own budget), judged on the held-out ``track`` suite; and the final table of a track run.

The trainings are in one file so that each is made once (pytest's workers take a file each).
"""

from __future__ import annotations

import json

import pytest
import torch

from agents.config import CONFIG_DIR, apply_overrides, load_config
from agents.evaluate import SUITES, TrackingCriterion, TrackingEvaluation, evaluate_controller, suite_env_kwargs
from agents.policies import load_controller
from agents.train import final_evaluation, train, train_once
from tests.run_helpers import NOTEBOOK_RUNS

pytestmark = pytest.mark.slow

RECIPES = ("ppo_track_cf2x", "ppo_track_cf2x_ctbr")


@pytest.fixture(scope="module", params=RECIPES)
def recipe(request, tmp_path_factory):
    """``(name, summary)`` of a tracking recipe trained as its header runs it."""
    torch.set_num_threads(1)
    name = request.param
    root = tmp_path_factory.mktemp(name)
    summary = train(load_config(CONFIG_DIR / f"{name}.yaml"), output_dir=root, config_name=name, stop_at_criterion=True)
    return name, summary


def test_a_tracking_recipe_stops_at_the_tracking_criterion_and_tracks_the_held_out_suite(recipe):
    """Its periodic evaluations judge the tracking criterion, it stops at one with all 100 passing before its
    budget, and the stopped policy tracks the held-out ``track`` suite's figure eight (the bound, 90, leaves
    room for other CPUs' floating point; the headers have the figures measured for seeds 0-2)."""
    name, summary = recipe
    assert summary.status == "stopped_at_criterion", summary.evaluations[-3:]
    assert summary.stop_timesteps < load_config(CONFIG_DIR / f"{name}.yaml")["n_timesteps"]
    assert all("ss_error_rms_mean_m" in e for e in summary.evaluations)
    policy, own = load_controller(summary.run_dir)
    suite = SUITES["track"]
    result = evaluate_controller(policy, suite_env_kwargs(suite, own), seed=suite.seed, criterion=TrackingCriterion())
    assert isinstance(result, TrackingEvaluation)
    assert result.successes >= 90 and result.ss_error_rms_mean_m < 0.1, result
    written = json.loads((summary.run_dir / "metrics.json").read_text())["training"]
    assert written["stop_timesteps"] == summary.stop_timesteps


def test_a_track_runs_final_table_flies_the_geometric_baseline_on_the_tracking_criterion(recipe):
    """The final evaluation of a track run (the table ``agents.train`` prints) judges the policy and the
    geometric baseline on the tracking criterion."""
    name, summary = recipe
    env_kwargs = load_config(CONFIG_DIR / f"{name}.yaml")["env"]
    results = final_evaluation(summary.run_dir, env_kwargs)
    assert [r.name for r in results] == ["ppo", "geometric"]
    assert all(isinstance(r, TrackingEvaluation) for r in results)
    assert results[1].passed, results[1]


@pytest.fixture(scope="module")
def robust_recipe():
    """The look-ahead recipe trained whole, as its header runs it (seed 0), with notebook 06's fewer periodic
    evaluations (which leave training unchanged): the notebook's run, trained once for both."""
    torch.set_num_threads(1)
    name = "ppo_track_cf2x_robust"
    config = apply_overrides(load_config(CONFIG_DIR / f"{name}.yaml"), ["eval_freq=1966080"])
    return train_once(config, output_dir=NOTEBOOK_RUNS, run_name="notebook-track", config_name=name)


@pytest.mark.parametrize(("suite_name", "successes", "rms_m"), [("track_robust", 45, 0.04), ("track_fast", 44, 0.07)])
def test_the_lookahead_recipe_tracks_the_held_out_robust_and_fast_suites(robust_recipe, suite_name, successes, rms_m):
    """The policy passes held-out episodes of ``track_robust`` (under the geometric baseline's 39.1 mm RMS) and
    of ``track_fast``, which the geometric baseline does not survive: 50 each, bounds below the header's 100/100
    and 98/100 at 28.7 and 48.5 mm for seed 0, with room for other CPUs' floating point."""
    assert robust_recipe.status == "finished", robust_recipe.status
    policy, own = load_controller(robust_recipe.run_dir)
    assert own["reference_lookahead"] == 10
    suite = SUITES[suite_name]
    result = evaluate_controller(
        policy, suite_env_kwargs(suite, own), episodes=50, seed=suite.seed, criterion=TrackingCriterion()
    )
    assert result.successes >= successes and result.ss_error_rms_mean_m < rms_m, result
