"""Training: the shipped config learns to hover; configs, run folders, resume, Ctrl-C and determinism."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

import agents.train.callbacks as callbacks_module
import agents.train.run as train_module
from agents.config import DEFAULT_CONFIG, apply_overrides, load_config, validate_config
from agents.evaluate import EVAL_SEED, VALIDATION_SEED
from agents.files import atomic_write_text
from agents.policies import load_controller
from agents.schedule import LearningRateSchedule
from agents.train import build_model, check_seed, main, make_training_env, stop_successes, train
from quadcopter_env.physics.params import CONFIG_DIR, PRESETS
from quadcopter_env.tasks.hover import RewardWeights, hover_action

ROOT = Path(__file__).resolve().parent.parent
CRAZYFLIE = PRESETS["crazyflie"]
HOVER_ACTION = hover_action(CRAZYFLIE.omega_hover, CRAZYFLIE.omega_min, CRAZYFLIE.omega_max)
#: A few seconds of everything the trainer does: two rollouts, evaluations of 10 short episodes.
TINY = [
    "n_envs=16",
    "n_steps=64",
    "batch_size=256",
    "n_epochs=2",
    "n_timesteps=2048",
    "eval_freq=1024",
    "eval_episodes=10",
    "stop_successes=10",
    "env.episode_seconds=5.0",
]


def tiny_config(*extra: str) -> dict:
    return apply_overrides(load_config(), [*TINY, *extra])


def tiny_argv(tmp_path, *extra: str) -> list[str]:
    sets = [arg for item in TINY for arg in ("--set", item)]
    return [*sets, "--output-dir", str(tmp_path), "--no-progress-bar", *extra]


# ----------------------------------------------------------------------------------------------------
# The learning test


@pytest.mark.slow
def test_the_cf2x_recipe_command_runs_to_its_end_final_evaluation_included(tmp_path):
    """The README's robust recipe as a user runs it, on a budget of one rollout: it trains, saves, and its final
    table flies the policy, LQR and balanced on the recipe's own env (whose observation has the integral)."""
    recipe = load_config(CONFIG_DIR / "ppo_hover_cf2x.yaml")
    rollout = recipe["n_envs"] * recipe["n_steps"]
    assert recipe["env"]["position_error_integral"] and recipe["eval_freq"] > rollout  # no periodic evaluation
    command = ["-m", "agents.train", "--config", "configs/ppo_hover_cf2x.yaml", "--set", f"n_timesteps={rollout}"]
    run = tmp_path / "cf2x"
    done = subprocess.run(
        [sys.executable, *command, "--output-dir", str(tmp_path), "--run-name", run.name],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    for name in ("ppo", "lqr", "balanced"):
        assert re.search(rf"^{name}\s+\d+/100", done.stdout, re.MULTILINE), done.stdout
    assert done.stdout.rstrip().endswith(f"run folder: {run}")
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["training"]["status"] == "finished" and metrics["training"]["num_timesteps"] == rollout
    results = metrics["evaluation"]["results"]
    assert set(results) == {"ppo", "lqr", "balanced"}
    assert {(r["episodes"], r["seed"]) for r in results.values()} == {(100, EVAL_SEED)}


# ----------------------------------------------------------------------------------------------------
# Config


def test_shipped_config_trains_with_the_env_defaults():
    config = load_config(DEFAULT_CONFIG)
    assert config["env"] == {}  # so the env's default reward weights are the ones training uses
    assert config["policy"] == "HoverPolicy" and config["policy_kwargs"]["initial_action"] == "hover"
    assert config["n_timesteps"] % (config["n_envs"] * config["n_steps"]) < config["n_envs"] * config["n_steps"]
    assert config["eval_freq"] % (config["n_envs"] * config["n_steps"]) == 0  # evaluations end rollouts
    assert RewardWeights().position == 1.0


@pytest.mark.parametrize(
    ("items", "match"),
    [
        (["n_env=64"], r"unknown key 'n_env'.*known keys: env_id, env, seed, n_envs"),
        (["n_envs=many"], r"'n_envs' in .* must be int, got 'many'"),
        (["learning_rate=5e-3"], r"write exponents with a dot, e.g. 2.0e-3"),
        (["n_steps=0"], r"'n_steps' .* must be a positive integer"),
        (["policy_kwargs.log_std=-1.0"], r"unknown key\(s\) \['log_std'\] in policy_kwargs"),
        (["policy_kwargs.activation_fn=sigmoid"], r"activation_fn .* must be one of tanh, relu, elu"),
        (["learning_rate_schedule=cosine"], r"learning_rate_schedule .* must be one of constant, linear"),
        (["env_id=CartPole-v1"], r"env_id .* must be 'Quadcopter-v0'"),
        (["n_envs"], r"--set takes KEY=VALUE"),
        (["seed.x=1"], r"'seed' is not a mapping"),
    ],
)
def test_bad_config_values_name_the_key_and_the_fix(items, match):
    with pytest.raises(ValueError, match=match):
        apply_overrides(load_config(), items)


def test_overrides_reach_nested_values_and_keep_the_rest():
    base = load_config()
    config = apply_overrides(base, ["policy_kwargs.log_std_init=-2.0", "env.episode_seconds=5.0", "n_envs=64"])
    assert config["policy_kwargs"]["log_std_init"] == -2.0
    assert config["policy_kwargs"]["net_arch"] == base["policy_kwargs"]["net_arch"]
    assert config["env"] == {"episode_seconds": 5.0} and config["n_envs"] == 64
    assert base["n_envs"] == 128  # the original is untouched


def test_a_config_file_with_an_unknown_key_names_the_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({**load_config(), "n_epoch": 3}))
    with pytest.raises(ValueError, match=rf"unknown key 'n_epoch' in {re.escape(str(path))}"):
        load_config(path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_config(tmp_path / "missing.yaml")


def test_learning_rate_schedules_anneal_as_named():
    assert LearningRateSchedule(1e-3)(0.25) == 1e-3
    assert LearningRateSchedule(1e-3, "linear")(0.25) == pytest.approx(2.5e-4)
    assert LearningRateSchedule(1e-3, "quadratic")(0.5) == pytest.approx(2.5e-4)
    assert LearningRateSchedule(1e-3, "quadratic")(0.0) == 0.0
    with pytest.raises(ValueError, match="positive"):
        LearningRateSchedule(0.0)


def test_training_seeds_stay_clear_of_the_evaluation_seeds():
    check_seed(0, 128, 100)
    check_seed(EVAL_SEED - 128, 128, 100)
    for seed in (EVAL_SEED - 100, EVAL_SEED + 50, VALIDATION_SEED - 1):
        with pytest.raises(ValueError, match=r"overlaps the .*_SEED episodes"):
            check_seed(seed, 128, 100)
    with pytest.raises(ValueError, match="seed must be >= 0"):
        check_seed(-1, 128, 100)


def test_stop_successes_lies_between_the_criterion_and_the_episodes():
    assert stop_successes(load_config()) == 100
    assert stop_successes(validate_config({**load_config(), "stop_successes": 95})) == 95
    for bad in (94, 101):
        with pytest.raises(ValueError, match="stop_successes must lie between the criterion's 95"):
            stop_successes(validate_config({**load_config(), "stop_successes": bad}))


# ----------------------------------------------------------------------------------------------------
# Policy, determinism and files


def test_hover_policy_starts_at_the_hover_action_with_one_std_for_all_motors():
    torch.set_num_threads(1)
    config = tiny_config()
    venv = make_training_env(config, seed=0)
    model = build_model(config, venv, seed=0)
    policy = model.policy
    np.testing.assert_array_equal(policy.action_net.bias.detach().numpy(), np.float32(HOVER_ACTION))
    assert policy.log_std.shape == (1,) and policy.log_std.item() == config["policy_kwargs"]["log_std_init"]
    actions, _ = model.predict(np.zeros((8, 12), dtype=np.float32), deterministic=True)
    np.testing.assert_allclose(actions, HOVER_ACTION, atol=0.05)
    optimized = {id(p) for group in policy.optimizer.param_groups for p in group["params"]}
    assert optimized == {id(p) for p in policy.parameters()}  # the replaced log_std is trained too
    venv.close()


def test_same_seed_same_policy_bit_for_bit_and_another_seed_differs(tmp_path):
    def parameters(seed: int, name: str) -> dict:
        summary = train(tiny_config(f"seed={seed}"), output_dir=tmp_path, run_name=name)
        controller, _ = load_controller(summary.run_dir)
        return {k: v.clone() for k, v in controller.model.policy.state_dict().items()}

    a, b, c = parameters(5, "a"), parameters(5, "b"), parameters(6, "c")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)


