"""Realism options: each against an independent reference (closed form, DOP853, sensors.py, statistics)."""

from __future__ import annotations

import dataclasses
import math
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from scipy.integrate import solve_ivp
from test_vector_env import assert_same

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.control.lqr import LagLQRController
from quadcopter_env.envs.env import QuadcopterEnv
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.layout import MEASUREMENTS, Layout, action_history_slice, observation_layout
from quadcopter_env.physics.dynamics import make_state, rk4_motor_step, rk4_step, state_derivative
from quadcopter_env.physics.params import COLUMNS, PRESETS, QuadParams
from quadcopter_env.sim import sensors
from quadcopter_env.sim.realism import RANDOMIZABLE, RANDOMIZE_PROFILES
from quadcopter_env.tasks.hover import action_from_motor_speeds, hover_action, observe

CF2X = PRESETS["cf2x"]
CF = PRESETS["crazyflie"]
RPM = 2.0 * math.pi / 60.0
LEVEL = {"position": (0.0, 0.0, 1.0), "velocity": (0.0, 0.0, 0.0), "euler": (0.0, 0.0, 0.0), "body_rates": (0, 0, 0)}
ALL_ON = {
    "model": "cf2x",
    "disturbance": {"force_sigma_N": 0.01, "torque_sigma_Nm": 2e-5, "gust_sigma_N": 0.005, "gust_tau_s": 0.3},
    "observation": "rotation_matrix",
    "action_history": 3,
    "observation_noise": "l2f",
    "observation_delay_steps": 2,
    "randomize": "cf2x",
}
# One option at a time (on cf2x), for the checkers and the single == vector comparison.
EACH = {
    "motor_lag": {"model": "cf2x"},
    "disturbance": {"disturbance": "l2f"},
    "gust": {"disturbance": {"gust_sigma_N": 0.01, "gust_tau_s": 0.5}},
    "rotation_matrix": {"observation": "rotation_matrix"},
    "imu": {"observation": "imu"},
    "history": {"action_history": 4},
    "noise": {"observation_noise": "l2f"},
    "delay": {"observation_delay_steps": 3},
    "randomize": {"randomize": "cf2x", "model": "cf2x"},
    # the integral of the observed error: noisy and delayed, before a history, and a bound it reaches
    "integral": {
        "position_error_integral": 0.02,
        "observation_noise": "l2f",
        "observation_delay_steps": 2,
        "action_history": 2,
        "disturbance": "l2f",
    },
    "all": ALL_ON,
}


# ------------------------------------------------------------------------------------------------
# The X airframe and the general inertia, against r x F and Euler's equations written here.

# Bitcraze numbering: position (x, y) / (L/sqrt 2) and spin seen from above (+1 counter-clockwise).
X_ROTORS = {"M1": ((1, -1), +1), "M2": ((-1, -1), -1), "M3": ((-1, 1), +1), "M4": ((1, 1), -1)}


def reference_moments(u2: np.ndarray, p: QuadParams) -> np.ndarray:
    """Body moments of squared motor speeds from each rotor's position and spin (independent of the kernel)."""
    d = p.arm_length / math.sqrt(2.0)
    moment = np.zeros(3)
    for (pos, spin), u in zip(X_ROTORS.values(), u2, strict=True):
        r = np.array([pos[0] * d, pos[1] * d, 0.0])
        moment += np.cross(r, [0.0, 0.0, p.k_force * u])
        moment[2] += -spin * p.k_torque * u  # the reaction opposes the rotor's spin
    return moment


def test_x_layout_sign_table():
    # Raising one motor: M1 front-right rolls -, pitches - (nose up), yaws -; and so on round the frame.
    expected = {"M1": (-1, -1, -1), "M2": (-1, 1, 1), "M3": (1, 1, -1), "M4": (1, -1, 1)}
    for j, name in enumerate(X_ROTORS):
        omega = np.full(4, CF2X.omega_hover)
        omega[j] *= 1.05
        d = state_derivative(make_state(p_N=(0, 0, 1)), omega, CF2X)
        assert tuple(np.sign(d[10:13]).astype(int)) == expected[name], name
        moment = reference_moments(omega**2, CF2X)
        np.testing.assert_allclose(d[10:13], moment / np.array(CF2X.inertia), rtol=1e-12, atol=1e-9)


