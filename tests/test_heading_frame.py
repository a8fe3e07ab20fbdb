"""The heading frame (``policy_kwargs.heading_frame``): what the policy reads is the same at every yaw."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agents.config import apply_overrides, load_config
from agents.heading_frame import HEADING_SIZE, HeadingBlocks, heading_extractor_class, to_heading_frame
from agents.hover_policy import policy_arguments
from quadcopter_env.envs.env import EnvSettings, QuadcopterEnv
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.layout import Layout, observation_layout
from quadcopter_env.physics.rotations import euler_from_rotmat, rotmat_from_euler
from quadcopter_env.tasks.track import OBSERVATION as TRACK_OBSERVATION

OWN = {"observation": "rotation_matrix", "action_history": 2, "position_error_integral": 0.5, "max_tilt_rad": math.pi}


def rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("turn", [0.3, -2.0, math.pi - 0.01])
def test_a_state_turned_about_the_vertical_reads_the_same_and_only_its_heading_turns(turn):
    env = QuadcopterEnv(**OWN, target_N=(0.2, -0.1, 1.5))
    blocks = HeadingBlocks.of(env.settings.observation_layout)
    rng = np.random.default_rng(4)
    for _ in range(20):
        offset, velocity, rates = rng.uniform(-0.5, 0.5, 3), rng.uniform(-1, 1, 3), rng.uniform(-3, 3, 3)
        roll, pitch, yaw = rng.uniform(-1.4, 1.4), rng.uniform(-1.4, 1.4), rng.uniform(-math.pi, math.pi)
        raw, obs = [], []
        for turned in (False, True):
            r = rz(turn) if turned else np.eye(3)
            options = {
                "position": env.settings.task.target_N + r @ offset,
                "velocity": r @ velocity,
                "euler": euler_from_rotmat(r @ rotmat_from_euler(np.array([roll, pitch, yaw]))),
                "body_rates": rates,
            }
            raw.append(env.reset(seed=0, options=options)[0])
            obs.append(to_heading_frame(raw[-1][None], blocks)[0])
        (a, b), n = obs, raw[0].size
        assert not np.allclose(raw[0], raw[1], atol=1e-2)  # observed in frame N, the two states differ
        np.testing.assert_allclose(b[:n], a[:n], rtol=0, atol=2e-6)
        psi_a, psi_b = math.atan2(a[n + 1], a[n]), math.atan2(b[n + 1], b[n])
        assert math.remainder(psi_b - psi_a - turn, 2 * math.pi) == pytest.approx(0.0, abs=2e-6)


def test_in_the_heading_frame_the_attitude_has_no_twist_and_stays_a_rotation():
    env = QuadcopterVectorEnv(200, **OWN, start_euler_rad=(1.5, 1.5, math.pi), start_body_rate_rad_s=4.0)
    obs, _ = env.reset(seed=1)
    blocks = HeadingBlocks.of(env.settings.observation_layout)
    turned = to_heading_frame(obs, blocks)
    rotation = turned[:, blocks.rotation : blocks.rotation + 9].reshape(-1, 3, 3).astype(np.float64)
    np.testing.assert_allclose(rotation[:, 1, 0] - rotation[:, 0, 1], 0.0, atol=1e-6)
    assert np.all(rotation[:, 0, 0] + rotation[:, 1, 1] >= 0)
    np.testing.assert_allclose(
        rotation @ rotation.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rotation.shape), atol=1e-6
    )
    np.testing.assert_allclose(np.hypot(turned[:, -2], turned[:, -1]), 1.0, atol=1e-6)
    history = env.settings.observation_layout["action_history"]
    assert np.array_equal(turned[:, history], obs[:, history])  # frame C: as observed


def test_upside_down_the_heading_is_taken_as_zero():
    blocks = HeadingBlocks.of(observation_layout("rotation_matrix"))
    obs = np.zeros((1, 18), np.float32)
    obs[0, :9] = np.diag([1.0, -1.0, -1.0]).ravel()  # a half turn about c_x: no twist is defined
    obs[0, 9:] = np.arange(9)
    turned = to_heading_frame(obs, blocks)
    assert np.array_equal(turned[0, :18], obs[0]) and np.array_equal(turned[0, 18:], [1.0, 0.0])


def test_the_frame_n_blocks_are_the_ones_each_layout_declares_in_frame_n():
    hover = HeadingBlocks.of(observation_layout("rotation_matrix", integral=True, action_history=8))
    track = observation_layout("rotation_matrix", integral=True, task=TRACK_OBSERVATION)
    assert hover.vectors == (12, 15, 18)
    assert HeadingBlocks.of(track).vectors == tuple(track.offset(b) for b in (
        "position_error_m", "velocity_m_s", "velocity_error_m_s", "reference_acceleration_m_s2",
        "position_error_integral_m_s",
    ))  # fmt: skip
    # A task's block of frame N is turned because its layout says so; a frame-C or frameless block is not.
    task = Layout("scratch_observation", (("wind_N_m_s", 3), ("spin_C_rad_s", 3), ("gain", 3)),
                  frames={"wind_N_m_s": "N", "spin_C_rad_s": "C"})  # fmt: skip
    scratch = observation_layout("rotation_matrix", task=task)
    assert HeadingBlocks.of(scratch).vectors == (12, 15, scratch.offset("wind_N_m_s"))


def test_the_extractor_computes_the_numpy_reference():
    env = QuadcopterVectorEnv(100, **OWN, task="track", start_euler_rad=(1.5, 1.5, math.pi))
    obs, _ = env.reset(seed=2)
    blocks = HeadingBlocks.of(env.settings.observation_layout)
    extractor = heading_extractor_class()(env.single_observation_space, **blocks.as_kwargs())
    assert extractor.features_dim == obs.shape[1] + HEADING_SIZE
    with torch.no_grad():
        np.testing.assert_allclose(extractor(torch.as_tensor(obs)).numpy(), to_heading_frame(obs, blocks), atol=1e-6)


def test_the_policy_gets_the_extractor_of_its_envs_layout():
    config = apply_overrides(
        load_config(),
        ["env.observation=rotation_matrix", "env.position_error_integral=0.5", "policy_kwargs.heading_frame=true"],
    )
    _, kwargs = policy_arguments(config, EnvSettings.from_kwargs(**config["env"]).hover_action)
    assert kwargs["features_extractor_class"] is heading_extractor_class()
    assert kwargs["features_extractor_kwargs"] == {"rotation": 0, "vectors": [12, 15, 18]}
    assert "heading_frame" not in kwargs


@pytest.mark.parametrize(
    ("items", "match"),
    [
        (["policy_kwargs.heading_frame=true"], r"heading_frame .* set env.observation: rotation_matrix"),
        (
            ["env.observation=rotation_matrix", "policy_kwargs.heading_frame=true", "normalize.norm_obs=true"],
            r"heading_frame .* turns the raw observation: set normalize.norm_obs: false",
        ),
        (["policy_kwargs.heading_frame=maybe"], r"policy_kwargs.heading_frame .* must be true or false"),
    ],
)
def test_a_heading_frame_the_observation_cannot_have_is_refused_in_one_line(items, match):
    with pytest.raises(ValueError, match=match):
        apply_overrides(load_config(), items)
