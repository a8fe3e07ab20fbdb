"""The tracking task (quadcopter_env/tasks/track.py): its references against their closed forms, its episode draws,
observation, reward and termination against the state, and its envs bit for bit alike through autoresets.

One composition (track, motor speeds), serial kernels and short episodes keep the compile small.
"""

from __future__ import annotations

import math
import pickle

import gymnasium as gym
import numpy as np
import pytest

import quadcopter_env  # noqa: F401 (registers the ids and the task)
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.tasks import track
from quadcopter_env.tasks.hover import hover_action
from quadcopter_env.tasks.track import TrackTask, meets_tracking_criterion, reference_path, tracking_rms_m

HOVER = np.float32(1.0 / 3.0)  # the crazyflie's hover action
SHORT = {"task": "track", "episode_seconds": 0.15}


def _actions(steps: int, n: int | None = None, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    shape = (4,) if n is None else (n, 4)
    return [(HOVER + 0.2 * rng.uniform(-1, 1, shape)).astype(np.float32) for _ in range(steps)]


def _episode(task: TrackTask, seed: int = 0) -> np.ndarray:
    state = np.zeros(track.STATE_SIZE)
    task.sample_start(np.random.default_rng(seed), state)
    return state


# ----------------------------------------------------------------------------------------------------
# References against their closed forms.

TIMES = np.linspace(0.0, 23.0, 401)


@pytest.mark.parametrize(
    ("kwargs", "closed_form"),
    [
        ({"reference": "circle", "size_m": 0.8}, lambda w, t: (0.8 * np.cos(w * t), 0.8 * np.sin(w * t))),
        (
            {"reference": "figure8", "size_m": (1.2, 0.5)},
            lambda w, t: (1.2 * np.sin(w * t), 0.5 * np.sin(2 * w * t)),
        ),
        (
            {"reference": "lissajous", "size_m": (0.7, 0.9), "lissajous_ratio": (3, 2), "lissajous_phase_rad": 0.4},
            lambda w, t: (0.7 * np.sin(3 * w * t + 0.4), 0.9 * np.sin(2 * w * t)),
        ),
    ],
)
def test_each_periodic_reference_is_its_closed_form_and_its_velocity_and_acceleration_the_derivatives(
    kwargs, closed_form
):
    task = TrackTask(**kwargs, period_s=7.0, centre_N=(0.3, -0.2, 1.4), random_phase=False)
    w = 2 * math.pi / 7.0
    path = reference_path(task, _episode(task), TIMES)
    x, y = closed_form(w, TIMES)
    np.testing.assert_allclose(path[:, 0], 0.3 + x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(path[:, 1], -0.2 + y, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(path[:, 2], 1.4)
    h = 1e-5  # central differences: error ~ h^2 |p'''| plus rounding ~ 1e-16 / h
    for column in range(6):
        ahead, behind = reference_path(task, _episode(task), TIMES + h), reference_path(task, _episode(task), TIMES - h)
        derivative = (ahead[:, column] - behind[:, column]) / (2 * h)
        np.testing.assert_allclose(path[:, 3 + column], derivative, rtol=0, atol=1e-8)


def test_the_figure_eight_and_circle_peak_speeds_are_their_closed_forms():
    eight = TrackTask()  # the default: figure eight, s = 1 m, period 10 s
    t = np.linspace(0.0, 10.0, 200_001)
    speed = np.hypot(*reference_path(eight, _episode(eight), t)[:, 3:5].T)
    assert eight.peak_speed_m_s() == pytest.approx(2 * math.pi / 10 * math.sqrt(5), rel=1e-15)
    assert speed.max() == pytest.approx(eight.peak_speed_m_s(), rel=1e-9)
    circle = TrackTask(reference="circle", size_m=(0.5, 0.8), period_s=4.0)
    assert circle.peak_speed_m_s() == pytest.approx(2 * math.pi / 4 * 0.8)
    liss = TrackTask(reference="lissajous", lissajous_ratio=(1, 2), lissajous_phase_rad=0.0)
    assert liss.peak_speed_m_s() == pytest.approx(eight.peak_speed_m_s(), rel=1e-9)


def test_the_waypoint_loop_runs_at_constant_speed_through_its_waypoints_in_order():
    task = TrackTask(reference="waypoints", num_waypoints=5, speed_m_s=1.3, random_phase=False)
    state = _episode(task, seed=4)
    points = state[track.STATE["waypoints_N"]].reshape(-1, 3)[:5]
    lengths = np.linalg.norm(np.roll(points, -1, axis=0) - points, axis=1)
    arrival_s = np.concatenate([[0.0], np.cumsum(lengths)]) / 1.3
    assert state[track.STATE.offset("loop_s")] == pytest.approx(arrival_s[-1], rel=1e-14)
    at_waypoints = reference_path(task, state, arrival_s)
    np.testing.assert_allclose(at_waypoints[:, :3], np.vstack([points, points[:1]]), rtol=0, atol=1e-12)
    times = np.linspace(0.0, 2.5 * arrival_s[-1], 997)
    path = reference_path(task, state, times)
    np.testing.assert_allclose(np.linalg.norm(path[:, 3:6], axis=1), 1.3, rtol=1e-12)
    np.testing.assert_array_equal(path[:, 6:9], 0.0)
    # Between waypoints the velocity is the time derivative of the position.
    h = 1e-6
    corner = np.min(np.abs(np.mod(times[:, None], arrival_s[-1]) - arrival_s[None, :]), axis=1) < 2 * h
    ahead, behind = reference_path(task, state, times + h), reference_path(task, state, times - h)
    np.testing.assert_allclose(((ahead - behind)[:, :3] / (2 * h))[~corner], path[~corner, 3:6], atol=1e-7)
    # Segment k holds the points between waypoints k and k + 1.
    k = np.searchsorted(arrival_s, np.mod(times, arrival_s[-1]), side="right") - 1
    a, b = points[k % 5], points[(k + 1) % 5]
    cross = np.cross(path[:, :3] - a, b - a)
    np.testing.assert_allclose(np.linalg.norm(cross, axis=1), 0.0, atol=1e-12)


# ----------------------------------------------------------------------------------------------------
# Episode draws.


def test_the_episode_draws_are_deterministic_per_seed_and_inside_their_ranges():
    task = TrackTask(reference="waypoints", num_waypoints=6, waypoint_box_m=(0.8, 0.5, 0.2), centre_N=(1, 2, 1.5))
    draws = np.array([_episode(task, seed) for seed in range(200)])
    np.testing.assert_array_equal(draws[17], _episode(task, 17))
    points = draws[:, track.STATE["waypoints_N"]].reshape(200, -1, 3)
    assert np.all(points[:, 6:] == 0.0)  # the unused columns
    offset = np.abs(points[:, :6] - np.array([1.0, 2.0, 1.5]))
    assert np.all(offset <= np.array([0.8, 0.5, 0.2])) and np.all(offset.max(axis=(0, 1)) > [0.78, 0.49, 0.19])
    loop, t0 = draws[:, track.STATE.offset("loop_s")], draws[:, track.STATE.offset("time_offset_s")]
    assert np.all((t0 >= 0) & (t0 < loop)) and np.unique(t0).size == 200
    periodic = np.array([_episode(TrackTask(period_s=6.0), seed) for seed in range(200)])
    t0 = periodic[:, track.STATE.offset("time_offset_s")]
    assert np.all((t0 >= 0) & (t0 < 6.0)) and t0.max() > 5.8 and t0.min() < 0.2
    fixed = np.array([_episode(TrackTask(random_phase=False), seed) for seed in range(5)])
    assert np.all(fixed[:, track.STATE.offset("time_offset_s")] == 0.0)


def test_the_start_state_is_drawn_around_the_reference_at_time_zero():
    task = TrackTask(reference="circle", size_m=1.0, period_s=5.0, start_position_m=0.1, start_velocity_m_s=0.05)
    for seed in range(50):
        state = np.zeros(track.STATE_SIZE)
        x = task.sample_start(np.random.default_rng(seed), state)
        at_zero = reference_path(task, state, np.zeros(1))[0]
        np.testing.assert_array_equal(state[:9], at_zero)
        assert np.all(np.abs(x[:3] - at_zero[:3]) <= 0.1) and np.all(np.abs(x[3:6] - at_zero[3:6]) <= 0.05)
        assert np.linalg.norm(at_zero[3:5]) == pytest.approx(2 * math.pi / 5.0)


def test_the_kernels_draw_the_episode_as_the_settings_do_draw_for_draw():
    """``reset(seed)`` draws in the kernel, ``reset(seed, options={})`` in Python: the same episode."""
    for kwargs in ({}, {"reference": "waypoints", "num_waypoints": 3}):
        env = gym.make("Quadcopter-v0", **SHORT, **kwargs)
        a, info_a = env.reset(seed=11)
        state_a = env.unwrapped.task_state
        b, info_b = env.reset(seed=11, options={})
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(info_a["state"], info_b["state"])
        np.testing.assert_array_equal(state_a, env.unwrapped.task_state)
        c, _ = env.reset(seed=12)
        assert not np.array_equal(a, c)


def test_reset_options_keep_the_episodes_reference_and_check_the_start_against_it():
    env = gym.make("Quadcopter-v0", **SHORT, reference="waypoints")
    vector = QuadcopterVectorEnv(2, **SHORT, reference="waypoints")
    env.reset(seed=7)
    drawn = env.unwrapped.task_state
    options = {"body_rates": (0.0, 0.0, 0.0)}
    obs, info = env.reset(seed=7, options=options)
    np.testing.assert_array_equal(env.unwrapped.task_state, drawn)  # the options leave the reference's draws
    np.testing.assert_array_equal(info["state"][10:13], 0.0)
    v_obs, _ = vector.reset(seed=7, options=options)
    np.testing.assert_array_equal(v_obs[0], obs)
    np.testing.assert_array_equal(vector.task_states[0], drawn)
    far = (drawn[:3] + np.array([0.0, 0.0, 1.6])).tolist()  # beyond max_position_error_m of the reference at time 0
    with pytest.raises(ValueError, match=r"already terminated \(flight_volume\)"):
        env.reset(seed=7, options={"position": far})


# ----------------------------------------------------------------------------------------------------
# Observation, reward and termination against the state.


def test_the_observation_holds_the_errors_to_the_reference_and_the_reward_its_terms():
    env = gym.make("Quadcopter-v0", task="track", reference="figure8", period_s=4.0, episode_seconds=1.0)
    assert env.observation_space.shape == (18,)
    obs, _ = env.reset(seed=3)
    episode = env.unwrapped.task_state
    p = env.unwrapped.params
    hover = hover_action(p.omega_hover, p.omega_min, p.omega_max)
    for k, action in enumerate(_actions(30), start=1):
        obs, reward, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        x, now = info["state"], env.unwrapped.task_state
        expected = reference_path(env.unwrapped.settings.task, episode, np.array([k * 0.01]))[0]
        np.testing.assert_allclose(now[:9], expected, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(obs[6:9], (x[:3] - now[:3]).astype(np.float32))
        np.testing.assert_array_equal(obs[12:15], (x[3:6] - now[3:6]).astype(np.float32))
        np.testing.assert_array_equal(obs[15:18], now[6:9].astype(np.float32))
        tilt = math.acos(1 - 2 * (x[7] ** 2 + x[8] ** 2))
        yaw = math.atan2(2 * (x[6] * x[9] - x[7] * x[8]), 1 - 2 * (x[8] ** 2 + x[9] ** 2))  # X-Y'-Z'' yaw
        hand = {
            "alive": 1.5,
            "position_error": -min(np.linalg.norm(x[:3] - now[:3]), 1.0),
            "velocity_error": -0.05 * min(np.linalg.norm(x[3:6] - now[3:6]), 2.0),
            "attitude": -0.1 * tilt,
            "yaw": -0.1 * min(abs(yaw), 1.0),
            "body_rate": -0.02 * min(np.linalg.norm(x[10:13]), 5.0),
            "effort": -0.01 * min(float(np.sum((action.astype(np.float64) - hover) ** 2)), 1.0),
            "crash": 0.0,
        }
        for name, value in hand.items():
            assert info[f"reward_{name}"] == pytest.approx(value, abs=1e-9), name
        assert reward == pytest.approx(sum(hand.values()), abs=1e-9)


def test_it_terminates_leaving_the_ball_around_the_reference():
    env = gym.make("Quadcopter-v0", task="track", episode_seconds=1.0, max_position_error_m=0.3, start_position_m=0.05)
    env.reset(seed=0)
    for _ in range(100):
        _, reward, terminated, _, info = env.step(np.ones(4, dtype=np.float32))  # full thrust: up and away
        if terminated:
            break
    assert terminated and info["termination"] == "flight_volume"
    x, reference = info["state"], env.unwrapped.task_state
    assert np.linalg.norm(x[:3] - reference[:3]) > 0.3 and info["reward_crash"] == -10.0
    assert reward == pytest.approx(sum(info[f"reward_{t}"] for t in track.REWARD_TERMS), abs=1e-12)


# ----------------------------------------------------------------------------------------------------
# The envs alike.


@pytest.mark.parametrize(
    "extra",
    [
        {},
        {"reference": "waypoints", "observation_noise": "l2f", "action_history": 2, "disturbance": "l2f"},
        {"reference": "lissajous", "lissajous_ratio": (3, 2), "reference_lookahead": 3},
        {"reference": "waypoints", "reference_lookahead": 2, "observation_noise": "l2f", "action_history": 1},
    ],
)
def test_single_vector_and_sync_vector_envs_are_bit_for_bit_alike_through_autoresets(extra):
    n, kwargs = 3, {**SHORT, **extra}
    vector = QuadcopterVectorEnv(n, **kwargs)
    sync = gym.vector.SyncVectorEnv([lambda: gym.make("Quadcopter-v0", **kwargs) for _ in range(n)])
    singles = [gym.make("Quadcopter-v0", **kwargs) for _ in range(n)]
    obs, infos = vector.reset(seed=10)
    sync_obs, _ = sync.reset(seed=10)
    np.testing.assert_array_equal(obs, sync_obs)
    np.testing.assert_array_equal(obs, np.stack([e.reset(seed=10 + i)[0] for i, e in enumerate(singles)]))
    assert "reward_position_error" in infos and "reward_position" not in infos
    pending, ended = [False] * n, 0
    for actions in _actions(40, n):
        obs, reward, terminated, truncated, infos = vector.step(actions)
        s_obs, s_reward, s_terminated, s_truncated, s_infos = sync.step(actions)
        np.testing.assert_array_equal(obs, s_obs)
        np.testing.assert_array_equal(reward, s_reward)
        np.testing.assert_array_equal(terminated, s_terminated)
        np.testing.assert_array_equal(truncated, s_truncated)
        for term in track.REWARD_TERMS:
            np.testing.assert_array_equal(infos[f"reward_{term}"], s_infos[f"reward_{term}"])
        np.testing.assert_array_equal(infos["termination"], s_infos["termination"])
        for i, env in enumerate(singles):
            if pending[i]:  # next-step autoreset: this step only resets
                expected, pending[i] = env.reset()[0], False
                np.testing.assert_array_equal(obs[i], expected)
                continue
            o, r, te, tr, _ = env.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert (reward[i], terminated[i], truncated[i]) == (r, te, tr)
            pending[i] = te or tr
            ended += te or tr
    assert ended >= 2 * n  # each sub-env went through two autoresets at least


def test_a_pickled_vector_env_steps_on_as_the_original_with_the_tasks_infos():
    vector = QuadcopterVectorEnv(2, **SHORT, reference="circle")
    vector.reset(seed=4)
    twin = pickle.loads(pickle.dumps(vector))
    for actions in _actions(20, 2):
        a, b = vector.step(actions), twin.step(actions)
        for x, y in zip(a[:4], b[:4], strict=True):
            np.testing.assert_array_equal(x, y)
        assert list(a[4]) == list(b[4]) and "reward_velocity_error" in b[4]
        np.testing.assert_array_equal(a[4]["reward_velocity_error"], b[4]["reward_velocity_error"])
    np.testing.assert_array_equal(vector.task_states, twin.task_states)


def test_gymnasium_and_sb3_checkers_pass():
    from gymnasium.utils.env_checker import check_env

    check_env(gym.make("Quadcopter-v0", **SHORT).unwrapped, skip_render_check=True)
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    sb3_check_env(gym.make("Quadcopter-v0", **SHORT, reference="circle"), warn=False)


def test_the_sb3_adapter_reports_the_tasks_termination():
    pytest.importorskip("stable_baselines3")
    from quadcopter_env.envs.sb3 import make_sb3_vec_env

    kwargs = {"task": "track", "episode_seconds": 1.0, "max_position_error_m": 0.3, "start_position_m": 0.05}
    env = make_sb3_vec_env(num_envs=2, seed=0, **kwargs)
    env.reset()
    reasons = []
    for _ in range(100):
        _, _, dones, infos = env.step(np.ones((2, 4), dtype=np.float32))
        reasons += [info["termination"] for info, done in zip(infos, dones, strict=True) if done]
    assert reasons and set(reasons) <= {"flight_volume", "ground", "tilt", ""}
    assert "flight_volume" in reasons


# ----------------------------------------------------------------------------------------------------
# The tracking criterion and errors.


def test_the_tracking_criterion_takes_the_rms_over_the_last_five_seconds():
    errors = np.concatenate([np.full(500, 2.0), np.full(500, 0.05)])  # 10 s at 100 Hz: large, then small
    assert tracking_rms_m(errors, 100.0) == pytest.approx(0.05)
    assert tracking_rms_m(errors, 100.0, window_s=10.0) == pytest.approx(math.sqrt((4.0 + 0.0025) / 2))
    vectors = np.zeros((1000, 3))
    vectors[:, 1] = errors
    assert tracking_rms_m(vectors, 100.0) == pytest.approx(0.05)
    assert meets_tracking_criterion(errors, False, 100.0)
    assert not meets_tracking_criterion(errors, True, 100.0)
    assert not meets_tracking_criterion(np.full(1000, 0.1), False, 100.0)  # the bound is strict


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"reference": "figure9"}, r"^reference must be one of 'circle', 'figure8', 'lissajous', 'waypoints', got"),
        ({"size_m": -1.0}, r"^size_m must be a positive number or 2 \(m\), got -1.0$"),
        ({"size_m": (1, 2, 3)}, r"^size_m must be a positive number or 2 \(m\), got \(1, 2, 3\)$"),
        ({"period_s": 0}, r"^period_s must be a positive number \(s\), got 0$"),
        ({"period_s": "10"}, r"^period_s must be a positive number \(s\), got '10'$"),
        ({"speed_m_s": math.inf}, r"^speed_m_s must be a positive number \(m/s\), got inf$"),
        ({"num_waypoints": 9}, r"^num_waypoints must lie in 2..8, got 9$"),
        ({"random_phase": 1}, r"^random_phase must be True or False, got 1$"),
        ({"centre_N": (0, 0)}, r"^centre_N must be 3 finite numbers \(m\), got \(0, 0\)$"),
        ({"centre_N": (0, 0, 0.1)}, r"^the path's start box reaches the ground"),
        ({"reference_lookahead": 21}, r"^reference_lookahead must be a whole number of points in 0..20, got 21$"),
        ({"reference_lookahead": 1.0}, r"^reference_lookahead must be a whole number of points in 0..20, got 1.0$"),
        ({"reference_lookahead": True}, r"^reference_lookahead must be a whole number of points in 0..20, got True$"),
        (
            {"reference_lookahead_spacing_s": 0},
            r"^reference_lookahead_spacing_s must be a positive number \(s\), got 0$",
        ),
        ({"reward_weights": {"position": 1.0}}, r"^unknown reward term\(s\) \['position'\] of task 'track'"),
    ],
)
def test_bad_values_give_one_line_at_construction(kwargs, message):
    with pytest.raises(ValueError, match=message) as err:
        gym.make("Quadcopter-v0", task="track", **kwargs)
    assert "\n" not in str(err.value)


