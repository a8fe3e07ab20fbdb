"""The thrown recipe (configs/ppo_hover_cf2x_thrown.yaml), trained once here as its header runs it and judged on
the held-out ``thrown``, ``robust`` and nominal suites; its exported C and ONNX policies recover as it does.

Its own file, so that pytest's workers (``--dist loadfile``) train it beside the other hover recipes; notebook 05
flies the same run (one training for both, whichever comes first).
"""

from __future__ import annotations

import pytest
import torch

from agents.config import CONFIG_DIR, load_config
from agents.evaluate import SUITES, evaluate_controller, judge, rollout, suite_env_kwargs
from agents.export import CPolicyController, OnnxPolicyController, main
from agents.policies import load_controller
from agents.train import train_once
from tests.run_helpers import NOTEBOOK_RUNS

pytestmark = pytest.mark.slow
NAME = "ppo_hover_cf2x_thrown"


@pytest.fixture(scope="module")
def thrown_recipe_summary():
    """``configs/ppo_hover_cf2x_thrown.yaml`` as its header runs it: seed 0, its whole budget; the run notebook 05
    trains, trained once for both (:func:`agents.train.train_once`)."""
    torch.set_num_threads(1)
    config = load_config(CONFIG_DIR / f"{NAME}.yaml")
    return train_once(config, output_dir=NOTEBOOK_RUNS, run_name="notebook-cf2x-thrown", config_name=NAME)


def test_the_thrown_recipe_recovers_from_a_throw_and_still_hovers_the_robust_and_nominal_suites(
    thrown_recipe_summary,
):
    """One policy for every hover suite. Measured on the AMD EPYC (seed 0): thrown 99/100, robust 100/100, nominal
    100/100; the bound, 90, leaves room for other CPUs' floating point."""
    summary = thrown_recipe_summary
    assert summary.status == "finished", summary.evaluations[-3:]
    policy, own = load_controller(summary.run_dir)
    assert own["observation"] == "rotation_matrix"
    for suite in ("thrown", "robust", "nominal"):
        result = evaluate_controller(policy, suite_env_kwargs(SUITES[suite], own), seed=SUITES[suite].seed)
        assert result.successes >= 90, (suite, result)


@pytest.mark.parametrize("fmt", ["c", "onnx"])
def test_the_thrown_recipes_exported_policy_recovers_as_the_torch_policy_does(fmt, thrown_recipe_summary, tmp_path):
    """The heading frame computed by the C header and the ONNX graph: the held-out thrown suite, episode for
    episode, as the torch policy flies it."""
    if fmt == "onnx":
        pytest.importorskip("onnxruntime")
    run_dir = thrown_recipe_summary.run_dir
    main([str(run_dir), "--format", fmt, "--output", str(tmp_path), "--no-check"])
    exported = (
        CPolicyController(tmp_path / "policy.h") if fmt == "c" else OnnxPolicyController(tmp_path / "policy.onnx")
    )
    torch_policy, own = load_controller(run_dir)
    suite = SUITES["thrown"]
    env_kwargs = suite_env_kwargs(suite, own)
    torch_run, exported_run = (
        rollout(torch_policy, env_kwargs, 100, suite.seed),
        rollout(exported, env_kwargs, 100, suite.seed),
    )
    torch_result, exported_result = judge(torch_run, seed=suite.seed), judge(exported_run, seed=suite.seed)
    assert torch_result.successes >= 90, torch_result  # a policy that recovers, so the comparison means something
    assert exported_result.successes == torch_result.successes
    assert (exported_run.steps_flown == torch_run.steps_flown).all()
    # A tumbling recovery grows float32 rounding more than a hover does (measured: 1.8e-4 m, robust 3e-6 m).
    assert abs(exported_run.error_m - torch_run.error_m).max() <= 1e-3