def test_x_layout_hovers_at_the_hover_speed():
    d = state_derivative(make_state(p_N=(0, 0, 1)), np.full(4, CF2X.omega_hover), CF2X)
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    assert CF2X.omega_hover / RPM == pytest.approx(14475, abs=5)  # rl-tools' hover throttle 0.667 of 21702 rpm


def _euler_rhs(y, omega, p, inertia):
    """Rigid body with diagonal inertia, written independently: I w' = M - w x (I w)."""
    q, w = y[6:10] / np.linalg.norm(y[6:10]), y[10:13]
    qw, qx, qy, qz = q
    R = np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qw * qz), 2 * (qx * qz + qw * qy)],
            [2 * (qx * qy + qw * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qw * qx)],
            [2 * (qx * qz - qw * qy), 2 * (qy * qz + qw * qx), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )
    u2 = np.clip(omega, p.omega_min, p.omega_max) ** 2
    acc = R @ [0.0, 0.0, p.k_force * u2.sum() / p.mass] - [0.0, 0.0, p.g]
    inertia = np.asarray(inertia)
    dw = (reference_moments(u2, p) - np.cross(w, inertia * w)) / inertia
    dq = 0.5 * np.array(
        [
            -qx * w[0] - qy * w[1] - qz * w[2],
            qw * w[0] + qy * w[2] - qz * w[1],
            qw * w[1] + qz * w[0] - qx * w[2],
            qw * w[2] + qx * w[1] - qy * w[0],
        ]
    )
    return np.concatenate([y[3:6], acc, dq, dw])


def test_general_inertia_gyroscopic_motion_matches_dop853():
    # Strongly asymmetric inertia and fast rates: the gyroscopic coupling dominates the motion.
    p = dataclasses.replace(CF2X, inertia=(1.2e-5, 2.0e-5, 3.1e-5), motor_tau_up_s=0.0, motor_tau_down_s=0.0)
    x0 = make_state(p_N=(0, 0, 1), euler=(0.2, -0.1, 0.3), w_C=(8.0, -5.0, 12.0))
    omega = CF2X.omega_hover * np.array([1.02, 0.99, 1.01, 0.97])
    ref = solve_ivp(lambda t, y: _euler_rhs(y, omega, p, p.inertia), (0, 0.01), x0, "DOP853", rtol=1e-12, atol=1e-12)
    x1 = rk4_step(x0, omega, p, 0.01, substeps=8)
    y1 = ref.y[:, -1]
    y1[6:10] /= np.linalg.norm(y1[6:10])
    np.testing.assert_allclose(x1, y1, atol=1e-8)
    # Without the gyroscopic term the rates would barely change; with it they do by O(w^2 dI/I dt).
    assert np.abs(x1[10:13] - x0[10:13]).max() > 0.1


def test_inertia_is_validated_and_point_mass_is_the_default():
    assert CF.inertia is None and CF.inertia_diag == (CF.inertia_t, CF.inertia_t, CF.inertia_z)
    for bad in ((1.0, 2.0), (1.0, -1.0, 1.0), "abc"):
        with pytest.raises(ValueError, match="inertia"):
            dataclasses.replace(CF, inertia=bad)
    with pytest.raises(ValueError, match="layout"):
        dataclasses.replace(CF, layout="h")
    with pytest.raises(ValueError, match="motor_tau"):
        dataclasses.replace(CF, motor_tau_up_s=0.05)


# ------------------------------------------------------------------------------------------------
# Motor lag.


def _augmented_rhs(t, y, cmd, p):
    w = y[13:17]
    tau = np.where(cmd > w, p.motor_tau_up_s, p.motor_tau_down_s)
    return np.concatenate([_euler_rhs(y[:13], w, p, p.inertia), (cmd - w) / tau])