def test_periodic_evaluations_leave_training_unchanged(tmp_path):
    """Evaluating (and checkpointing) every rollout trains the same policy, bit for bit, as evaluating never."""

    def parameters(eval_freq: int, name: str) -> dict:
        summary = train(tiny_config(f"eval_freq={eval_freq}"), output_dir=tmp_path, run_name=name)
        assert len(summary.evaluations) == 2048 // eval_freq
        controller, _ = load_controller(summary.run_dir)
        return {k: v.clone() for k, v in controller.model.policy.state_dict().items()}

    every, never = parameters(1024, "every"), parameters(1_000_000, "never")
    assert all(torch.equal(every[k], never[k]) for k in every)


def residual_config(k: int) -> dict:
    """The tiny config with a ``residual_history`` policy over an action history of ``k``."""
    config = load_config()
    config["policy_kwargs"].pop("initial_action")
    return apply_overrides(config, [*TINY, f"env.action_history={k}", f"policy_kwargs.residual_history={k}"])


def test_residual_history_policy_adds_its_output_to_the_mean_of_the_action_history():
    torch.set_num_threads(1)
    k = 3
    config = residual_config(k)
    venv = make_training_env(config, seed=0)
    model = build_model(config, venv, seed=0)
    policy = model.policy
    np.testing.assert_array_equal(policy.action_net.bias.detach().numpy(), 0.0)  # the change starts at zero
    with torch.no_grad():
        policy.action_net.bias += torch.tensor([0.1, -0.2, 0.3, -0.4])  # a network output that is not zero
    obs = np.random.default_rng(0).uniform(-0.5, 0.5, (64, 12 + 4 * k)).astype(np.float32)
    base = obs[:, 12:].reshape(64, k, 4).mean(axis=1)
    with torch.no_grad():
        net = policy.action_net(policy.mlp_extractor.forward_actor(torch.as_tensor(obs))).numpy()
        value = policy.predict_values(torch.as_tensor(obs)).numpy()
        actions, values, log_prob = policy(torch.as_tensor(obs))
        values_again, log_prob_again, _ = policy.evaluate_actions(torch.as_tensor(obs), actions)
    predicted, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(predicted, np.clip(base + net, -1, 1), atol=1e-6)
    np.testing.assert_allclose(values.numpy(), value, rtol=1e-6)
    np.testing.assert_allclose(values_again.numpy(), value, rtol=1e-6)
    np.testing.assert_allclose(log_prob_again.numpy(), log_prob.numpy(), rtol=1e-6)  # PPO's ratio starts at 1
    # At rest, with the history constant and the network's output zero, the command stays: integral action.
    with torch.no_grad():
        policy.action_net.weight.zero_()
        policy.action_net.bias.zero_()
    rest = np.tile(np.float32([0.1, 0.2, 0.3, 0.4]), (8, k))
    at_rest = np.concatenate([obs[:8, :12], rest], axis=1)
    np.testing.assert_allclose(model.predict(at_rest, deterministic=True)[0], rest[:, :4], atol=1e-6)
    venv.close()


