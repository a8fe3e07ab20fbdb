"""Quadcopter-v0 as a user sees it: registration, checkers, contract, determinism, errors."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest

import quadcopter_env
from quadcopter_env.envs.env import QuadcopterEnv
from quadcopter_env.physics import dynamics, rotations
from quadcopter_env.physics.params import CONFIG_DIR, PRESETS
from quadcopter_env.tasks.hover import REWARD_TERMS, TERMINATION_REASONS, hover_action

CF = PRESETS["crazyflie"]
HOVER_ACTION = hover_action(CF.omega_hover, CF.omega_min, CF.omega_max)
HOVER_OPTIONS = {"position": [0.0, 0.0, 1.0], "velocity": [0, 0, 0], "euler": [0, 0, 0], "body_rates": [0, 0, 0]}


def rollout(env: gym.Env, seed: int, steps: int, action_seed: int = 0) -> list[tuple]:
    """Step with seeded random actions near hover, resetting on episode end; return everything seen."""
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    seen = [(obs, info["state"])]
    for _ in range(steps):
        action = (HOVER_ACTION + 0.3 * rng.uniform(-1, 1, 4)).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        seen.append((obs, reward, terminated, truncated, info["state"]))
        if terminated or truncated:
            obs, info = env.reset()
            seen.append((obs, info["state"]))
    return seen


def same(a: list[tuple], b: list[tuple]) -> bool:
    return len(a) == len(b) and all(
        all(np.array_equal(x, y) for x, y in zip(ra, rb, strict=True)) for ra, rb in zip(a, b, strict=True)
    )


def test_registered_ids_make_the_env():
    assert "Quadcopter-v0" in gym.registry
    for env_id in ("Quadcopter-v0", "quadcopter_env:Quadcopter-v0"):
        env = gym.make(env_id)
        assert isinstance(env.unwrapped, QuadcopterEnv)
        assert env.unwrapped.params == CF  # the realistic preset by default
        env.close()
    assert quadcopter_env.__version__


def test_gymnasium_env_checker_passes_without_unexpected_warnings():
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(gym.make("Quadcopter-v0").unwrapped, skip_render_check=True)
    # Rates, positions and velocities are unbounded by nature; the checker's advice about that is expected.
    unexpected = [str(w.message) for w in caught if "infinity" not in str(w.message)]
    assert unexpected == []


def test_sb3_env_checker_passes():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(QuadcopterEnv(), warn=True)
    assert [str(w.message) for w in caught] == []


def test_spaces_and_observation_layout():
    env = QuadcopterEnv()
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert env.observation_space.shape == (12,) and env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and env.observation_space.contains(obs)
    x = info["state"]
    euler = rotations.euler_from_quat(x[6:10])
    rates = rotations.euler_rates_from_body_rates(euler, x[10:13])
    expected = np.concatenate([euler, rates, x[0:3] - np.array([0.0, 0.0, 1.0]), x[3:6]])
    np.testing.assert_allclose(obs, expected.astype(np.float32), rtol=0, atol=0)
    # The paper state of model.md section 4 is the observation plus the target.
    paper = dynamics.paper_state_from_state(x)
    np.testing.assert_allclose(obs[6:9] + np.array([0, 0, 1]), paper[0:3], atol=1e-6)


def test_step_integrates_the_documented_model_exactly():
    env = QuadcopterEnv()
    _, info = env.reset(seed=5)
    x = info["state"]
    action = np.array([0.9, -0.2, 0.4, 0.1], dtype=np.float32)
    _, _, _, _, info = env.step(action)
    omega = CF.omega_min + (action.astype(np.float64) + 1) / 2 * (CF.omega_max - CF.omega_min)
    np.testing.assert_array_equal(info["motor_speeds_rad_s"], omega)
    expected = dynamics.rk4_step(x, omega, CF, 0.01, env.settings.substeps)
    np.testing.assert_array_equal(info["state"], expected)


def test_info_has_reward_terms_state_and_motor_speeds_and_reward_is_their_sum():
    keys = (*(f"reward_{name}" for name in REWARD_TERMS), "state", "motor_speeds_rad_s", "termination")
    env = gym.make("Quadcopter-v0")
    _, first = env.reset(seed=0)
    resets = [first]
    rng = np.random.default_rng(1)
    for _ in range(300):
        _obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
        terms = [info[f"reward_{name}"] for name in REWARD_TERMS]
        assert reward == pytest.approx(math.fsum(terms), abs=1e-12)
        assert info["state"].shape == (13,) and info["motor_speeds_rad_s"].shape == (4,)
        assert info["termination"] in TERMINATION_REASONS
        assert tuple(info) == keys
        if terminated or truncated:
            resets.append(env.reset()[1])
    # A reset reports the same keys: no reward, no termination, its own state and motor speeds.
    assert len(resets) > 2
    for info in resets:
        assert tuple(info) == keys and info["termination"] == ""
        assert all(info[f"reward_{name}"] == 0.0 for name in REWARD_TERMS)
        assert np.all(info["motor_speeds_rad_s"] == env.unwrapped.params.omega_hover)
    assert len({id(info["state"]) for info in resets}) == len(resets)


def test_reward_weights_scale_their_terms():
    base, doubled = QuadcopterEnv(), QuadcopterEnv(reward_weights={"position": 2.0, "crash": 0.0})
    for env in (base, doubled):
        env.reset(seed=11)
    action = np.zeros(4, dtype=np.float32)
    _, _, _, _, i1 = base.step(action)
    _, _, _, _, i2 = doubled.step(action)
    assert i2["reward_position"] == pytest.approx(2.0 * i1["reward_position"], rel=1e-15)
    assert i2["reward_velocity"] == i1["reward_velocity"]


def test_same_seed_same_trajectory_bit_for_bit_and_different_seeds_differ():
    a = rollout(gym.make("Quadcopter-v0"), seed=42, steps=1500)
    b = rollout(gym.make("Quadcopter-v0"), seed=42, steps=1500)
    c = rollout(gym.make("Quadcopter-v0"), seed=43, steps=1500)
    assert same(a, b)
    assert not np.array_equal(a[0][0], c[0][0])


def test_pickled_env_continues_identically():
    env = QuadcopterEnv()
    env.reset(seed=7)
    for _ in range(10):
        env.step(np.full(4, 0.3, dtype=np.float32))
    clone = pickle.loads(pickle.dumps(env))
    rng = np.random.default_rng(0)
    for _ in range(50):
        action = rng.uniform(-1, 1, 4).astype(np.float32)
        out_a, out_b = env.step(action), clone.step(action)
        np.testing.assert_array_equal(out_a[0], out_b[0])
        assert out_a[1:4] == out_b[1:4]
    assert env.reset(seed=1)[0].tobytes() == clone.reset(seed=1)[0].tobytes()


def test_the_kernel_draws_from_the_generator_np_random_holds():
    env = QuadcopterEnv()
    env.reset(seed=0)
    env.np_random = np.random.Generator(np.random.MT19937(5))  # another bit generator: another draw function
    _, info = env.reset()
    expected = env.settings.task.sample_start(np.random.Generator(np.random.MT19937(5)))
    np.testing.assert_array_equal(info["state"], expected)
    # A pickled copy draws from its own copy of the generator, the original from its own.
    clone = pickle.loads(pickle.dumps(env))
    assert clone.reset()[1]["state"].tobytes() == env.reset()[1]["state"].tobytes()
    assert clone.np_random.bit_generator is not env.np_random.bit_generator


def test_reset_options_set_the_start_state_exactly():
    env = QuadcopterEnv()
    euler = np.array([0.1, -0.2, 0.3])
    obs, info = env.reset(
        seed=0,
        options={"position": [0.5, -0.5, 1.2], "velocity": [0.1, 0.2, 0.3], "euler": euler, "euler_rates": [1, 2, 3]},
    )
    np.testing.assert_allclose(obs[0:3], euler, atol=1e-7)
    np.testing.assert_allclose(obs[3:6], [1, 2, 3], atol=1e-6)
    np.testing.assert_allclose(obs[6:9], [0.5, -0.5, 0.2], atol=1e-7)
    np.testing.assert_array_equal(info["state"][3:6], [0.1, 0.2, 0.3])
    _, info = env.reset(options={"euler": euler, "body_rates": [0.4, 0.5, 0.6]})
    np.testing.assert_array_equal(info["state"][10:13], [0.4, 0.5, 0.6])


def test_reset_options_leave_the_rest_drawn_from_the_same_generator():
    env = QuadcopterEnv()
    _, drawn = env.reset(seed=9)
    _, partial = env.reset(seed=9, options={"velocity": [0.0, 0.0, 0.0]})
    np.testing.assert_array_equal(partial["state"][0:3], drawn["state"][0:3])
    np.testing.assert_array_equal(partial["state"][6:13], drawn["state"][6:13])


@pytest.mark.parametrize(
    "options, message",
    [
        ({"posiiton": [0, 0, 1]}, "unknown reset option"),
        ({"euler_rates": [0, 0, 0], "body_rates": [0, 0, 0]}, "not both"),
        ({"position": [0, 0]}, "position must be 3 finite numbers"),
        ({"velocity": [0, np.nan, 0]}, "velocity must be 3 finite numbers"),
        ({"euler": [0, 1.6, 0]}, "pitch b"),
    ],
)
def test_bad_reset_options_raise(options, message):
    with pytest.raises(ValueError, match=message):
        QuadcopterEnv().reset(seed=0, options=options)


def test_start_distribution_matches_its_ranges():
    env = QuadcopterEnv()
    starts = np.array([env.reset(seed=s)[0] for s in range(400)])
    for columns, bound in (((6, 7, 8), 0.5), ((0, 1), 0.35), ((2,), 0.5), ((9, 10, 11), 0.5)):
        values = np.abs(starts[:, columns])
        assert values.max() <= bound + 1e-6
        assert values.max() > 0.9 * bound  # the whole range is used, not a corner of it


def test_hover_is_truncated_by_time_and_never_terminated():
    env = gym.make("Quadcopter-v0")
    env.reset(seed=0, options=HOVER_OPTIONS)
    action = np.full(4, HOVER_ACTION, dtype=np.float32)
    for step in range(1, 1001):
        obs, _reward, terminated, truncated, info = env.step(action)
        assert not terminated
        assert truncated == (step == 1000)
    assert np.abs(obs).max() < 1e-3
    assert info["termination"] == ""


@pytest.mark.parametrize(
    "options, reason",
    [
        ({}, "ground"),
        ({"velocity": [5.0, 0, 0]}, "flight_volume"),
        ({"body_rates": [20.0, 0, 0]}, "tilt"),
    ],
)
def test_termination_reasons(options, reason):
    env = QuadcopterEnv(episode_seconds=5.0)
    env.reset(seed=0, options={**HOVER_OPTIONS, **options})
    action = np.full(4, -1.0 if reason == "ground" else HOVER_ACTION, dtype=np.float32)
    for _ in range(500):
        _, _reward, terminated, truncated, info = env.step(action)
        if terminated:
            break
    assert terminated and not truncated
    assert info["termination"] == reason
    assert info["reward_crash"] < 0 and info["reward_alive"] == 0


def test_out_of_range_actions_are_clipped():
    env = QuadcopterEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0, -5.0, 1.0, -1.0], dtype=np.float32))
    np.testing.assert_array_equal(info["motor_speeds_rad_s"], [CF.omega_max, CF.omega_min, CF.omega_max, CF.omega_min])


@pytest.mark.parametrize("kwargs", [{}, {"disturbance": "l2f", "randomize": "cf2x", "model": "cf2x"}])
def test_kept_observations_and_infos_never_change_and_the_action_is_left_alone(kwargs):
    # The step writes into new arrays each call: what a caller keeps stays as it was returned.
    env = gym.make("Quadcopter-v0", episode_seconds=0.2, **kwargs)
    kept, snapshots = [], []
    obs, info = env.reset(seed=0)
    rng = np.random.default_rng(1)
    for k in range(60):
        kept.append((obs, info))
        snapshots.append((obs.copy(), {key: np.copy(v) for key, v in info.items()}))
        action = rng.uniform(-2.0, 2.0, 4).astype(np.float32 if k % 2 else np.float64)
        given = action.copy()
        obs, _, terminated, truncated, info = env.step(action)
        np.testing.assert_array_equal(action, given)  # clipped inside, not in the caller's array
        if terminated or truncated:
            obs, info = env.reset()
    for (obs, info), (obs_then, info_then) in zip(kept, snapshots, strict=True):
        np.testing.assert_array_equal(obs, obs_then)
        assert info.keys() == info_then.keys()
        for key, value in info.items():
            np.testing.assert_array_equal(value, info_then[key])


def test_strided_read_only_and_list_actions_step_as_a_plain_array():
    # The step's compiled entry reads arrays of any strides (reversed too) and read-only ones as they are;
    # lists and other dtypes are converted first.
    plain = np.array([0.3, -0.2, 0.5, 0.1])
    strided = np.zeros(8)
    strided[::2] = plain
    read_only = plain.astype(np.float32)
    read_only.flags.writeable = False
    cases = (
        (strided[::2], plain), (strided[-2::-2], plain[::-1].copy()), (read_only, read_only.copy()),
        (plain.tolist(), plain), (plain.astype(np.float16), plain.astype(np.float16).astype(np.float64)),
    )  # fmt: skip
    for action, same in cases:
        a, b = QuadcopterEnv(), QuadcopterEnv()
        a.reset(seed=3)
        b.reset(seed=3)
        for _ in range(3):
            obs_a, reward_a, *_ = a.step(action)
            obs_b, reward_b, *_ = b.step(same)
            assert np.array_equal(obs_a, obs_b) and reward_a == reward_b


@pytest.mark.parametrize(
    "action, message",
    [
        (np.array([0.0, np.nan, 0.0, 0.0]), "finite"),
        (np.array([0.0, 0.0, np.inf, 0.0]), "finite"),
        (np.zeros(3), "shape"),
        (np.zeros((1, 4)), "shape"),
        ("fast", "numbers"),
    ],
)
def test_bad_actions_raise_value_error_and_leave_the_state_alone(action, message):
    env = QuadcopterEnv()
    _, info = env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)
    np.testing.assert_array_equal(env.state, info["state"])


@pytest.mark.parametrize(
    "kwargs, error, message",
    [
        ({"modle": "seed"}, TypeError, "unknown Quadcopter-v0 keyword"),
        ({"model": "hummingbird"}, ValueError, "preset"),
        ({"model": "missing.yaml"}, ValueError, "does not exist"),
        ({"control_hz": 0}, ValueError, "control_hz"),
        ({"substeps": 0}, ValueError, "substeps"),
        ({"substeps": 1.5}, ValueError, "substeps"),
        ({"episode_seconds": -1.0}, ValueError, "episode_seconds"),
        ({"max_tilt_rad": 2.0}, ValueError, "max_tilt_rad"),
        ({"target_N": [0, 0]}, ValueError, "target_N"),
        ({"start_position_m": -0.1}, ValueError, "start_position_m"),
        ({"start_position_m": 3.0}, ValueError, "flight_half_width_m"),
        ({"reward_weights": {"positon": 1.0}}, ValueError, "unknown reward term"),
        ({"reward_weights": {"position": float("nan")}}, ValueError, "position"),
        ({"render_mode": "ansi"}, ValueError, "render_mode"),
    ],
)
def test_bad_constructor_arguments_raise_at_construction(kwargs, error, message):
    with pytest.raises(error, match=message):
        gym.make("Quadcopter-v0", **kwargs)


@pytest.mark.parametrize("model", ["seed", "crazyflie", str(CONFIG_DIR / "seed.yaml"), PRESETS["seed"]])
def test_model_keyword_accepts_presets_yaml_and_params(model):
    env = QuadcopterEnv(model=model)
    _obs, _ = env.reset(seed=0)
    expected = PRESETS["seed"] if "seed" in str(model) or model is PRESETS["seed"] else CF
    assert env.params == expected
    _, _, _, _, info = env.step(np.full(4, hover_action(expected.omega_hover, expected.omega_min, expected.omega_max)))
    assert np.isfinite(info["state"]).all()


def test_config_yaml_files_equal_the_presets():
    from quadcopter_env.physics.params import load_params

    for name in ("seed", "crazyflie"):
        assert load_params(CONFIG_DIR / f"{name}.yaml") == PRESETS[name]


def test_control_rate_and_episode_length_set_the_step_budget():
    env = QuadcopterEnv(control_hz=50.0, episode_seconds=0.5)
    env.reset(seed=0, options=HOVER_OPTIONS)
    truncations = [env.step(np.full(4, HOVER_ACTION, dtype=np.float32))[3] for _ in range(25)]
    assert truncations == [False] * 24 + [True]
