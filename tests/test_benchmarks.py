"""Benchmark scripts on tiny budgets: their figures are consistent, not fast (benchmarks are never timed tests)."""

from __future__ import annotations

import json
import math

import pytest

from agents.config import CONFIG_DIR, apply_overrides, load_config
from benchmarks.train_profile import PARTS, flop_per_env_step, format_report, profile_training
from benchmarks.train_time import main as train_time_main
from benchmarks.train_time import ratios

#: A few thousand env steps of the cf2x recipe: two rollouts of 32 x 64 steps, an evaluation at the end.
TINY_CF2X = ["n_envs=32", "n_steps=64", "batch_size=1024", "n_timesteps=4096", "eval_freq=4096"]


def test_the_flop_count_of_a_tiny_network_is_the_hand_count():
    # 3 -> 2 -> 1 for actor and critic: 3*2 + 2*1 = 8 multiply-adds each, 16 forward per sample. Backward: the
    # gradients of the inputs and of the weights, 2 * 16, less the first layers' input gradients (3*2 each): 20.
    # Per env step: 1 forward in the rollout, 2 epochs of forward and backward: 16 + 2 * 36 = 88 multiply-adds.
    flop = flop_per_env_step([3, 2, 1], [3, 2, 1], n_epochs=2)
    assert flop["forward_macs_per_sample"] == 16
    assert flop["backward_macs_per_sample"] == 20
    assert flop["rollout_flop"] == 32
    assert flop["update_flop"] == 144
    assert flop["total_flop"] == 176


@pytest.mark.slow
def test_the_training_profile_adds_up_to_the_whole(capsys):
    torch = pytest.importorskip("torch")
    config = apply_overrides(load_config(CONFIG_DIR / "ppo_hover_cf2x.yaml"), TINY_CF2X)
    report = profile_training(config, env_seconds=0.05)
    threads = torch.get_num_threads()

    assert report["env_steps"] == 4096 and report["torch_threads"] == threads == 1
    parts = {p["key"]: p for p in report["parts"]}
    assert list(parts) == [key for key, _, _ in PARTS] + ["other"]
    # The parts and the remainder are the whole, PPO.learn's wall clock; so are the groups.
    whole = report["whole_seconds"]
    assert whole > 0 and report["whole_cpu_seconds"] > 0
    assert math.isclose(sum(p["seconds"] for p in parts.values()), whole, rel_tol=1e-9)
    assert math.isclose(sum(report["groups"].values()), whole, rel_tol=1e-9)
    assert math.isclose(sum(p["share"] for p in parts.values()), 1.0, rel_tol=1e-9)
    # Every part ran (SB3's logging too: once per rollout); the remainder is PPO.learn's own loop, a sliver.
    assert all(p["seconds"] > 0 and p["calls"] > 0 for p in parts.values()), parts
    assert parts["evaluation"]["calls"] == 1 and parts["checkpoint"]["calls"] == 1
    assert parts["kernel"]["calls"] == 2 * 64 and parts["rollout_forward"]["calls"] == 2 * 64
    assert parts["optimizer_step"]["calls"] == parts["backward"]["calls"] == 2 * 10 * 2  # updates x epochs x batches
    assert parts["other"]["share"] < 0.05
    assert all(rate > 0 for rate in report["env_steps_per_s"].values())
    # Each sample went once through the policy in the rollout and once per epoch in the update.
    passes = report["sample_passes_per_env_step"]["measured"]
    assert passes["rollout_forward"] == 1.0 and passes["update_forward"] == 10.0
    assert 0 < passes["rollout_values"] < 1
    # The recipe's 85-64-64 networks: 9,792 + 9,600 forward multiply-adds per sample.
    assert report["networks"] == {"actor": [85, 64, 64, 4], "critic": [85, 64, 64, 1], "n_epochs": 10}
    flop = report["flop_per_env_step"]
    assert flop["forward_macs_per_sample"] == 85 * 64 + 64 * 64 + 64 * 4 + 85 * 64 + 64 * 64 + 64
    assert flop["total_flop"] == 2 * (11 * 19_392 + 10 * (2 * 19_392 - 2 * 85 * 64))
    assert report["update_gflop_per_s"] > 0

    table = format_report(report, "header")
    assert all(f"| {p['what']} | {p['seconds']:.2f} |" in table for p in parts.values())
    assert "| **whole: `PPO.learn`** |" in table


