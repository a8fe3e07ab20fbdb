"""Ray RLlib on the native vector env: the example's config records the real terminal observations.

Needs the ``rllib`` extra (``make setup`` installs it); skipped where Ray is absent. One small iteration: RLlib's
start-up takes most of this test's time.
"""

from __future__ import annotations

import signal

import gymnasium as gym
import numpy as np
import pytest

import quadcopter_env  # noqa: F401  (registers Quadcopter-v0)
from examples.rllib_ppo import past_limits


def test_past_limits_tells_a_crashed_last_observation_from_a_start():
    env = gym.make("Quadcopter-v0")
    obs, _ = env.reset(seed=0)
    assert not past_limits(obs)
    terminated = False
    while not terminated:
        obs, _, terminated, truncated, info = env.step(np.full(4, -1.0, dtype=np.float32))  # motors off: it falls
        assert not truncated
    assert info["termination"] == "ground" and past_limits(obs)


def test_one_rllib_iteration_records_each_crash_in_the_last_observation():
    ray = pytest.importorskip("ray")
    pytest.importorskip("ray.rllib")
    from examples.rllib_ppo import build_config

    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        config = build_config(
            env_runners=0, envs_per_runner=16, train_batch_size=2048, minibatch_size=1024, num_epochs=1
        )
        algo = config.build_algo()
        try:
            runners = algo.train()["env_runners"]
        finally:
            algo.stop()
    finally:
        ray.shutdown()
        for sig, handler in handlers.items():  # ray.init installs its own; later tests need the defaults
            signal.signal(sig, handler)
    # The untrained policy crashes within a few dozen steps: many terminated episodes in 2048 env steps.
    assert runners["terminated_episodes"] >= 20
    assert runners["terminated_last_obs_past_limits"] == runners["terminated_episodes"]