@pytest.mark.parametrize(
    ("items", "match"),
    [
        (["policy_kwargs.residual_history=4"], r"is 4, but env.action_history is 0: set both to the same count"),
        (["env.action_history=4", "policy_kwargs.residual_history=4", "normalize.norm_obs=true"], r"norm_obs: false"),
        (["env.action_history=4", "policy_kwargs.residual_history=4"], r"leave out policy_kwargs.initial_action"),
        (["env.action_history=4", "policy_kwargs.residual_history=-1"], r"a count of actions >= 0"),
    ],
)
def test_residual_history_needs_the_raw_action_history(items, match):
    with pytest.raises(ValueError, match=match):
        apply_overrides(load_config(), items)


def test_main_writes_a_complete_run_folder_and_prints_ppo_lqr_and_balanced(tmp_path, capsys):
    summary = main(tiny_argv(tmp_path, "--run-name", "tiny", "--seed", "2"))
    out = capsys.readouterr().out
    run = tmp_path / "tiny"
    assert summary.run_dir == run and summary.status == "finished"
    assert {p.name for p in run.iterdir()} >= {
        "model.zip",
        "vecnormalize.pkl",
        "config.yaml",
        "command.txt",
        "metrics.json",
        "progress.csv",
    }
    assert not [p for p in run.iterdir() if p.name.startswith(".")]  # no temporary files left behind
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config == tiny_config("seed=2")
    assert (run / "command.txt").read_text().startswith("python -m agents.train --set n_envs=16")
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["training"]["num_timesteps"] == summary.num_timesteps >= 2048
    assert len(metrics["training"]["evaluations"]) == 2  # at 1024 and 2048 env steps
    assert 0 < metrics["training"]["rollout_seconds"] < metrics["training"]["train_seconds"]  # the rest: updates
    assert re.search(r"s collecting rollouts, [\d.]+ s in PPO updates", out)
    assert set(metrics["evaluation"]["results"]) == {"ppo", "lqr", "balanced"}
    for name in ("ppo", "lqr", "balanced"):
        assert re.search(rf"^{name}\s+\d+/100", out, re.MULTILINE)
    controller, env_kwargs = load_controller(run)
    assert env_kwargs == {"episode_seconds": 5.0}
    actions = controller(np.zeros((3, 12), dtype=np.float32))
    assert actions.shape == (3, 4) and np.all(np.abs(actions) <= 1.0)


