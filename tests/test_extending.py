"""docs/extending.md's worked example: a task in one file (tests/hover_yaw_task.py) and one registration."""

from __future__ import annotations

import dataclasses
import math
import types

import gymnasium as gym
import hover_yaw_task
import numpy as np
import pytest
from vector_helpers import SingleEnvs

import quadcopter_env
from quadcopter_env.actuators import motor_speeds as actuators
from quadcopter_env.engine.settings import EnvSettings
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.rotations import euler_from_quat
from quadcopter_env.registration import _ACTUATOR_INTERFACE, ACTUATORS, TASKS, register_actuator, register_task

register_task("hover_yaw", hover_yaw_task)  # the one registration line

HOVER = np.float32(1.0 / 3.0)  # the crazyflie's hover action


def _actions(steps: int, n: int | None = None, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    shape = (4,) if n is None else (n, 4)
    return [(HOVER + 0.2 * rng.uniform(-1, 1, shape)).astype(np.float32) for _ in range(steps)]


def test_the_task_adds_its_observation_entry_and_rewards_the_yaw_error_to_its_ramped_reference():
    env = gym.make("Quadcopter-v0", task="hover_yaw", yaw_command_rad=0.5, ramp_s=0.2)
    assert env.observation_space.shape == (13,)
    obs, info = env.reset(seed=0)
    assert obs.shape == (13,)
    for k, action in enumerate(_actions(40), start=1):
        obs, _, terminated, truncated, info = env.step(action)
        assert not (terminated or truncated)
        reference = 0.5 * min(1.0, k * 0.01 / 0.2)
        yaw = float(euler_from_quat(info["state"][6:10])[2])
        error = (yaw - reference + math.pi) % (2 * math.pi) - math.pi
        assert obs[12] == pytest.approx(error, abs=1e-6)
        assert info["reward_yaw"] == pytest.approx(-0.1 * min(abs(error), 1.0), abs=1e-12)
    assert reference == 0.5


def test_without_a_command_it_flies_the_hover_task_bit_for_bit():
    yaw_env = gym.make("Quadcopter-v0", task="hover_yaw", yaw_command_rad=0.0)
    hover_env = gym.make("Quadcopter-v0")
    a, _ = yaw_env.reset(seed=5)
    b, _ = hover_env.reset(seed=5)
    np.testing.assert_array_equal(a[:12], b)
    for action in _actions(60):
        a, ra, ta, _, ia = yaw_env.step(action)
        b, rb, tb, _, ib = hover_env.step(action)
        np.testing.assert_array_equal(a[:12], b)
        np.testing.assert_array_equal(ia["state"], ib["state"])
        # The yaw error to a zero reference is the yaw wrapped once more: equal to the last bits.
        assert ra == pytest.approx(rb, abs=1e-12) and ta == tb


def test_its_vector_env_equals_its_single_envs_through_autoresets():
    n, kwargs = 3, {"task": "hover_yaw", "yaw_command_rad": -1.0, "episode_seconds": 0.15}
    vector, singles = QuadcopterVectorEnv(n, **kwargs), SingleEnvs(n, **kwargs)
    obs, _ = vector.reset(seed=10)
    np.testing.assert_array_equal(obs, singles.reset(seed=10))
    for actions in _actions(40, n):
        singles.check(actions, *vector.step(actions))
    assert vector.episode_steps.max() < 15


def test_a_bad_task_name_or_keyword_gives_one_line():
    with pytest.raises(ValueError, match=r"task must be one of .*'hover_yaw', got 'hover_yew'"):
        gym.make("Quadcopter-v0", task="hover_yew")
    with pytest.raises(ValueError, match=r"yaw_command_rad must lie in \(-pi, pi\], got 4"):
        gym.make("Quadcopter-v0", task="hover_yaw", yaw_command_rad=4)


def test_settings_take_their_actuator_from_the_registry():
    assert ACTUATORS["motor_speeds"] is actuators  # registered by its own module
    settings = EnvSettings.from_kwargs()
    assert settings.actuator == "motor_speeds" and settings.actuator_component is actuators
    twin = types.ModuleType("twin_actuator")
    twin.__dict__.update({name: getattr(actuators, name) for name in _ACTUATOR_INTERFACE})
    register_actuator("twin", twin)
    try:
        assert dataclasses.replace(settings, actuator="twin").actuator_component is twin
    finally:
        del ACTUATORS["twin"]
    with pytest.raises(ValueError, match=r"^action must be one of .*'motor_speeds'.*, got 'twin'$"):
        dataclasses.replace(settings, actuator="twin")


def test_registering_an_actuator_without_its_interface_gives_one_line():
    partial = types.ModuleType("partial_actuator")
    partial.__dict__.update({name: getattr(actuators, name) for name in ("NAME", "ACTION_SIZE", "command_s")})
    with pytest.raises(ValueError) as err:
        register_actuator("partial", partial)
    assert str(err.value) == (
        "actuator module partial_actuator lacks ROW, ROW_SIZE, STATE, STATE_SIZE, LOOP_HZ, check_model, substep_s, "
        "begin_s, hover_action_s (see docs/extending.md)"
    )
    assert "partial" not in ACTUATORS


def test_registering_a_task_without_its_interface_gives_one_line():
    partial = types.ModuleType("partial_task")
    partial.__dict__.update({name: getattr(hover_yaw_task, name) for name in ("NAME", "SETTINGS", "WEIGHTS")})
    with pytest.raises(ValueError) as err:
        register_task("partial", partial)
    assert str(err.value).startswith("task module partial_task lacks REWARD_TERMS, NUM_TERMS, ")
    assert str(err.value).endswith(", reward_terms_s (see docs/extending.md)")
    assert "partial" not in TASKS


def test_a_task_with_a_termination_reason_of_its_own_names_it_in_the_single_and_the_vector_env():
    import landed_scratch_task

    register_task("landed_scratch", landed_scratch_task)
    options = {"position": (0.0, 0.0, 1.0), "velocity": (0.0, 0.0, 0.0), "euler": (0.0, 0.0, 0.0)}
    fall = np.full(4, -1.0, dtype=np.float32)  # motors at their least: the vehicle sinks below 0.8 m
    env = gym.make("Quadcopter-v0", task="landed_scratch")
    env.reset(seed=0, options=options)
    steps = 0
    while steps < 200:
        _, _, terminated, truncated, info = env.step(fall)
        steps += 1
        if terminated or truncated:
            break
    assert terminated and info["termination"] == "landed"
    vector = QuadcopterVectorEnv(2, task="landed_scratch")
    vector.reset(seed=0, options=options)
    for _ in range(steps):
        _, _, vterminated, _, vinfo = vector.step(np.stack([fall, fall]))
    assert vterminated.all() and list(vinfo["termination"]) == ["landed", "landed"]
    # agents.evaluate's rollouts name it too (they fly the vector env's kernels).
    from agents.evaluate import rollout

    def falling(obs):
        return np.tile(fall, (len(obs), 1))

    flown = rollout(falling, {"task": "landed_scratch"}, episodes=3, seed=0)
    assert list(flown.termination) == ["landed"] * 3


def test_a_task_whose_settings_class_is_another_modules_is_refused_in_one_line():
    borrowed = types.ModuleType("borrowed_settings_task")
    borrowed.__dict__.update({k: v for k, v in vars(hover_yaw_task).items() if not k.startswith("__")})
    borrowed.SETTINGS = quadcopter_env.HoverTask  # would fly hover, silently, with hover's observation
    with pytest.raises(ValueError, match=r"^task module borrowed_settings_task: SETTINGS is .*HoverTask, another") as e:
        register_task("borrowed", borrowed)
    assert "\n" not in str(e.value) and "borrowed" not in TASKS


def test_every_simulator_function_that_reaches_a_component_is_rebuilt_by_compose():
    """compose rebinds ``task`` and ``actuator`` in the functions of _COMPOSED and the kernels only: a function
    that reaches a component and is in neither would compile with the hover task and the motor-speed actuator
    in every composition."""
    from quadcopter_env.engine import simulator

    functions = {
        name: value.py_func
        for name, value in vars(simulator).items()
        if hasattr(value, "py_func") and value.py_func.__module__ == simulator.__name__
    }
    kernel_names = {name for name, value in vars(simulator).items() if any(value is k for k in simulator._DEFAULT)}

    def names(f):  # globals a function reads, its nested functions' too
        found = set(f.__code__.co_names)
        for const in f.__code__.co_consts:
            if isinstance(const, types.CodeType):
                found |= set(const.co_names)
        return found

    reaching = {"task", "actuator"}
    while True:
        grown = reaching | {name for name, f in functions.items() if names(f) & reaching}
        if grown == reaching:
            break
        reaching = grown
    reaching -= {"task", "actuator"}
    assert reaching, "no simulator function reaches a component: the check would pass vacuously"
    assert reaching - kernel_names <= set(simulator._COMPOSED), sorted(
        reaching - kernel_names - set(simulator._COMPOSED)
    )