def test_the_side_by_side_ratios_are_the_first_recipes_medians_over_the_others():
    first = {"config": "a.yaml", "median_train_seconds_to_criterion": 90.0, "median_env_steps_to_criterion": 1.8e6}
    other = {"config": "b.yaml", "median_train_seconds_to_criterion": 30.0, "median_env_steps_to_criterion": 6e5}
    never = {"config": "c.yaml", "median_train_seconds_to_criterion": None, "median_env_steps_to_criterion": None}
    assert ratios(first, other) == {
        "config": "b.yaml",
        "against": "a.yaml",
        "seconds_to_criterion_first_over_this": 3.0,
        "env_steps_to_criterion_first_over_this": 3.0,
    }
    assert ratios(first, never)["seconds_to_criterion_first_over_this"] is None  # no criterion met: no ratio


@pytest.mark.slow
def test_the_side_by_side_run_names_its_configs_and_gives_one_ratio_per_later_config(monkeypatch, capsys):
    configs = ["configs/ppo_hover_cf2x.yaml", "configs/ppo_hover_cf2x_fast.yaml"]  # relative, as a user types them
    sets = [item for override in TINY_CF2X for item in ("--set", override)]
    argv = ["train_time.py", "--seeds", "0", "--config", *configs, *sets, "--suite", "nominal"]
    monkeypatch.setattr("sys.argv", argv)
    train_time_main()
    output = json.loads(capsys.readouterr().out)

    assert output["command"].startswith(f"python benchmarks/train_time.py --seeds 0 --config {' '.join(configs)} ")
    assert [recipe["config"] for recipe in output["recipes"]] == configs
    for recipe in output["recipes"]:
        (run,) = recipe["runs"]
        assert list(run["suite_successes"]) == ["nominal"] and 0 <= run["suite_successes"]["nominal"] <= 100
    (ratio,) = output["ratios_to_first"]
    assert ratio["config"] == configs[1] and ratio["against"] == configs[0]


def test_the_thrown_starts_report_is_the_union_of_the_controllers_and_the_suites_true_starts(capsys):
    from benchmarks.thrown_starts import main as thrown_starts_main

    report = thrown_starts_main(["lqr_lag", "geometric", "--episodes", "20"])
    assert json.loads(capsys.readouterr().out) == report
    first, second = report["controllers"]
    assert first["recovered_by_some_so_far"] == first["successes"]
    assert max(first["successes"], second["successes"]) <= second["recovered_by_some_so_far"] <= 20
    assert len(report["recovered_by_none"]) == 20 - second["recovered_by_some_so_far"]
    assert len(report["failed_by_first"]) == 20 - first["successes"] > 0
    none = {row["episode"] for row in report["recovered_by_none"]}
    assert none <= {row["episode"] for row in report["failed_by_first"]}
    for row in report["failed_by_first"]:  # the thrown suite's starts: 1.5 +- 0.5 m, tilt up to 90 degrees
        assert 1.0 <= row["height_m"] <= 2.0 and 0 <= row["tilt_deg"] <= 90.0 and row["ended"]


def test_the_first_use_benchmark_takes_every_shipped_composition_and_refuses_another_in_one_line(capsys):
    from benchmarks.first_use import ACTIONS, TASKS, parse_args

    assert parse_args([]).pairs == [(t, a) for t in TASKS for a in ACTIONS]
    assert parse_args(["--compositions", "track/ctbr"]).pairs == [("track", "ctbr")]
    for bad in ("track", "track/thrust", "fly/ctbr", "a/b/c"):
        with pytest.raises(SystemExit):
            parse_args(["--compositions", bad])
        assert "--compositions takes TASK/ACTION" in capsys.readouterr().err