def test_motor_lag_step_matches_the_closed_form_and_the_augmented_ode():
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(20):
        x0 = make_state(
            p_N=(0, 0, 1), euler=rng.uniform(-0.35, 0.35, 3), v_N=rng.uniform(-0.5, 0.5, 3), w_C=rng.uniform(-3, 3, 3)
        )
        w0 = rng.uniform(CF2X.omega_min, CF2X.omega_max, 4)
        cmd = rng.uniform(CF2X.omega_min, CF2X.omega_max, 4)
        x1, w1 = rk4_motor_step(x0, w0, cmd, CF2X, 0.01, substeps=4)
        tau = np.where(cmd > w0, CF2X.motor_tau_up_s, CF2X.motor_tau_down_s)
        np.testing.assert_allclose(w1, cmd + (w0 - cmd) * np.exp(-0.01 / tau), rtol=1e-13)
        y0 = np.concatenate([x0, w0])
        ref = solve_ivp(_augmented_rhs, (0, 0.01), y0, "DOP853", rtol=1e-12, atol=1e-12, args=(cmd, CF2X))
        y1 = ref.y[:13, -1]
        y1[6:10] /= np.linalg.norm(y1[6:10])
        worst = max(worst, np.abs(x1 - y1).max())
    assert worst < 1e-6, worst


def test_env_motor_speeds_follow_the_lag_from_hover():
    env = QuadcopterEnv(model="cf2x")
    env.reset(seed=0, options=LEVEL)
    up = np.full(4, 0.9, dtype=np.float32)
    cmd = (up.astype(np.float64) + 1.0) * 0.5 * CF2X.omega_max
    w = np.full(4, CF2X.omega_hover)
    for step in range(1, 6):
        _, _, _, _, info = env.step(up)
        expected = cmd + (w - cmd) * math.exp(-0.01 * step / CF2X.motor_tau_up_s)
        np.testing.assert_allclose(info["motor_speeds_rad_s"], expected, rtol=1e-12)
    down = np.full(4, -1.0, dtype=np.float32)
    w_top = info["motor_speeds_rad_s"]
    _, _, _, _, info = env.step(down)
    np.testing.assert_allclose(info["motor_speeds_rad_s"], w_top * math.exp(-0.01 / CF2X.motor_tau_down_s), rtol=1e-12)


def test_cf2x_preset_values_and_sources():
    p = CF2X
    assert p.layout == "x" and p.inertia == (16.571710e-6, 16.655602e-6, 29.261652e-6)
    assert p.k_force * RPM**2 == pytest.approx(3.16e-10, rel=1e-12)
    assert p.k_torque / p.k_force == pytest.approx(0.005965, rel=1e-12)
    assert p.omega_max / RPM == pytest.approx(21702.0, rel=1e-12)
    assert 4 * p.k_force * p.omega_max**2 / (p.mass * p.g) == pytest.approx(2.25, abs=0.005)
    assert (p.motor_tau_up_s, p.motor_tau_down_s) == (0.0555, 0.2494)


# ------------------------------------------------------------------------------------------------
# Disturbances.


def test_constant_force_gives_velocity_change_f_t_over_m():
    force = np.array([0.004, -0.003, 0.002])
    x0 = make_state(p_N=(0, 0, 1))
    x1 = rk4_step(x0, np.full(4, CF.omega_hover), CF, 0.5, substeps=50, disturbance=np.r_[force, 0, 0, 0])
    np.testing.assert_allclose(x1[3:6], force * 0.5 / CF.mass, rtol=1e-12)
    np.testing.assert_allclose(x1[6:13], x0[6:13], atol=1e-15)


def test_env_disturbance_is_drawn_per_episode_and_acts_as_f_t_over_m():
    env = QuadcopterEnv(model="crazyflie", disturbance={"force_sigma_N": 0.01})
    hover = np.full(4, hover_action(CF.omega_hover, CF.omega_min, CF.omega_max), dtype=np.float32)
    forces = []
    for seed in range(200):
        _, info = env.reset(seed=seed, options=LEVEL)
        forces.append(info["disturbance"])
        if seed == 0:
            x0 = info["state"]
            _, _, _, _, step_info = env.step(hover)
            f = info["disturbance"][:3]
            # Against the same step without the force: the hover action's float32 rounding leaves a tiny thrust
            # excess, the same in both.
            undisturbed = rk4_step(x0, step_info["motor_speeds_rad_s"], CF, 0.01, substeps=4)
            np.testing.assert_allclose(step_info["state"][3:6] - undisturbed[3:6], f * 0.01 / CF.mass, rtol=1e-9)
    forces = np.array(forces)
    assert np.all(forces[:, 3:] == 0.0)
    assert abs(forces[:, :3].mean()) < 4 * 0.01 / math.sqrt(600)
    assert forces[:, :3].std() == pytest.approx(0.01, rel=0.15)


