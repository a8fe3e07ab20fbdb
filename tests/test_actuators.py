"""The Crazyflie command interfaces: ``action="pwm"`` and ``action="ctbr"`` against a transcription of the firmware.

tests/firmware_reference.py is the firmware's C code in plain Python; the compiled actuators must follow it
tick by tick. Each new actuator is one composition with the hover task (two kernels each: the single env's
and the serial vector env's), so every test here flies short episodes.
"""

from __future__ import annotations

import math

import firmware_reference as ref
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from test_vector_env import assert_same

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators import ctbr as actuator_ctbr
from quadcopter_env.actuators import pwm as actuator_pwm
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.params import PRESETS

CF2X = PRESETS["cf2x"]
DEG = 180.0 / math.pi
AT_REST = {"position": [0.0, 0.0, 1.0], "velocity": [0.0, 0.0, 0.0], "euler": [0.0, 0.0, 0.0], "body_rates": [0, 0, 0]}


# ----------------------------------------------------------------------------------------------------
# The rate loop against the transcription


def _compiled_ticks(thrust: float, setpoints: np.ndarray, gyro_dps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Motor commands and PID integrals of the compiled rate loop, tick by tick, from a reset."""
    state = np.zeros(actuator_ctbr.STATE_SIZE)
    actuator_ctbr.begin_s(np.zeros(0), state, np.zeros(0))
    layout = actuator_ctbr.STATE
    motors, integrals = [], []
    for sp, g in zip(setpoints, gyro_dps, strict=True):
        state[layout["thrust_counts"]] = thrust
        state[layout["rate_setpoint_dps"]] = sp
        actuator_ctbr.rate_loop_s(state, g[0] / DEG, g[1] / DEG, g[2] / DEG)
        motors.append(state[layout["motor_counts"]].copy())
        integrals.append(state[layout["pid_integral_deg"]].copy())
    return np.array(motors), np.array(integrals)


def _reference_ticks(thrust: float, setpoints: np.ndarray, gyro_dps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    controller = ref.RateController()
    controller.reset()
    motors, integrals = [], []
    for sp, g in zip(setpoints, gyro_dps, strict=True):
        # The transcription's setpoint is the firmware's: w_x, -w_y, w_z (the actuator's state holds it so).
        control = controller.tick(thrust, tuple(sp), tuple(g))
        motors.append(ref.power_distribution_cap(ref.power_distribution_legacy(*control)))
        integrals.append([controller.roll.integ, controller.pitch.integ, controller.yaw.integ])
    return np.array(motors, dtype=np.float64), np.array(integrals)


def _scenario(kind: str, ticks: int = 400) -> tuple[np.ndarray, np.ndarray]:
    """Setpoints (firmware frame, deg/s) and gyro readings (body frame, deg/s) per 2 ms tick."""
    t = np.arange(ticks) * fw.RATE_DT_S
    gyro = np.zeros((ticks, 3))
    if kind == "step":  # setpoint steps at tick 20; the vehicle answers with a first-order lag
        sp = np.where(t[:, None] >= 0.04, [30.0, -20.0, 15.0], 0.0)
        gyro = np.array([30.0, 20.0, 15.0]) * np.clip(1 - np.exp(-(t[:, None] - 0.04) / 0.05), 0, None)
    elif kind == "ramp":  # setpoints ramp at 200, 150, 50 deg/s^2; the vehicle lags 20 ms behind
        sp = np.stack([200 * t, -150 * t, 50 * t], axis=1)
        gyro = np.stack([200 * (t - 0.02), 150 * (t - 0.02), 50 * (t - 0.02)], axis=1).clip(0, None)
    elif kind == "windup":  # a sustained error the vehicle never answers: the integral limit
        sp = np.tile([100.0, 100.0, 300.0], (ticks, 1))  # 0.8 s: 80 deg and 240 deg unclamped
    elif kind == "saturate":  # errors beyond int16 through Kp alone, and a D kick
        sp = np.tile([400.0, -400.0, 500.0], (ticks, 1))
        gyro[ticks // 2 :] = [-300.0, 250.0, -200.0]
    else:
        raise AssertionError(kind)
    return sp, gyro


@pytest.mark.parametrize("kind", ["step", "ramp", "windup", "saturate"])
@pytest.mark.parametrize("thrust", [36000.0, 64000.0])
def test_the_rate_loop_follows_the_firmware_tick_by_tick(kind, thrust):
    sp, gyro = _scenario(kind)
    motors, integrals = _compiled_ticks(thrust, sp, gyro)
    # The env's state holds rad/s: the reference reads the gyro after the same round trip through rad/s.
    expected_motors, expected_integrals = _reference_ticks(thrust, sp, (gyro / DEG) * DEG)
    np.testing.assert_allclose(integrals, expected_integrals, rtol=0, atol=1e-9)
    # Integer truncations agree except where float rounding straddles an integer: at most one count, rarely.
    difference = np.abs(motors - expected_motors)
    assert difference.max() <= 1.0 and np.mean(difference > 0) < 0.01
    assert np.all(motors >= 0) and np.all(motors <= 65535)
    if kind == "windup":
        assert np.allclose(integrals[-1], fw.RATE_INTEGRATION_LIMIT) and integrals[0, 0] < 1.0
    if kind == "saturate":  # Kp * 400 deg/s saturates every output: the cap lowers all four, one motor stops
        assert motors[5].max() == 65535 and motors[5].min() == 0


def test_no_thrust_stops_the_motors_and_resets_the_pids():
    state = np.zeros(actuator_ctbr.STATE_SIZE)
    layout = actuator_ctbr.STATE
    state[layout["thrust_counts"]] = 30000.0
    state[layout["rate_setpoint_dps"]] = (50.0, 50.0, 50.0)
    for _ in range(10):
        actuator_ctbr.rate_loop_s(state, 0.0, 0.0, 0.0)
    assert np.all(state[layout["pid_integral_deg"]] > 0)
    state[layout["thrust_counts"]] = 0.0
    actuator_ctbr.rate_loop_s(state, 0.1, 0.1, 0.1)
    assert np.all(state[layout["motor_counts"]] == 0) and np.all(state[layout["pid_integral_deg"]] == 0)
    assert np.all(state[layout["pid_previous_dps"]] == 0)


def test_every_episode_begins_with_the_pids_reset():
    used = gym.make("Quadcopter-v0", action="ctbr", model="cf2x", episode_seconds=1.0)
    used.reset(seed=1)
    for _ in range(30):  # rate commands the vehicle cannot follow at once: the integrals fill
        used.step(np.array([0.2, 0.5, -0.5, 0.5], dtype=np.float32))
    fresh = gym.make("Quadcopter-v0", action="ctbr", model="cf2x", episode_seconds=1.0)
    assert_same(used.reset(seed=2), fresh.reset(seed=2))
    hover = actuator_ctbr.hover_action(CF2X)
    for _ in range(20):
        assert_same(used.step(hover), fresh.step(hover))


# ----------------------------------------------------------------------------------------------------
# The X mixer's signs


@pytest.mark.parametrize(
    ("axis", "faster"),
    [(0, (2, 3)), (1, (1, 2)), (2, (1, 3))],
    ids=["roll: M3, M4 (left)", "pitch: M2, M3 (back)", "yaw: M2, M4 (clockwise)"],
)
def test_a_positive_rate_command_speeds_up_the_motors_whose_torque_turns_frame_c_that_way(axis, faster):
    env = gym.make("Quadcopter-v0", action="ctbr", model="cf2x", episode_seconds=0.1)
    env.reset(seed=0, options=AT_REST)
    action = actuator_ctbr.hover_action(CF2X).copy()
    action[1 + axis] = 0.05  # +36 deg/s (+20 deg/s for yaw) about c_x, c_y or c_z
    _, _, _, _, info = env.step(action)
    omega = info["motor_speeds_rad_s"]
    slower = sorted(set(range(4)) - set(faster))
    assert min(omega[list(faster)]) > CF2X.omega_hover > max(omega[slower])
    rates = info["state"][10:13]
    assert rates[axis] > 0.0 and abs(rates[axis]) > 10 * max(abs(np.delete(rates, axis)))
    # The mixer alone: the transcription's legacy distribution moves the same motors for a positive output.
    outputs = [0, 0, 0]
    outputs[axis] = 1000
    roll, pitch, yaw = outputs[0], -outputs[1], -outputs[2]  # the controller's pitch is -w_y; yaw is negated
    mixed = np.array(ref.power_distribution_legacy(30000.0, roll, pitch, yaw)) - 30000.0
    compiled = np.zeros(4)
    fw.mix_x_s(30000.0, float(roll), float(pitch), float(yaw), compiled)
    np.testing.assert_array_equal(compiled - 30000.0, mixed)
    assert np.all(mixed[list(faster)] > 0) and np.all(mixed[slower] < 0)


# ----------------------------------------------------------------------------------------------------
# PWM to thrust


def test_pwm_to_thrust_is_bitcrazes_2015_table_between_and_at_its_points():
    for percent, grams in ref.TABLE_2015:
        assert fw.pwm_thrust_s(percent / 100 * 65535) == pytest.approx(grams / 4 * 9.80665e-3, rel=1e-12, abs=1e-15)
    for percent in np.linspace(0.0, 93.75, 301):
        thrust = fw.pwm_thrust_s(percent / 100 * 65535)
        assert thrust == pytest.approx(ref.table_thrust_per_motor_N(percent), rel=1e-12, abs=1e-15)
        assert fw.pwm_of_thrust_s(thrust) == pytest.approx(percent / 100 * 65535, rel=1e-9, abs=1e-6)
    # Beyond the last row, along its segment: 57.9 g + 6.25 % at 6.0 g per 6.25 %, over four motors.
    assert pytest.approx(63.9 / 4 * 9.80665e-3, rel=1e-12) == fw.PWM_THRUST_MAX_N
    assert fw.pwm_thrust_s(65535.0) == pytest.approx(fw.PWM_THRUST_MAX_N, rel=1e-12)


def test_the_table_and_foersters_quadratic_agree_where_the_crazyflie_flies():
    ratios = {p: ref.foerster_thrust_N(p / 100 * 65535) / (g / 4 * 9.80665e-3) for p, g in ref.TABLE_2015[1:]}
    for percent, ratio in ratios.items():
        if percent >= 50:  # where the Crazyflie hovers (about 54 %) and above: within 4.3 %
            assert abs(ratio - 1) < 0.043, percent
        elif percent >= 12.5:  # the quadratic lies 4 to 15 % below the table
            assert -0.151 < ratio - 1 < -0.04, percent
    assert ratios[6.25] == pytest.approx(1.309, abs=1e-3)  # the lowest step: the table's 1.6 g is 31 % below


def test_the_pwm_action_commands_the_model_speed_of_the_tables_thrust():
    # The crazyflie preset has no motor lag: the speeds applied are the commands.
    env = gym.make("Quadcopter-v0", action="pwm", model="crazyflie", episode_seconds=0.1)
    action = np.array([-1.0, 0.0, 0.5, 1.0], dtype=np.float32)  # 0, 32768, 49151, 65535 counts
    thrust = [ref.table_thrust_per_motor_N(c / 65535 * 100) for c in (0, 32768, 49151)]
    env.reset(seed=0, options=AT_REST)
    _, _, _, _, info = env.step(action)
    cf = PRESETS["crazyflie"]
    expected = [math.sqrt(f / cf.k_force) for f in thrust] + [cf.omega_max]  # full PWM exceeds the model's
    np.testing.assert_allclose(info["motor_speeds_rad_s"], expected, rtol=1e-12)


# ----------------------------------------------------------------------------------------------------
# Hover


@pytest.mark.parametrize(("action", "module"), [("pwm", actuator_pwm), ("ctbr", actuator_ctbr)])
def test_the_hover_action_holds_a_hovering_vehicle_for_a_second(action, module):
    env = gym.make("Quadcopter-v0", action=action, model="cf2x", episode_seconds=2.0)
    env.reset(seed=0, options=AT_REST)
    hover = module.hover_action(CF2X)
    for _ in range(100):
        _, _, terminated, _, info = env.step(hover)
        assert not terminated
    drift = np.linalg.norm(info["state"][0:3] - [0.0, 0.0, 1.0])
    assert drift < 1e-3 and np.linalg.norm(info["state"][10:13]) < 1e-6
    # The effort penalty's reference is the hover action, entry by entry (the float32 action rounds it).
    assert abs(info["reward_effort"]) < 1e-15


# ----------------------------------------------------------------------------------------------------
# Every env alike


@pytest.mark.parametrize(
    ("action", "extra"),
    [
        ("pwm", {"model": "cf2x", "randomize": "cf2x", "action_history": 2}),
        ("ctbr", {"model": "cf2x", "disturbance": "l2f", "observation_delay_steps": 1, "action_history": 1}),
    ],
)
def test_single_native_vector_and_sync_vector_envs_agree_bit_for_bit_through_autoresets(action, extra):
    n, kwargs = 3, {"action": action, "episode_seconds": 0.12, **extra}
    module = {"pwm": actuator_pwm, "ctbr": actuator_ctbr}[action]
    hover = module.hover_action(CF2X)
    native = gym.make_vec("Quadcopter-v0", num_envs=n, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    same_step = {"autoreset_mode": AutoresetMode.SAME_STEP}
    sync = gym.make_vec("Quadcopter-v0", num_envs=n, vectorization_mode="sync", vector_kwargs=same_step, **kwargs)
    assert isinstance(native.unwrapped, QuadcopterVectorEnv)
    assert_same(native.reset(seed=4), sync.reset(seed=4))

    def assert_same_step(a, b):
        # Spaces' values bit for bit, and every info both report (final_info: their shared keys).
        assert_same(a[:4], b[:4])
        for key in set(a[4]) & set(b[4]):
            if key == "final_info":
                for k in set(a[4][key]) & set(b[4][key]):
                    assert_same(a[4][key][k], b[4][key][k], f"final_info/{k}")
            else:
                assert_same(a[4][key], b[4][key], key)

    singles = [gym.make("Quadcopter-v0", **kwargs) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=4 + i)
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(40):
        actions = np.clip(hover + rng.uniform(-0.3, 0.3, (n, 4)), -1, 1).astype(np.float32)
        result = native.step(actions)
        assert_same_step(result, sync.step(actions))
        for i, env in enumerate(singles):
            o, r, te, tr, _ = env.step(actions[i])
            if te or tr:
                np.testing.assert_array_equal(result[4]["final_obs"][i], o)
                o, _ = env.reset()
                ends += 1
            np.testing.assert_array_equal(result[0][i], o)
            assert result[1][i] == r
    assert ends >= n  # each sub-env ended an episode at least once


@pytest.mark.parametrize("action", ["pwm", "ctbr"])
def test_the_sb3_adapter_equals_dummy_vec_env_over_single_envs(action):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from quadcopter_env.envs.sb3 import make_sb3_vec_env

    kwargs = {"action": action, "model": "cf2x", "episode_seconds": 0.1}
    adapter = make_sb3_vec_env(2, seed=3, **kwargs)
    dummy = DummyVecEnv([lambda: gym.make("Quadcopter-v0", **kwargs) for _ in range(2)])
    dummy.seed(3)
    np.testing.assert_array_equal(adapter.reset(), dummy.reset())
    hover = {"pwm": actuator_pwm, "ctbr": actuator_ctbr}[action].hover_action(CF2X)
    rng = np.random.default_rng(2)
    dones = 0
    for _ in range(25):
        actions = np.clip(hover + rng.uniform(-0.2, 0.2, (2, 4)), -1, 1).astype(np.float32)
        obs, rewards, done, _ = adapter.step(actions)
        d_obs, d_rewards, d_done, _ = dummy.step(actions)
        np.testing.assert_array_equal(obs, d_obs)
        np.testing.assert_array_equal(rewards, d_rewards)
        np.testing.assert_array_equal(done, d_done)
        dones += done.sum()
    assert dones >= 2


# ----------------------------------------------------------------------------------------------------
# Checkers and errors


@pytest.mark.parametrize("action", ["pwm", "ctbr"])
def test_gymnasium_and_sb3_checkers_pass(action):
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    check_env(gym.make("Quadcopter-v0", action=action, model="cf2x").unwrapped, skip_render_check=True)
    sb3_check_env(gym.make("Quadcopter-v0", action=action, model="cf2x"), warn=True)


def test_bad_action_keywords_and_models_give_one_line():
    with pytest.raises(ValueError, match=r"^action must be one of 'motor_speeds', 'ctbr', 'pwm', got 'rpm'$"):
        gym.make("Quadcopter-v0", action="rpm")
    with pytest.raises(ValueError, match=r"^action='ctbr' mixes for the Crazyflie's X layout .*use model='cf2x'"):
        gym.make("Quadcopter-v0", action="ctbr")  # the crazyflie preset is '+'
    with pytest.raises(ValueError, match=r"^action='pwm' drives the Crazyflie 2.x motors .*needs 0.25 N per motor"):
        gym.make("Quadcopter-v0", action="pwm", model="seed")
    with pytest.raises(ValueError, match=r"^action='ctbr' runs the firmware's rate loop every 2 ms: .*control_hz=120"):
        gym.make("Quadcopter-v0", action="ctbr", model="cf2x", control_hz=120.0)
    with pytest.raises(ValueError, match=r"^action='ctbr' runs the firmware's rate loop every 2 ms: .*substeps=4"):
        gym.make("Quadcopter-v0", action="ctbr", model="cf2x", substeps=4)
    for message in (r"action must be one of", r"X layout"):
        with pytest.raises(ValueError, match=message):
            QuadcopterVectorEnv(2, action="rpm" if "one of" in message else "ctbr")


def test_ctbr_takes_the_substeps_of_its_2_ms_loop():
    for control_hz, substeps in ((100.0, 5), (50.0, 10), (250.0, 2), (500.0, 1)):
        env = gym.make("Quadcopter-v0", action="ctbr", model="cf2x", control_hz=control_hz)
        assert env.unwrapped.settings.substeps == substeps
    assert gym.make("Quadcopter-v0", action="ctbr", model="cf2x", substeps=5).unwrapped.settings.substeps == 5


@pytest.mark.parametrize("action", ["motor_speeds", "pwm", "ctbr"])
def test_a_step_reads_nothing_of_its_output_buffers(action, monkeypatch):
    """The single env hands the kernels new, uninitialised arrays for the observation, state and motor speeds
    each step: the trajectory must not depend on what they held (NaN or 0 before the kernels write them)."""
    import quadcopter_env.envs.env as env_module

    def run(fill: float) -> list[np.ndarray]:
        monkeypatch.setattr(env_module, "_empty", lambda shape, dtype=float: np.full(shape, fill, dtype))
        env = gym.make("Quadcopter-v0", model="cf2x", action=action, episode_seconds=0.2)
        obs, _ = env.reset(seed=7)
        out = [obs]
        for a in np.random.default_rng(3).uniform(-0.2, 0.4, (20, 4)).astype(np.float32):
            obs, reward, *_, info = env.step(a)
            out += [obs, np.array([reward]), info["state"], info["motor_speeds_rad_s"]]
        env.close()
        return out

    for a, b in zip(run(np.nan), run(0.0), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("action", ["motor_speeds", "pwm", "ctbr"])
def test_a_vector_step_reads_nothing_of_its_output_buffers(action, monkeypatch):
    """The vector env's kernel writes each step into new, uninitialised arrays (the motor speeds' rows are the
    actuators' command buffers): its results, through autoresets, must not depend on what they held."""
    import quadcopter_env.envs.vector_env as vector_module

    new_out = vector_module._new_out

    def run(fill: float) -> list[np.ndarray]:
        def poisoned(n, shapes):
            out = new_out(n, shapes)
            for array in out:  # floats NaN or 0; flags and reasons 1 or 0
                array.fill(fill if array.dtype.kind == "f" else int(math.isnan(fill)))
            return out

        monkeypatch.setattr(vector_module, "_new_out", poisoned)
        env = QuadcopterVectorEnv(3, model="cf2x", action=action, episode_seconds=0.1, randomize="cf2x")
        obs, _ = env.reset(seed=11)
        out = [obs]
        for a in np.random.default_rng(5).uniform(-0.2, 0.4, (25, 3, 4)).astype(np.float32):
            obs, reward, terminated, truncated, info = env.step(a)
            out += [obs, reward, terminated, truncated, info["state"], info["motor_speeds_rad_s"]]
        env.close()
        return out

    for a, b in zip(run(np.nan), run(0.0), strict=True):
        np.testing.assert_array_equal(a, b)