def test_the_start_line_and_the_progress_bar_count_the_whole_rollouts_ppo_trains(tmp_path, monkeypatch, capsys):
    bars = []

    class RecordedBar(train_module.RolloutProgressBar):
        def _on_training_end(self) -> None:
            bars.append((self.pbar.n, self.pbar.total))
            super()._on_training_end()

    monkeypatch.setattr(train_module, "RolloutProgressBar", RecordedBar)
    argv = tiny_argv(tmp_path, "--run-name", "p", "--set", "n_timesteps=1500", "--progress-bar", "--no-eval")
    summary = main(argv)
    assert summary.num_timesteps == 2048  # two rollouts of 16 envs x 64 steps
    line = f"training {tmp_path / 'p'} for 2,048 env steps (16 envs, seed 0): the budget's 1,500 rounded up to whole "
    assert line + "rollouts of 16 envs x 64 steps, which PPO collects before each update" in capsys.readouterr().out
    assert bars == [(2048, 2048)]


def test_resume_continues_the_run_to_its_new_budget(tmp_path, capsys):
    first = main(tiny_argv(tmp_path, "--run-name", "r", "--no-eval"))
    second = main(["--resume", str(first.run_dir), "--set", "n_timesteps=4096", "--no-eval", "--no-progress-bar"])
    assert second.run_dir == first.run_dir and second.resumes == 1 and second.status == "finished"
    assert second.num_timesteps >= 4096 > first.num_timesteps
    assert second.train_seconds > first.train_seconds
    assert [e["timesteps"] for e in second.evaluations] == [1024, 2048, 3072, 4096]
    commands = (first.run_dir / "command.txt").read_text().splitlines()
    assert len(commands) == 2 and "--resume" in commands[1]
    assert yaml.safe_load((first.run_dir / "config.yaml").read_text())["n_timesteps"] == 4096


def test_ctrl_c_saves_the_latest_model_and_exits_with_130(tmp_path, monkeypatch, capsys):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(callbacks_module, "evaluate_controller", interrupt)  # Ctrl-C at the first evaluation
    with pytest.raises(SystemExit) as exit_info:
        main(tiny_argv(tmp_path, "--run-name", "c"))
    assert exit_info.value.code == 130
    err = capsys.readouterr().err
    assert f"python -m agents.train --resume {tmp_path / 'c'}" in err
    metrics = json.loads((tmp_path / "c" / "metrics.json").read_text())
    assert metrics["training"]["status"] == "interrupted" and metrics["training"]["num_timesteps"] == 1024
    controller, _ = load_controller(tmp_path / "c")
    assert controller(np.zeros((1, 12), dtype=np.float32)).shape == (1, 4)


def test_ctrl_c_in_the_final_evaluation_says_how_to_evaluate_the_trained_run(tmp_path, monkeypatch, capsys):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(train_module, "final_evaluation", interrupt)
    with pytest.raises(SystemExit) as exit_info:
        main(tiny_argv(tmp_path, "--run-name", "e"))
    assert exit_info.value.code == 130
    run = tmp_path / "e"
    assert capsys.readouterr().err.splitlines() == [
        f"stopped by SIGINT after 2,048 env steps (training is complete; the final evaluation was not written): "
        f"saved {run / 'model.zip'}; evaluate it with: python -m agents.evaluate {run} lqr balanced"
    ]
    assert json.loads((run / "metrics.json").read_text())["training"]["status"] == "finished"


def test_atomic_write_keeps_the_old_file_when_writing_fails(tmp_path):
    from agents.files import atomic_write

    path = atomic_write_text(tmp_path / "config.yaml", "old\n")

    def failing(tmp):
        tmp.write_text("half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, failing)
    assert path.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["config.yaml"]


def test_train_with_replay_writes_it_into_the_run_and_prints_the_viewer_command(tmp_path, capsys):
    import shlex
    import sys

    summary = main(tiny_argv(tmp_path, "--replay"))
    replay = summary.run_dir / "replay.rrd"
    line = next(line for line in capsys.readouterr().out.splitlines() if line.startswith(f"wrote {replay}"))
    assert shlex.split(line.split(": open it with ", 1)[1]) == [sys.executable, "-m", "rerun", str(replay)]
    assert replay.stat().st_size > 0
