"""The SB3 adapter: SB3's VecEnv protocol over the native vector env, checked against DummyVecEnv."""

from __future__ import annotations

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecMonitor, VecNormalize
from vector_helpers import SHORT, N, wild_actions

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.envs.sb3 import QuadcopterSB3VecEnv, make_sb3_vec_env
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv


def test_equals_dummy_vec_env_over_single_envs_including_bootstrapping_keys():
    adapter = make_sb3_vec_env(N, seed=11, **SHORT)
    dummy = DummyVecEnv([lambda: gym.make("Quadcopter-v0", **SHORT) for _ in range(N)])
    dummy.seed(11)
    assert np.array_equal(adapter.reset(), dummy.reset())
    crashes = timeouts = 0
    for actions in wild_actions(150):
        obs, rewards, dones, infos = adapter.step(actions)
        d_obs, d_rewards, d_dones, d_infos = dummy.step(actions)
        assert np.array_equal(obs, d_obs) and obs.dtype == d_obs.dtype
        assert np.array_equal(rewards, d_rewards) and rewards.dtype == d_rewards.dtype
        assert np.array_equal(dones, d_dones)
        for info, d_info in zip(infos, d_infos, strict=True):
            assert ("terminal_observation" in info) == ("terminal_observation" in d_info)
            if "terminal_observation" in info:
                assert np.array_equal(info["terminal_observation"], d_info["terminal_observation"])
                assert info["TimeLimit.truncated"] == d_info["TimeLimit.truncated"]
                timeouts += info["TimeLimit.truncated"]
                crashes += not info["TimeLimit.truncated"]
    assert crashes > 0 and timeouts > 0


def test_step_returns_sb3_shapes_and_keys_only_where_episodes_end():
    """The checks of SB3's check_env that apply to a VecEnv: spaces, dtypes, shapes, reset/step contract."""
    env = make_sb3_vec_env(N, seed=0, **SHORT)
    assert env.num_envs == N
    assert env.observation_space == gym.make("Quadcopter-v0").observation_space
    assert (
        env.action_space.dtype == np.float32
        and np.all(env.action_space.low == -1)
        and np.all(env.action_space.high == 1)
    )
    obs = env.reset()
    assert obs.shape == (N, 12) and obs.dtype == np.float32
    assert all(env.observation_space.contains(row) for row in obs)
    ended = 0
    for actions in wild_actions(60, seed=1):
        obs, rewards, dones, infos = env.step(actions)
        assert obs.shape == (N, 12) and obs.dtype == np.float32 and np.all(np.isfinite(obs))
        assert rewards.shape == (N,) and rewards.dtype == np.float32
        assert dones.shape == (N,) and dones.dtype == bool
        assert isinstance(infos, list) and len(infos) == N
        for done, info in zip(dones, infos, strict=True):
            if done:
                ended += 1
                terminal = info["terminal_observation"]
                assert terminal.shape == (12,) and env.observation_space.contains(terminal)
                assert isinstance(info["TimeLimit.truncated"], bool)
                # Only time-outs bootstrap; a crash is a true end.
                assert info["TimeLimit.truncated"] == (info["termination"] == "")
            else:
                assert info == {}
    assert ended > N


def test_seed_reset_and_options():
    env = QuadcopterSB3VecEnv(3)
    assert env.seed(4) == [4, 5, 6]
    first = env.reset()
    single = [gym.make("Quadcopter-v0").reset(seed=4 + i)[0] for i in range(3)]
    assert np.array_equal(first, np.stack(single))
    assert not np.array_equal(env.reset(), first)  # seeds apply to one reset; then the generators run on
    env.set_options({"position": [0.0, 0.0, 1.2]})
    env.reset()
    assert np.allclose(env.vector_env.states[:, 2], 1.2)
    env.set_options([{"position": [0.0, 0.0, 1.2]}, {}, {}])
    with pytest.raises(ValueError, match="same reset options"):
        env.reset()


