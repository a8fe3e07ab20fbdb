"""The geometric tracking controller: its mixer against the dynamics, and its closed loop on a figure-eight
in closed form (no env: the reference and the vehicle are simulated here), with the cf2x motor lag."""

from __future__ import annotations

import numpy as np
import pytest

from quadcopter_env.actuators.motor_speeds import motor_speeds_from_action
from quadcopter_env.control.geometric import GeometricController, GeometricGains, MotorLagPredictor, mixer_matrix
from quadcopter_env.physics.dynamics import make_state, rk4_motor_step, state_derivative
from quadcopter_env.physics.params import resolve_params
from quadcopter_env.physics.rotations import rotmat_from_quat

CF2X = resolve_params("cf2x")
DT_S = 0.01


def figure8(t_s: float, size_m: float, period_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 1:2 Lissajous at 1 m height: position, velocity, acceleration (frame N)."""
    w = 2.0 * np.pi / period_s
    s1, c1, s2, c2 = np.sin(w * t_s), np.cos(w * t_s), np.sin(2 * w * t_s), np.cos(2 * w * t_s)
    return (
        np.array([size_m * s1, 0.5 * size_m * s2, 1.0]),
        np.array([size_m * w * c1, size_m * w * c2, 0.0]),
        np.array([-size_m * w * w * s1, -2.0 * size_m * w * w * s2, 0.0]),
    )


def fly(controller: GeometricController, period_s: float, seconds: float = 15.0, feed_forward: bool = True) -> float:
    """RMS position error (m) over the last 5 s of a figure-eight of 1 m, from an offset, tilted start."""
    controller.reset(1)
    p0, v0, _ = figure8(0.0, 1.0, period_s)
    x = make_state(p0 + np.array([0.1, -0.1, 0.1]), v0, (0.1, -0.1, 0.2), (0.0, 0.0, 0.0))[None]
    omega = np.full((1, 4), CF2X.omega_hover)
    errors = []
    for k in range(round(seconds / DT_S)):
        p_ref, v_ref, a_ref = figure8(k * DT_S, 1.0, period_s)
        R = rotmat_from_quat(x[:, 6:10])
        a = a_ref[None] if feed_forward else np.zeros((1, 3))
        action = controller.action(R, x[:, 10:13], x[:, 0:3] - p_ref, x[:, 3:6] - v_ref, a)
        x, omega = rk4_motor_step(x, omega, motor_speeds_from_action(action, CF2X), CF2X, DT_S, 4)
        assert np.all(np.isfinite(x)) and x[0, 2] > 0.0, f"crashed at {k * DT_S:.2f} s"
        errors.append(np.linalg.norm(x[0, 0:3] - figure8((k + 1) * DT_S, 1.0, period_s)[0]))
    return float(np.sqrt(np.mean(np.square(errors[-round(5.0 / DT_S) :]))))


@pytest.mark.parametrize("model", ["crazyflie", "cf2x"])
def test_the_mixer_gives_the_thrust_and_torque_of_the_dynamics(model):
    p = resolve_params(model)
    omega = np.array([1400.0, 1550.0, 1620.0, 1480.0])
    thrust_N, *torque_C = mixer_matrix(p) @ omega**2
    dx = state_derivative(make_state(), omega, p)
    assert dx[5] == pytest.approx(thrust_N / p.mass - p.g, rel=1e-12)
    J = np.asarray(p.inertia_diag)
    np.testing.assert_allclose(dx[10:13] * J, torque_C, rtol=1e-12, atol=1e-15)


def test_the_lag_prediction_follows_the_motor_model():
    motors = MotorLagPredictor(CF2X, DT_S)
    motors.reset(1)
    cmd = np.array([[2000.0, 1000.0, 1515.9, 1800.0]])
    motors.advance(cmd)
    x0 = make_state((0.0, 0.0, 1.0))[None]
    _, omega = rk4_motor_step(x0, np.full((1, 4), CF2X.omega_hover), cmd, CF2X, DT_S, 4)
    np.testing.assert_allclose(motors.omega_rad_s, omega, rtol=1e-9)


def test_it_tracks_a_figure_eight_with_the_cf2x_motor_lag():
    controller = GeometricController(CF2X, DT_S)
    slow, fast = fly(controller, 6.0), fly(controller, 4.0)  # peak speeds 1.5 and 2.2 m/s
    assert slow < 0.03 and fast < 0.08
    assert fast > slow  # a faster reference is harder to track


def test_the_feed_forward_is_what_makes_it_track():
    controller = GeometricController(CF2X, DT_S)
    assert fly(controller, 4.0) < 0.5 * fly(controller, 4.0, feed_forward=False)


def test_bad_gains_and_periods_are_refused_in_one_line():
    with pytest.raises(ValueError, match="gain position must be 3 finite numbers"):
        GeometricGains(position=(1.0, 2.0))
    with pytest.raises(ValueError, match="dt must be a period"):
        GeometricController(CF2X, dt=0.0)


def test_as_a_baseline_it_passes_the_hover_suites_and_recovers_more_throws_than_lqr_lag():
    """``geometric`` through agents.evaluate's suites (100 held-out episodes each). Measured on the AMD EPYC:
    nominal cf2x 100, robust 99, thrown 58/100 (``lqr_lag`` 100, 99, 15)."""
    from agents.evaluate import SUITES, evaluate_controller, suite_env_kwargs
    from agents.policies import load_controller

    successes = {}
    for suite in ("nominal", "robust", "thrown"):
        own = {"model": "cf2x", **({"observation": "rotation_matrix"} if suite == "thrown" else {})}
        for name in ("geometric", "lqr_lag"):
            controller, env_kwargs = load_controller(name, suite_env_kwargs(SUITES[suite], own))
            result = evaluate_controller(controller, env_kwargs, seed=SUITES[suite].seed, name=name)
            successes[suite, name] = result.successes
    assert successes["nominal", "geometric"] >= 95 and successes["robust", "geometric"] >= 95, successes
    assert successes["thrown", "geometric"] > 2 * successes["thrown", "lqr_lag"], successes


def test_it_reads_the_euler_and_the_rotation_matrix_observation_alike():
    from quadcopter_env.envs.env import EnvSettings
    from quadcopter_env.envs.vector_env import QuadcopterVectorEnv

    actions = []
    for observation in ("euler", "rotation_matrix"):
        settings = EnvSettings.from_kwargs(model="cf2x", observation=observation)
        env = QuadcopterVectorEnv(8, model="cf2x", observation=observation)
        obs, _ = env.reset(seed=5)
        controller = GeometricController(CF2X, settings.dt, observation=settings.observation_layout)
        actions.append([controller(obs)])
        for _ in range(3):
            obs, *_ = env.step(actions[-1][-1])
            actions[-1].append(controller(obs))
        env.close()
    np.testing.assert_allclose(actions[0], actions[1], rtol=0, atol=1e-4)  # float32 observations of one state


def test_an_observation_without_the_attitude_is_refused_in_one_line():
    from quadcopter_env.envs.env import EnvSettings

    layout = EnvSettings.from_kwargs(model="cf2x", observation="imu").observation_layout
    with pytest.raises(ValueError, match="the geometric controller reads the attitude"):
        GeometricController(CF2X, observation=layout)


def test_a_baseline_is_refused_for_another_action_in_one_line():
    from agents.policies import load_controller

    for name in ("geometric", "lqr_lag"):
        with pytest.raises(ValueError, match=f"baseline '{name}' commands motor speeds, not action='ctbr'"):
            load_controller(name, {"model": "cf2x", "action": "ctbr"})