def test_gust_is_an_ornstein_uhlenbeck_process_with_its_sigma_and_correlation():
    sigma, tau = 0.01, 0.2
    envs = QuadcopterVectorEnv(
        64, model="crazyflie", disturbance={"gust_sigma_N": sigma, "gust_tau_s": tau}, autoreset_mode="SameStep"
    )
    envs.reset(seed=0, options=LEVEL)
    hover = np.full((64, 4), hover_action(CF.omega_hover, CF.omega_min, CF.omega_max), dtype=np.float32)
    gusts = []
    for _ in range(40):
        _, _, _, _, infos = envs.step(hover)
        gusts.append(infos["disturbance"][:, :3].copy())
    g = np.array(gusts)  # (steps, envs, 3)
    assert g.std() == pytest.approx(sigma, rel=0.1)
    lag = 10  # 0.1 s: correlation exp(-0.1 / 0.2)
    corr = np.mean(g[lag:] * g[:-lag]) / np.mean(g * g)
    assert corr == pytest.approx(math.exp(-lag * 0.01 / tau), abs=0.08)


# ------------------------------------------------------------------------------------------------
# Observations: noise, delay, history, IMU, rotation matrix.


def test_observation_noise_has_its_mean_and_sigma():
    env = QuadcopterEnv(observation_noise="l2f", episode_seconds=100.0)
    _, _ = env.reset(seed=1, options=LEVEL)
    hover = np.full(4, hover_action(CF.omega_hover, CF.omega_min, CF.omega_max), dtype=np.float32)
    residuals = []
    for _ in range(2000):
        obs, _, _, _, info = env.step(hover)
        residuals.append(obs - observe(info["state"], np.array([0.0, 0.0, 1.0])))
    r = np.array(residuals, dtype=np.float64)
    sigma = np.repeat([1e-3, 2e-3, 1e-3, 2e-3], 3)  # angles, rates, position, velocity
    n = r.shape[0]
    assert np.all(np.abs(r.mean(axis=0)) < 5 * sigma / math.sqrt(n))
    np.testing.assert_allclose(r.std(axis=0), sigma, rtol=5 * math.sqrt(1 / (2 * n)) + 1e-3)


def test_delay_and_action_history_contents():
    k, K = 3, 4
    env = QuadcopterEnv(observation_delay_steps=k, action_history=K)
    obs, info = env.reset(seed=5)
    first = observe(info["state"], np.array([0.0, 0.0, 1.0])).astype(np.float32)
    h = np.float32(hover_action(CF.omega_hover, CF.omega_min, CF.omega_max))
    np.testing.assert_array_equal(obs[:12], first)
    np.testing.assert_array_equal(obs[12:], np.full(4 * K, h))
    rng = np.random.default_rng(0)
    states, actions = [info["state"]], []
    for t in range(1, 12):
        a = (h + 0.05 * rng.uniform(-1, 1, 4)).astype(np.float32)
        obs, _, _, _, info = env.step(a)
        states.append(info["state"])
        actions.append(a)
        seen = observe(states[max(0, t - k)], np.array([0.0, 0.0, 1.0])).astype(np.float32)
        np.testing.assert_array_equal(obs[:12], seen)
        past = ([np.full(4, h)] * K + actions)[-K:]
        np.testing.assert_array_equal(obs[12:], np.concatenate(past).astype(np.float32))


def test_the_action_history_is_the_last_block_of_every_observation():
    """``layout.action_history_slice`` (what the policies' readers of the history take) is the history block of
    every observation the env can declare: each mode, with and without the integral, with a task's block."""
    task = Layout("one_entry_task", (("yaw_error_rad", 1),))
    for mode in MEASUREMENTS:
        for integral in (False, True):
            for k in (0, 1, 3):
                for layout in (observation_layout(mode, integral, k), observation_layout(mode, integral, k, task)):
                    assert action_history_slice(layout.size, k) == layout["action_history"], (mode, integral, k)
    env = QuadcopterEnv(observation="imu", action_history=2, position_error_integral=0.5)
    obs, _ = env.reset(seed=1)
    h = np.float32(hover_action(CF.omega_hover, CF.omega_min, CF.omega_max))
    np.testing.assert_array_equal(obs[action_history_slice(obs.shape[0], 2)], np.full(8, h))


