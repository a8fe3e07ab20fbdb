"""Train PPO on Quadcopter-v0 with Ray RLlib, on the env's native vector env.

    pip install -e '.[rllib]'
    python examples/rllib_ppo.py --iterations 100                 # prints one line per iteration
    python examples/rllib_ppo.py --iterations 1 --env-runners 0   # a quick check, sampling in this process

Two settings matter, both in :func:`build_config`:

- The env is named ``"quadcopter_env:Quadcopter-v0"``: remote env runners are fresh processes that never
  imported ``quadcopter_env``, so the plain id is not registered there; the module prefix imports it.
- ``gym_env_vectorize_mode="vector_entry_point"`` makes each env runner build one
  :class:`~quadcopter_env.envs.vector_env.QuadcopterVectorEnv` for all its envs (one compiled kernel steps them),
  instead of RLlib's default of a Python ``SyncVectorEnv`` of single envs. RLlib's env runner assumes
  Gymnasium's next-step autoreset: it records the observation returned with ``terminated`` or ``truncated``
  as the episode's last and starts the next episode one step later. The env's ``autoreset_mode`` is
  therefore passed explicitly as ``AutoresetMode.NEXT_STEP``; with same-step autoreset RLlib would record the
  next episode's first observation as the last observation of every ended episode, silently.

:func:`count_terminal_observations` (an ``on_episode_end`` callback) counts the terminated episodes and those
whose last observation is past a termination limit, as the test of this example checks.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

import gymnasium as gym
import numpy as np

ENV_ID = "quadcopter_env:Quadcopter-v0"


def past_limits(obs: np.ndarray, env_kwargs: dict[str, Any] | None = None) -> bool:
    """Whether an observation lies past one of the default task's termination limits (tilt, volume, ground)."""
    from quadcopter_env.tasks.hover import HoverTask

    task = HoverTask(**{k: v for k, v in (env_kwargs or {}).items() if k in HoverTask.__dataclass_fields__})
    a, b = float(obs[0]), float(obs[1])
    tilt = math.acos(max(-1.0, min(1.0, math.cos(a) * math.cos(b))))
    error = np.asarray(obs[6:9], dtype=np.float64)
    ground = task.target_N[2] + error[2] <= task.ground_z_m
    return bool(tilt > task.max_tilt_rad or np.any(np.abs(error) > task.flight_half_width_m) or ground)


def count_terminal_observations(*, episode: Any, metrics_logger: Any = None, **_: Any) -> None:
    """RLlib ``on_episode_end`` callback: count terminated episodes and those whose last observation shows it."""
    if metrics_logger is None or not episode.is_terminated:
        return
    metrics_logger.log_value("terminated_episodes", 1, reduce="sum")
    shows_crash = past_limits(episode.get_observations(-1))
    metrics_logger.log_value("terminated_last_obs_past_limits", int(shows_crash), reduce="sum")


def build_config(
    env_runners: int = 1,
    envs_per_runner: int = 64,
    train_batch_size: int = 16_384,
    minibatch_size: int = 4_096,
    num_epochs: int = 10,
    seed: int = 0,
    env_kwargs: dict[str, Any] | None = None,
) -> Any:
    """RLlib's PPO config for Quadcopter-v0 on its native vector env, with next-step autoreset."""
    from ray.rllib.algorithms.ppo import PPOConfig

    env_config = {**(env_kwargs or {}), "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}
    return (
        PPOConfig()
        .environment(ENV_ID, env_config=env_config)
        .env_runners(
            num_env_runners=env_runners,
            num_envs_per_env_runner=envs_per_runner,
            gym_env_vectorize_mode="vector_entry_point",
            # A fresh env runner process loads (or, on first use, compiles) the env's kernels before its
            # first sample: more than RLlib's default 60 s on a busy machine.
            sample_timeout_s=600.0,
        )
        .training(
            train_batch_size_per_learner=train_batch_size,
            minibatch_size=minibatch_size,
            num_epochs=num_epochs,
            gamma=0.99,
            lambda_=0.95,
            lr=3e-4,
        )
        .callbacks(on_episode_end=count_terminal_observations)
        .debugging(seed=seed)
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--iterations", type=int, default=100, help="training iterations (default 100)")
    parser.add_argument("--env-runners", type=int, default=1, help="remote env runners; 0 samples in this process")
    parser.add_argument("--envs-per-runner", type=int, default=64, help="vehicles per env runner's vector env")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.iterations < 1 or args.env_runners < 0 or args.envs_per_runner < 1:
        parser.error("--iterations and --envs-per-runner must be >= 1, --env-runners >= 0")

    import ray

    ray.init(include_dashboard=False, log_to_driver=False)
    algo = build_config(args.env_runners, args.envs_per_runner, seed=args.seed).build_algo()
    try:
        for i in range(1, args.iterations + 1):
            runners = algo.train().get("env_runners", {})
            print(
                f"iteration {i}: env steps {int(runners.get('num_env_steps_sampled_lifetime', 0)):,}, "
                f"episode return mean {runners.get('episode_return_mean', float('nan')):.1f}, "
                f"episode length mean {runners.get('episode_len_mean', float('nan')):.0f}",
                flush=True,
            )
    finally:
        algo.stop()
        ray.shutdown()


if __name__ == "__main__":
    main()
