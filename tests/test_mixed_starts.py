"""Training vehicles from two start distributions (``mixed_starts``): seeding, stepping, config errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.config import apply_overrides, load_config
from agents.policies import load_controller
from agents.train import train
from agents.train.mixed_starts import ConcatVecEnv, check_mixed_starts, make_training_vec_env, part_sizes
from quadcopter_env.envs.sb3 import make_sb3_vec_env
from quadcopter_env.physics.rotations import tilt_angle

RANDOMISED = {"model": "cf2x", "randomize": "cf2x", "disturbance": "l2f", "observation_noise": "l2f"}
THROWN = {"max_tilt_rad": math.pi, "start_euler_rad": [math.pi / 2, math.pi / 2, math.pi], "start_body_rate_rad_s": 4.0}


def step_through(venv, steps: int, seed: int = 0) -> list[tuple]:
    """Reset and step ``venv`` with seeded random actions (through autoresets); every result, copied."""
    rng = np.random.default_rng(seed)
    out = [(venv.reset().copy(),)]
    for _ in range(steps):
        venv.step_async(rng.uniform(-1, 1, (venv.num_envs, 4)).astype(np.float32))
        obs, rewards, dones, infos = venv.step_wait()
        ends = [(i, info["terminal_observation"].copy(), info["termination"]) for i, info in enumerate(infos) if info]
        out.append((obs.copy(), rewards.copy(), dones.copy(), ends))
    return out


def same(a: list[tuple], b: list[tuple]) -> bool:
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            if isinstance(u, np.ndarray):
                if not np.array_equal(u, v):
                    return False
            elif [(i, t.tobytes(), r) for i, t, r in u] != [(i, t.tobytes(), r) for i, t, r in v]:
                return False
    return True


def test_two_parts_of_the_same_env_step_bit_for_bit_as_one_env_of_all_their_vehicles():
    kwargs = {**RANDOMISED, "episode_seconds": 0.3}
    whole = make_sb3_vec_env(7, seed=11, **kwargs)
    parts = ConcatVecEnv([make_sb3_vec_env(3, seed=11, **kwargs), make_sb3_vec_env(4, seed=14, **kwargs)])
    a, b = step_through(whole, 80), step_through(parts, 80)
    assert any(step[3] for step in a[1:])  # episodes ended and were reset on the way
    assert same(a, b)


def test_the_run_seed_reaches_every_part_as_it_reaches_one_env():
    """SB3 re-seeds the env with the model's seed: sub-env i gets seed + i whichever part holds it."""
    kwargs = {**RANDOMISED, "episode_seconds": 0.3}
    whole, parts = (
        make_sb3_vec_env(5, **kwargs),
        ConcatVecEnv([make_sb3_vec_env(2, **kwargs), make_sb3_vec_env(3, **kwargs)]),
    )
    assert whole.seed(21) == parts.seed(21)
    assert same(step_through(whole, 40), step_through(parts, 40))


def test_the_mixed_share_starts_from_its_own_distribution_and_the_rest_as_unmixed():
    config = apply_overrides(load_config(), ["n_envs=64", "env.observation=rotation_matrix"])
    config["mixed_starts"] = {"share": 0.25, "env": THROWN}
    check_mixed_starts(config)
    assert part_sizes(config) == (48, 16)
    mixed = make_training_vec_env(config, seed=3)
    mixed.reset()
    unmixed = make_sb3_vec_env(64, seed=3, observation="rotation_matrix")
    unmixed.reset()
    own, thrown = (p.vector_env.states for p in mixed.parts)
    assert np.array_equal(own, unmixed.vector_env.states[:48])
    tilt = np.array([tilt_angle(x[6:10]) for x in thrown])
    assert tilt.max() > 0.9 and np.abs(thrown[:, 10:13]).max() > 2.0  # beyond the hover starts' 0.5 rad, 1 rad/s
    assert np.array_equal(
        mixed.get_attr("max_episode_steps", [0, 63]), [unmixed.get_attr("max_episode_steps", [0])[0]] * 2
    )


@pytest.mark.parametrize(
    ("mix", "match"),
    [
        ({"share": 0.5}, r"mixed_starts in config must be a mapping of exactly share, env"),
        ({"share": 1.0, "env": THROWN}, r"mixed_starts.share in config must be a fraction of n_envs in \(0, 1\)"),
        ({"share": 0.001, "env": THROWN}, r"leaves a part of the 64 envs empty"),
        ({"share": 0.5, "env": {"action": "ctbr"}}, r"sets action, which both parts must share: set it in env"),
        ({"share": 0.5, "env": {"start_euler_rad": 2.0}}, r"start_euler_rad roll/pitch ranges must stay below"),
    ],
)
def test_a_bad_mixed_starts_names_the_key_and_the_fix(mix, match):
    config = apply_overrides(load_config(), ["n_envs=64"])
    config["mixed_starts"] = mix
    with pytest.raises(ValueError, match=match):
        check_mixed_starts(config)


def test_a_mixed_run_trains_the_same_policy_bit_for_bit_from_the_same_seed(tmp_path):
    items = ["n_envs=16", "n_steps=32", "batch_size=256", "n_epochs=1", "n_timesteps=1024", "eval_freq=1024"]
    config = apply_overrides(
        load_config(), [*items, "eval_episodes=10", "stop_successes=10", "env.episode_seconds=5.0"]
    )
    config["mixed_starts"] = {"share": 0.5, "env": {"start_body_rate_rad_s": 3.0}}

    def parameters(name: str) -> dict:
        summary = train(config, output_dir=tmp_path, run_name=name)
        controller, _ = load_controller(summary.run_dir)
        return {k: v.clone() for k, v in controller.model.policy.state_dict().items()}

    a, b = parameters("a"), parameters("b")
    assert all(torch.equal(a[k], b[k]) for k in a)