def _integral_reference(observed_errors: np.ndarray, dt: float, bound: float, radius: float = math.inf) -> np.ndarray:
    """The clipped running sum of ``observed_errors`` (T, 3) x dt, 0 at the first observation; an error
    farther than ``radius`` from the target adds nothing."""
    total, out = np.zeros(3), [np.zeros(3)]
    for e in observed_errors[1:]:
        e = e.astype(np.float64)
        if e[0] * e[0] + e[1] * e[1] + e[2] * e[2] <= radius * radius:
            total = np.clip(total + e * dt, -bound, bound)
        out.append(total)
    return np.array(out)


@pytest.mark.parametrize("observation", ["euler", "rotation_matrix"])
def test_position_error_integral_is_the_clipped_sum_of_the_observed_errors(observation):
    bound, K = 0.01, 2
    kwargs = {**EACH["integral"], "position_error_integral": bound, "observation": observation}
    env = QuadcopterEnv(**kwargs, episode_seconds=0.6)
    size = {"euler": 12, "rotation_matrix": 18}[observation]
    assert env.observation_space.shape == (size + 3 + 4 * K,)
    np.testing.assert_array_equal(env.observation_space.high[size : size + 3], np.float32(bound))
    rng = np.random.default_rng(3)
    for episode in range(2):
        obs, _ = env.reset(seed=11 if episode == 0 else None)
        seen, actions, done = [obs], [], False
        while not done:
            a = (0.3 + 0.2 * rng.uniform(-1, 1, 4)).astype(np.float32)
            obs, _, terminated, truncated, _ = env.step(a)
            seen.append(obs)
            actions.append(a)
            done = terminated or truncated
        seen = np.array(seen)
        integral = _integral_reference(seen[:, size - 6 : size - 3], env.settings.dt, bound)
        np.testing.assert_array_equal(seen[:, size : size + 3], integral.astype(np.float32))
        assert np.all(integral[0] == 0.0) and np.any(np.abs(integral) == bound)  # starts at 0, reaches the clip
        np.testing.assert_array_equal(seen[-1, size + 3 :], np.concatenate(actions[-K:]))  # history after it


@pytest.mark.parametrize("observation", ["euler", "rotation_matrix"])
def test_the_integral_radius_holds_the_integral_while_the_observed_error_is_beyond_it(observation):
    bound, radius = 0.5, 0.3
    kwargs = {**EACH["integral"], "position_error_integral": bound, "observation": observation}
    env = QuadcopterEnv(
        **kwargs, model="cf2x", position_error_integral_radius_m=radius, episode_seconds=2.0, start_position_m=0.4
    )
    size = {"euler": 12, "rotation_matrix": 18}[observation]
    lqr = LagLQRController(CF2X, dt=env.settings.dt, observation=observation, action_history=2)
    inside = beyond = 0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        seen, done = [obs], False
        lqr.reset(1)
        while not done:
            obs, _, terminated, truncated, _ = env.step(lqr(obs))
            seen.append(obs)
            done = terminated or truncated
        seen = np.array(seen)
        errors = seen[:, size - 6 : size - 3]
        integral = _integral_reference(errors, env.settings.dt, bound, radius)
        np.testing.assert_array_equal(seen[:, size : size + 3], integral.astype(np.float32))
        far = np.linalg.norm(errors[1:].astype(np.float64), axis=1) > radius
        beyond, inside = beyond + far.sum(), inside + (~far).sum()
    assert beyond > 20 and inside > 20  # both branches flown: it starts beyond the radius and settles within it


def test_position_error_integral_restarts_at_every_autoreset():
    n, bound = 3, 0.5
    kwargs = {**EACH["integral"], "position_error_integral": bound, "episode_seconds": 0.2}
    for mode in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
        envs = QuadcopterVectorEnv(n, autoreset_mode=mode, **kwargs)
        obs, _ = envs.reset(seed=4)
        seen, dt = [[o] for o in obs], envs.settings.dt
        np.testing.assert_array_equal(obs[:, 12:15], 0.0)
        starts, pending = 0, np.zeros(n, bool)
        for _ in range(65):
            obs, _, term, trunc, infos = envs.step(np.full((n, 4), 0.2, np.float32))
            for i in range(n):
                ended = term[i] or trunc[i]
                if pending[i] or (ended and mode == AutoresetMode.SAME_STEP):
                    last = infos["final_obs"][i] if ended else None
                    if last is not None:
                        seen[i].append(last)
                    ref = _integral_reference(np.array(seen[i])[:, 6:9], dt, bound)
                    np.testing.assert_array_equal(np.array(seen[i])[:, 12:15], ref.astype(np.float32))
                    np.testing.assert_array_equal(obs[i, 12:15], 0.0)  # the new episode starts at 0
                    seen[i], pending[i] = [obs[i]], False
                    starts += 1
                    continue
                seen[i].append(obs[i])
                pending[i] = ended
        assert starts >= 2 * n


