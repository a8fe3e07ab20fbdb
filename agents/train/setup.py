"""What PPO trains on and with, built from a validated config: the seeds and stop threshold checked, the SB3
VecEnv, the PPO model and its learning-rate schedule, and the model being trained as a controller."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from agents.cli import import_task_modules, unknown_task_hint
from agents.evaluate.suites import all_suites, criterion_for
from agents.hover_policy import policy_arguments
from agents.policies import Controller
from agents.schedule import LearningRateSchedule
from agents.train.mixed_starts import check_mixed_starts, make_training_vec_env, part_env_kwargs
from quadcopter_env.envs.env import EnvSettings
from quadcopter_env.envs.sb3 import make_sb3_vec_env
from quadcopter_env.tasks.criteria import EVAL_SEED, MAX_SUITE_EPISODES, VALIDATION_SEED

#: PPO keyword arguments taken from the config as they are.
PPO_KEYS = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range", "ent_coef", "vf_coef")


def check_seed(seed: int, n_envs: int, eval_episodes: int) -> None:
    """Training envs are seeded ``seed .. seed + n_envs - 1``: keep them clear of the evaluation seeds (the
    periodic evaluation's and every registered suite's)."""
    ranges = {
        "EVAL_SEED": (EVAL_SEED, EVAL_SEED + MAX_SUITE_EPISODES),
        "VALIDATION_SEED": (VALIDATION_SEED, VALIDATION_SEED + max(100, eval_episodes)),
        **{f"{name} suite": (s.seed, s.seed + MAX_SUITE_EPISODES) for name, s in all_suites().items()},
    }
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    for name, (lo, hi) in ranges.items():
        if seed < hi and lo < seed + n_envs:
            raise ValueError(
                f"training seed {seed} seeds envs {seed}..{seed + n_envs - 1}, which overlaps the {name} "
                f"episodes {lo}..{hi - 1}: choose a seed below {EVAL_SEED - n_envs}"
            )


def check_config(config: Mapping[str, Any]) -> None:
    """Fail before training on what only shows at run time: the env keywords, seeds and stop threshold."""
    import_task_modules(config.get("imports", []), "--import/imports")
    try:
        EnvSettings.from_kwargs(**config["env"])
    except ValueError as err:
        raise ValueError(f"{err}{unknown_task_hint(config['env'])}{reward_weights_hint(config['env'])}") from None
    check_mixed_starts(config)
    check_seed(int(config.get("seed", 0)), config["n_envs"], config.get("eval_episodes", 100))
    stop_successes(config)


def reward_weights_hint(env: Mapping[str, Any]) -> str:
    """The fix to add when the env's ``reward_weights`` name terms its task lacks (a config of another task with
    ``--set env.task``): the task's default weights, or a shipped config of the task (``""``: they are its own)."""
    from agents.evaluate.suites import task_training_hint
    from quadcopter_env.registration import DEFAULT_TASK, TASKS

    weights, task = env.get("reward_weights"), env.get("task", DEFAULT_TASK)
    component = TASKS.get(task) if isinstance(task, str) else None
    if not isinstance(weights, Mapping) or component is None or set(weights) <= set(component.REWARD_TERMS):
        return ""
    return (
        f": the config's reward_weights are another task's; --set env.reward_weights=null gives task {task!r} its "
        f"default weights, or {task_training_hint(task, env)}"
    )


def stop_successes(config: Mapping[str, Any]) -> int:
    """Successes of a periodic evaluation at which ``--stop-at-criterion`` stops (``stop_successes``).

    At least what the criterion asks (95 of 100). A margin above it pays: the first evaluation to reach 95
    was partly lucky in its 100 start states, and the stopped policy must hover on fresh ones too.
    """
    episodes = int(config.get("eval_episodes", 100))
    required = criterion_for(config.get("env", {})).required_successes(episodes)
    value = int(config.get("stop_successes", required))
    if not required <= value <= episodes:
        raise ValueError(
            f"stop_successes must lie between the criterion's {required} and eval_episodes ({episodes}), got {value}"
        )
    return value


def make_training_env(config: Mapping[str, Any], seed: int) -> Any:
    """The SB3 VecEnv PPO trains on: the native vector env, a monitor, and ``VecNormalize``. Its kernels are
    compiled (or loaded) here, before the training clock starts (:func:`compile_step`)."""
    compile_step(config)
    venv = VecMonitor(make_training_vec_env(config, seed))
    normalize = {"norm_obs": False, "norm_reward": False, **config.get("normalize", {})}
    return VecNormalize(venv, gamma=config.get("gamma", 0.99), **normalize)


def compile_step(config: Mapping[str, Any]) -> None:
    """Compile the training env's kernels (or load them from the cache) on a throwaway env of the same size and
    keywords, reset and stepped once: a first run of a new env composition then spends its compile time here,
    not in the training clock, and the env PPO trains on is untouched."""
    for kwargs in part_env_kwargs(config):
        env = make_sb3_vec_env(config["n_envs"], seed=0, **kwargs)
        env.reset()
        env.step(np.zeros((config["n_envs"], *env.action_space.shape), dtype=np.float32))
        env.close()


def build_model(config: Mapping[str, Any], venv: Any, seed: int) -> Any:
    """A new PPO model for ``venv`` from a validated config."""
    initial_action = EnvSettings.from_kwargs(**config["env"]).hover_action  # the actuator's own
    policy, policy_kwargs = policy_arguments(config, initial_action)
    return PPO(
        policy,
        venv,
        learning_rate=learning_rate_schedule(config),
        max_grad_norm=config.get("max_grad_norm", 0.5),
        policy_kwargs=policy_kwargs,
        seed=seed,
        device="cpu",
        verbose=0,
        **{k: config[k] for k in PPO_KEYS if k in config},
    )


def learning_rate_schedule(config: Mapping[str, Any]) -> LearningRateSchedule:
    return LearningRateSchedule(float(config["learning_rate"]), config.get("learning_rate_schedule", "constant"))


def live_controller(model: Any, venv: Any) -> Controller:
    """The model being trained as a deterministic controller (observations normalised as in training)."""

    def act(obs: np.ndarray) -> np.ndarray:
        if venv.norm_obs:
            obs = venv.normalize_obs(obs)
        actions, _ = model.predict(obs, deterministic=True)
        return np.clip(actions, -1.0, 1.0)

    return act