def test_attributes_and_methods_of_the_one_vector_env():
    env = make_sb3_vec_env(3, seed=0)
    env.reset()
    assert env.get_attr("render_mode") == [None, None, None]
    assert env.get_attr("max_episode_steps", indices=[1]) == [1000]
    seeds = env.get_attr("np_random_seed")
    assert seeds == [0, 1, 2]
    assert env.get_attr("np_random", indices=2)[0] is env.vector_env.np_random[2]
    assert env.has_attr("params") and not env.has_attr("no_such_attribute")
    env.set_attr("max_episode_steps", 5)
    assert env.vector_env.max_episode_steps == 5
    with pytest.raises(ValueError, match="indices=None"):
        env.set_attr("max_episode_steps", 5, indices=[0])
    assert env.env_method("render") == [None, None, None]
    with pytest.raises(ValueError, match="indices=None"):
        env.env_method("render", indices=1)
    assert env.env_is_wrapped(gym.wrappers.TimeLimit) == [False, False, False]


def test_works_under_vec_monitor_and_vec_check_nan():
    env = VecMonitor(VecCheckNan(make_sb3_vec_env(N, seed=0, **SHORT), raise_exception=True))
    env.reset()
    episodes = 0
    for actions in wild_actions(60, seed=2):
        _, _, dones, infos = env.step(actions)
        for done, info in zip(dones, infos, strict=True):
            if done:
                episodes += 1
                assert set(info["episode"]) >= {"r", "l", "t"} and info["episode"]["l"] >= 1
    assert episodes > N


def test_vec_normalize_normalises_the_terminal_observation():
    norm = VecNormalize(make_sb3_vec_env(N, seed=0, **SHORT))
    raw = make_sb3_vec_env(N, seed=0, **SHORT)  # the same episodes, unnormalised
    norm.reset()
    raw.reset()
    checked = 0
    for actions in wild_actions(40, seed=3):
        _, _, dones, infos = norm.step(actions)
        _, _, _, raw_infos = raw.step(actions)
        for done, info, raw_info in zip(dones, infos, raw_infos, strict=True):
            if done:
                checked += 1
                expected = norm.normalize_obs(raw_info["terminal_observation"])
                assert np.array_equal(info["terminal_observation"], expected)
                assert not np.array_equal(expected, raw_info["terminal_observation"])
    assert checked > 0


def test_from_vector_env_needs_a_same_step_quadcopter_vector_env():
    venv = QuadcopterVectorEnv(2, autoreset_mode=AutoresetMode.SAME_STEP, **SHORT)
    env = QuadcopterSB3VecEnv.from_vector_env(venv, seed=3)
    assert env.vector_env is venv and env.reset().shape == (2, 12)
    with pytest.raises(ValueError, match="SAME_STEP"):
        QuadcopterSB3VecEnv.from_vector_env(QuadcopterVectorEnv(2))  # the default: Gymnasium's next-step mode
    with pytest.raises(TypeError, match="QuadcopterVectorEnv"):
        QuadcopterSB3VecEnv.from_vector_env(gym.make_vec("Quadcopter-v0", num_envs=2, vectorization_mode="sync"))


def test_import_quadcopter_env_leaves_stable_baselines3_unimported():
    code = "import sys, quadcopter_env; sys.exit('stable_baselines3' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


@pytest.mark.slow
def test_ppo_runs_a_few_thousand_steps_through_the_adapter():
    import torch
    from stable_baselines3 import PPO

    torch.set_num_threads(1)
    env = VecNormalize(VecMonitor(make_sb3_vec_env(16, seed=0)))
    model = PPO("MlpPolicy", env, n_steps=128, batch_size=512, n_epochs=2, seed=0, device="cpu")
    model.learn(total_timesteps=4096)
    assert model.num_timesteps >= 4096
    assert len(model.ep_info_buffer) > 0  # episodes ended and were recorded through VecMonitor
    actions, _ = model.predict(env.reset(), deterministic=True)
    assert actions.shape == (16, 4)