@pytest.mark.parametrize("radius", [None, 0.4])
def test_parallel_kernel_equals_the_serial_one_with_the_position_error_integral(monkeypatch, radius):
    import numba

    from quadcopter_env.envs import vector_env

    if numba.get_num_threads() < 2:
        pytest.skip("Numba has one thread here: parallel=True always steps with the serial kernel")
    n = 64
    monkeypatch.setattr(vector_env, "PARALLEL_MIN_VEHICLES_PER_THREAD", 8)  # let 64 vehicles take the threads
    kwargs = {**EACH["integral"], "episode_seconds": 0.25, "position_error_integral_radius_m": radius}
    serial = QuadcopterVectorEnv(n, **kwargs)
    threaded = QuadcopterVectorEnv(n, parallel=True, **kwargs)
    threaded._kernels = vector_env.FasterKernel(candidates=(1,))
    assert_same(serial.reset(seed=1), threaded.reset(seed=1))
    actions = np.random.default_rng(2).uniform(-0.3, 0.9, (40, n, 4)).astype(np.float32)
    for a in actions:
        assert_same(serial.step(a), threaded.step(a))
    assert threaded._kernels.calls == [0, 40]


def test_imu_observation_equals_the_sensor_model_of_the_same_state():
    config = sensors.SensorConfig(gyro_fs_sel=3, accel_fs_sel=2, noise="none")
    env = QuadcopterEnv(model="cf2x", observation="imu", imu=config)
    obs, info = env.reset(seed=2)
    rng = np.random.default_rng(1)
    for _ in range(30):
        reading = sensors.measure(info["state"], info["motor_speeds_rad_s"], CF2X, config)
        accel = reading.accel_counts / config.accel_lsb_per_g * CF2X.g
        gyro = reading.gyro_counts / config.gyro_lsb_per_dps * math.pi / 180.0
        np.testing.assert_allclose(obs[:3], accel, rtol=1e-6, atol=1.5 * CF2X.g / config.accel_lsb_per_g)
        np.testing.assert_allclose(obs[3:6], gyro, rtol=1e-6, atol=1.5 / config.gyro_lsb_per_dps * math.pi / 180)
        np.testing.assert_allclose(obs[6:9], info["state"][0:3] - [0, 0, 1], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(obs[9:12], info["state"][3:6], rtol=1e-6, atol=1e-7)
        action = action_from_motor_speeds(CF2X.omega_hover * rng.uniform(0.9, 1.1, 4), CF2X)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset()


def test_imu_noise_has_the_datasheet_sigma():
    env = QuadcopterEnv(model="crazyflie", observation="imu", episode_seconds=100.0)
    env.reset(seed=3, options=LEVEL)
    hover = np.full(4, hover_action(CF.omega_hover, CF.omega_min, CF.omega_max), dtype=np.float32)
    gyro = np.array([env.step(hover)[0][3:6] for _ in range(3000)], dtype=np.float64)
    sigma_rad_s = sensors.GYRO_NOISE_DENSITY_DPS_RTHZ * math.sqrt(50.0) * math.pi / 180
    # Quantisation (1/16.4 dps steps) adds its own variance, step^2 / 12.
    step = 1 / 16.4 * math.pi / 180
    assert gyro.std() == pytest.approx(math.sqrt(sigma_rad_s**2 + step**2 / 12), rel=0.1)


def test_rotation_matrix_observation():
    env = QuadcopterEnv(observation="rotation_matrix")
    obs, info = env.reset(seed=4)
    from quadcopter_env.physics.rotations import rotmat_from_quat

    x = info["state"]
    np.testing.assert_allclose(obs[:9], rotmat_from_quat(x[6:10]).reshape(9), atol=1e-7)
    np.testing.assert_allclose(obs[9:12], x[10:13], rtol=1e-6)
    np.testing.assert_allclose(obs[12:15], x[0:3] - [0, 0, 1], atol=1e-7)
    assert env.observation_space.shape == (18,)


# ------------------------------------------------------------------------------------------------
# Randomisation.


def test_randomized_parameters_lie_in_their_ranges_cover_them_and_are_recorded():
    ranges = RANDOMIZE_PROFILES["cf2x"]
    envs = QuadcopterVectorEnv(256, model="cf2x", randomize="cf2x")
    _, infos = envs.reset(seed=0)
    drawn = infos["episode_params"]
    for name, (lo, hi) in ranges.items():
        if name == "thrust_to_weight":
            p = drawn
            values = 4 * p[:, COLUMNS.index("k_force")] * p[:, COLUMNS.index("omega_max")] ** 2
            values = values / (p[:, COLUMNS.index("mass")] * p[:, COLUMNS.index("g")])
        else:
            values = drawn[:, COLUMNS.index(name)]
        assert np.all((values >= lo * (1 - 1e-12)) & (values <= hi * (1 + 1e-12))), name
        assert values.min() < lo + 0.05 * (hi - lo) and values.max() > hi - 0.05 * (hi - lo), name
    ep = envs.episode_params
    np.testing.assert_array_equal(ep.mass, drawn[:, COLUMNS.index("mass")])
    assert set(ranges) <= set(RANDOMIZABLE)


def test_inertia_scale_on_the_point_mass_and_the_hover_action_follow_the_draws():
    env = QuadcopterEnv(model="crazyflie", randomize={"inertia_scale": (2.0, 2.0), "mass": (0.03, 0.03)})
    _, info = env.reset(seed=0)
    p = env.episode_params
    L = CF.arm_length
    assert p.inertia == pytest.approx((2 * 0.5 * 0.03 * L * L, 2 * 0.5 * 0.03 * L * L, 2 * 0.03 * L * L), rel=1e-14)
    np.testing.assert_allclose(info["motor_speeds_rad_s"], p.omega_hover, rtol=1e-14)


# ------------------------------------------------------------------------------------------------
# Contract: determinism, single == vector, checkers, pickling, errors.


def _run_single(kwargs, seed, actions):
    env = gym.make("Quadcopter-v0", **kwargs)
    obs, info = env.reset(seed=seed)
    out = [(obs, info)]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, terminated, truncated, info))
        if terminated or truncated:
            obs, info = env.reset()
            out.append((obs, info))
    return out


