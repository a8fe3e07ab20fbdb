"""The tracking look-ahead (``reference_lookahead``): each point against the reference's closed form (the
periodic references) or a piecewise-linear interpolation written here (the waypoint loop), its layout blocks
in frame N, and the default observation unchanged without it.

The envs' bit-for-bit agreement with the look-ahead on is in tests/test_track.py.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import quadcopter_env  # noqa: F401 (registers the ids and the task)
from quadcopter_env.tasks import track

K, SPACING_S = 4, 0.07
CENTRE_N = np.array([0.3, -0.2, 1.1])


def _closed_form_m(task: track.TrackTask, tau_s: np.ndarray, waypoints_N: np.ndarray) -> np.ndarray:
    """The reference position ``(T, 3)`` (m, N) at shifted times ``tau_s``, written from the module docstring."""
    w = 2.0 * np.pi / task.period_s
    sx, sy = task.size_m
    if task.reference == "circle":
        xy = np.stack([sx * np.cos(w * tau_s), sy * np.sin(w * tau_s)], axis=-1)
    elif task.reference == "figure8":
        xy = np.stack([sx * np.sin(w * tau_s), sy * np.sin(2 * w * tau_s)], axis=-1)
    elif task.reference == "lissajous":
        (a, b), phi = task.lissajous_ratio, task.lissajous_phase_rad
        xy = np.stack([sx * np.sin(a * w * tau_s + phi), sy * np.sin(b * w * tau_s)], axis=-1)
    else:
        loop = np.vstack([waypoints_N, waypoints_N[:1]])
        arc_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(loop, axis=0), axis=1))])
        s_m = np.mod(tau_s * task.speed_m_s, arc_m[-1])
        return np.stack([np.interp(s_m, arc_m, loop[:, j]) for j in range(3)], axis=-1)
    return np.column_stack([CENTRE_N[0] + xy[:, 0], CENTRE_N[1] + xy[:, 1], np.full(len(tau_s), CENTRE_N[2])])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"reference": "circle", "size_m": 0.8},
        {"reference": "figure8", "size_m": (1.2, 0.5), "period_s": 4.0},
        {"reference": "lissajous", "lissajous_ratio": (3, 2), "lissajous_phase_rad": 0.4},
        {"reference": "waypoints", "num_waypoints": 5, "speed_m_s": 2.5},
    ],
)
def test_each_lookahead_point_is_the_reference_ahead_minus_the_vehicles_position(kwargs):
    env = gym.make(
        "Quadcopter-v0", task="track", centre_N=CENTRE_N, reference_lookahead=K,
        reference_lookahead_spacing_s=SPACING_S, episode_seconds=2.0, max_position_error_m=4.0, **kwargs,
    )  # fmt: skip
    u = env.unwrapped
    layout = u.settings.observation_layout
    blocks = [f"lookahead_{k}_m" for k in range(1, K + 1)]
    obs, _ = env.reset(seed=5)
    state = u.task_state
    offset_s = state[track.STATE.offset("time_offset_s")]
    at = track.STATE.offset("waypoints_N")
    waypoints = state[at : at + 3 * track.MAX_WAYPOINTS].reshape(-1, 3)[: u.settings.task.num_waypoints]
    rng = np.random.default_rng(0)
    for step in range(60):
        t_s = step * u.settings.dt
        expected = _closed_form_m(u.settings.task, offset_s + t_s + SPACING_S * np.arange(1, K + 1), waypoints)
        got = np.stack([obs[layout[b]] for b in blocks])
        # float32 observation of differences of about a metre
        np.testing.assert_allclose(got, expected - u.state[:3], atol=2e-6, rtol=0)
        obs, _, terminated, truncated, _ = env.step(rng.uniform(0.2, 0.45, 4).astype(np.float32))
        assert not (terminated or truncated)


def test_the_lookahead_blocks_are_3_vectors_of_frame_n_named_per_entry():
    env = gym.make("Quadcopter-v0", task="track", reference_lookahead=3)
    layout = env.unwrapped.settings.observation_layout
    assert env.observation_space.shape == (18 + 9,)
    assert layout.vectors_of("N")[-3:] == ("lookahead_1_m", "lookahead_2_m", "lookahead_3_m")
    assert layout.entry_names["lookahead_2_m"] == ("x_lookahead_2_m", "y_lookahead_2_m", "z_lookahead_2_m")


def test_without_lookahead_the_observation_is_the_tasks_default():
    env = gym.make("Quadcopter-v0", task="track")
    assert env.observation_space.shape == (18,)
    assert env.unwrapped.settings.task_observation is track.OBSERVATION