def test_a_keyword_of_another_task_gives_one_line_that_names_the_task():
    with pytest.raises(TypeError, match=r"^unknown .* \['target_N'\] for task='track': .* pass task='hover'") as err:
        gym.make("Quadcopter-v0", task="track", target_N=(0, 0, 1))
    assert "\n" not in str(err.value)
    with pytest.raises(
        TypeError, match=r"\['reference'\] for task='hover': keywords of task 'track'; pass task='track'"
    ):
        gym.make("Quadcopter-v0", reference="figure8")
    with pytest.raises(TypeError, match=r"^unknown Quadcopter-v0 keyword\(s\) \['referense'\]; known keywords: .*"):
        gym.make("Quadcopter-v0", task="track", referense="figure8")  # no task has it: the list of known ones


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"reference": "figure8", "lissajous_ratio": (1, 3)},
            r"^lissajous_ratio, lissajous_phase_rad shape.*'lissajous'",
        ),
        ({"reference": "circle", "lissajous_phase_rad": 0.0}, r"^lissajous_ratio, lissajous_phase_rad .*'lissajous'"),
        (
            {"reference": "lissajous", "lissajous_ratio": (1.5, 2)},
            r"^lissajous_ratio must be whole numbers .*\(1.5, 2\)",
        ),
    ],
)
def test_lissajous_keywords_that_would_be_ignored_or_never_close_give_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message) as err:
        gym.make("Quadcopter-v0", task="track", **kwargs)
    assert "\n" not in str(err.value)


def test_a_whole_lissajous_ratio_is_taken():
    env = gym.make("Quadcopter-v0", task="track", reference="lissajous", lissajous_ratio=(1, 3))
    assert env.unwrapped.settings.task.lissajous() == (1.0, 3.0, env.unwrapped.settings.task.lissajous_phase_rad)