def test_same_seed_same_trajectory_with_every_option():
    actions = list(np.random.default_rng(0).uniform(-0.2, 0.8, (150, 4)).astype(np.float32))
    kwargs = {**ALL_ON, "episode_seconds": 0.3}
    assert_same(_run_single(kwargs, 7, actions), _run_single(kwargs, 7, actions))


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
@pytest.mark.parametrize("name", ["all", "imu", "gust", "integral"])
def test_sub_env_i_equals_single_env_seeded_seed_plus_i(mode, name):
    n, seed, steps = 3, 40, 90
    kwargs = {**EACH[name], "episode_seconds": 0.25}
    rng = np.random.default_rng(1)
    actions = rng.uniform(-0.3, 0.9, (steps, n, 4)).astype(np.float32)
    envs = QuadcopterVectorEnv(n, autoreset_mode=mode, **kwargs)
    obs_v, infos_v = envs.reset(seed=seed)
    singles = [gym.make("Quadcopter-v0", **kwargs).unwrapped for _ in range(n)]
    obs_s = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.array(obs_s))
    pending = [False] * n
    for t in range(steps):
        obs_v, rew_v, term_v, trunc_v, infos_v = envs.step(actions[t])
        for i, env in enumerate(singles):
            if pending[i]:  # next-step mode: this step only resets sub-env i
                obs, info = env.reset()
                pending[i] = False
                assert_same(obs, obs_v[i])
                assert_same(info["state"], infos_v["state"][i])
                continue
            obs, rew, term, trunc, info = env.step(actions[t, i])
            assert rew == rew_v[i] and term == term_v[i] and trunc == trunc_v[i], (t, i)
            ended_here = (term or trunc) and mode == AutoresetMode.SAME_STEP
            end = infos_v["final_info"] if ended_here else infos_v
            assert_same(info["state"], end["state"][i])
            assert_same(info["motor_speeds_rad_s"], end["motor_speeds_rad_s"][i])
            if term or trunc:
                if mode == AutoresetMode.SAME_STEP:
                    assert_same(obs, infos_v["final_obs"][i])
                    obs, info = env.reset()
                    assert_same(info["state"], infos_v["state"][i])
                else:
                    pending[i] = True
            assert_same(obs, obs_v[i])
            for key in ("disturbance", "episode_params"):
                if key in info:
                    assert_same(info[key], infos_v[key][i])


@pytest.mark.parametrize("name", list(EACH))
def test_checkers_pass_with_each_option(name):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*(unbounded|infinite|Box).*")
        check_env(gym.make("Quadcopter-v0", **EACH[name]).unwrapped, skip_render_check=True)
        sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
        sb3_checker.check_env(QuadcopterEnv(**EACH[name]), warn=False)


def test_sb3_adapter_runs_every_option():
    from quadcopter_env.envs.sb3 import QuadcopterSB3VecEnv

    venv = QuadcopterSB3VecEnv(4, seed=0, **ALL_ON)
    obs = venv.reset()
    assert obs.shape == (4, 18 + 12)
    for _ in range(30):
        obs, _, _, _ = venv.step(np.zeros((4, 4), dtype=np.float32))
    assert np.all(np.isfinite(obs))


def test_pickled_envs_continue_the_same_trajectory():
    env = QuadcopterEnv(**ALL_ON)
    env.reset(seed=3)
    for _ in range(5):
        env.step(np.zeros(4, dtype=np.float32))
    twin = pickle.loads(pickle.dumps(env))
    a = np.full(4, 0.3, dtype=np.float32)
    for _ in range(10):
        assert_same(env.step(a), twin.step(a))
    envs = QuadcopterVectorEnv(2, **ALL_ON)
    envs.reset(seed=3)
    twin_v = pickle.loads(pickle.dumps(envs))
    for _ in range(10):
        assert_same(envs.step(np.full((2, 4), 0.3)), twin_v.step(np.full((2, 4), 0.3)))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"observation": "quaternion"}, r"observation must be one of 'euler', 'rotation_matrix', 'imu'"),
        ({"action_history": -1}, r"action_history must be an integer >= 0"),
        ({"action_history": 1.5}, r"action_history must be an integer >= 0"),
        ({"observation_delay_steps": "2"}, r"observation_delay_steps must be an integer >= 0"),
        ({"observation_noise": "loud"}, r"observation_noise must be None, one of 'l2f'"),
        ({"observation_noise": {"position": 1.0}}, r"unknown observation_noise key"),
        ({"observation_noise": {"position_m": -1.0}}, r"observation_noise position_m must be a finite number >= 0"),
        ({"disturbance": {"gust_tau_s": 0.0}}, r"disturbance gust_tau_s must be a finite number > 0"),
        ({"disturbance": 3}, r"disturbance must be None, one of 'l2f'"),
        ({"randomize": {"weight": (1, 2)}}, r"unknown randomize key 'weight'"),
        ({"randomize": {"mass": (0.03, 0.02)}}, r"randomize 'mass' must be a pair \(low, high\)"),
        ({"randomize": {"motor_tau_up_s": (0.05, 0.09)}}, r"give both motor_tau_up_s and motor_tau_down_s"),
        ({"imu": "icm"}, r"imu must be a quadcopter_env.sim.sensors.SensorConfig"),
        ({"position_error_integral": 0.0}, r"position_error_integral must be a finite number > 0"),
        ({"position_error_integral": "0.5"}, r"position_error_integral must be a finite number > 0"),
        ({"position_error_integral": True}, r"position_error_integral must be a finite number > 0"),
        ({"position_error_integral_radius_m": 0.2}, r"position_error_integral_radius_m needs position_error_integral"),
        (
            {"position_error_integral": 0.5, "position_error_integral_radius_m": 0.0},
            r"position_error_integral_radius_m must be a finite number > 0",
        ),
    ],
)
def test_bad_option_values_are_rejected_at_construction(kwargs, match):
    for make in (QuadcopterEnv, lambda **kw: QuadcopterVectorEnv(2, **kw)):
        with pytest.raises(ValueError, match=match) as err:
            make(**kwargs)
        assert "\n" not in str(err.value)
