"""The battery under load of ``action="pwm"`` (``battery_voltage_v="sag"``) and its identification."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators import pwm as actuator_pwm
from quadcopter_env.engine.settings import EnvSettings
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.layout import V_OMEGA_HOVER
from quadcopter_env.physics.params import CONFIG_DIR, PRESETS, Battery, load_params
from quadcopter_env.real import battery as battery_fit
from quadcopter_env.real import synthetic
from quadcopter_env.real.flight import STAND_CSV, load_flights
from quadcopter_env.real.thrust_stand import read_thrust_stand

CF21 = PRESETS["cf21"]
SAG = {"model": "cf21", "action": "pwm", "battery_voltage_v": "sag"}
AT_REST = {"position": [0.0, 0.0, 1.0], "velocity": [0.0, 0.0, 0.0], "euler": [0.0, 0.0, 0.0], "body_rates": [0, 0, 0]}


def closed_form(b: Battery, counts: np.ndarray, steps: int, dt: float, current_start: float):
    """The loaded voltage (V) of each of ``steps`` control steps at the constant commands ``counts`` from a full
    battery carrying ``current_start``: ``V_k = V_oc0 - k I dt / C - R (I + e^{-(k+1) dt / lag} (I_f0 - I))``."""
    d = counts / 65535.0
    current = b.idle_current_a + np.sum(b.motor_current_a * d + b.motor_current2_a * d * d)
    k = np.arange(steps)
    lagged = current + np.exp(-(k + 1) * dt / b.lag_s) * (current_start - current)
    return b.open_circuit_v - k * current * dt / b.charge_per_volt_c - b.resistance_ohm * lagged, current


def sag_row(params=CF21, dt=0.01):
    return actuator_pwm.row(params, EnvSettings.from_kwargs(**SAG).realism, control_dt_s=dt)


# ----------------------------------------------------------------------------------------------------
# The model, closed form


def test_the_cf21_preset_carries_the_identified_battery():
    b = CF21.battery
    assert isinstance(b, Battery) and b == load_params(CONFIG_DIR / "cf21.yaml").battery
    assert 3.0 < b.open_circuit_v < 4.3 and 0.0 < b.resistance_ohm < 0.5 and b.charge_per_volt_c > 0


@pytest.mark.parametrize("command", [20000.0, 45000.0, 65535.0])
def test_a_constant_command_gives_the_closed_form_voltage_and_speed(command):
    b, dt, steps = CF21.battery, 0.01, 300
    row = sag_row(dt=dt)
    state = np.zeros(actuator_pwm.STATE_SIZE)
    v = CF21.as_array()[0].copy()
    vehicle = np.zeros(200)
    vehicle[: v.size] = v
    vehicle[V_OMEGA_HOVER] = CF21.omega_hover
    actuator_pwm.begin_s(row, state, vehicle)
    start_current = state[actuator_pwm.STATE.offset("lagged_current_a")]
    action = np.full(4, command / 65535 * 2 - 1)
    expected, current = closed_form(b, np.full(4, command), steps, dt, start_current)
    c0, c1, c2 = CF21.pwm_curve
    for k in range(steps):
        cmd = np.zeros(4)
        actuator_pwm.command_s(row, state, vehicle, action.copy(), cmd)
        assert state[actuator_pwm.STATE.offset("battery_voltage_v")] == pytest.approx(expected[k], abs=1e-12)
        vm = command / 65535 * expected[k]
        np.testing.assert_allclose(cmd, min(CF21.omega_max, c0 + c1 * vm + c2 * vm * vm), rtol=1e-12)
    # Steady state of the sag (the lag settled): V_oc(t) - R I, the open-circuit voltage discharged by I t / C.
    assert expected[-1] == pytest.approx(b.open_circuit_v - (steps - 1) * current * dt / b.charge_per_volt_c
                                         - b.resistance_ohm * current, abs=1e-9)  # fmt: skip


def test_a_step_of_the_command_settles_with_the_lag_time_constant():
    b = dataclasses.replace(CF21, battery=CF21.battery._replace(charge_per_volt_c=1e300)).battery  # no discharge
    params = dataclasses.replace(CF21, battery=b)
    dt = 0.005
    row = sag_row(params, dt)
    state = np.zeros(actuator_pwm.STATE_SIZE)
    vehicle = np.zeros(200)
    vehicle[: params.as_array()[0].size] = params.as_array()[0]
    vehicle[V_OMEGA_HOVER] = params.omega_hover
    actuator_pwm.begin_s(row, state, vehicle)
    low = state[actuator_pwm.STATE.offset("battery_voltage_v")]
    high_action = np.ones(4)
    voltages = []
    for _ in range(200):
        actuator_pwm.command_s(row, state, vehicle, high_action.copy(), np.zeros(4))
        voltages.append(state[actuator_pwm.STATE.offset("battery_voltage_v")])
    final = b.open_circuit_v - b.resistance_ohm * b.current_a(np.ones(4))
    assert voltages[-1] == pytest.approx(final, abs=1e-12)
    # The fraction left of the step after k steps is exp(-k dt / lag): the time constant from the response.
    left = (np.array(voltages) - final) / (low - final)
    k = np.arange(1, 201)
    np.testing.assert_allclose(left[:40], np.exp(-k[:40] * dt / b.lag_s), rtol=1e-9)
    fitted_lag = -dt / np.log(left[1] / left[0])
    assert fitted_lag == pytest.approx(b.lag_s, rel=1e-9)


def test_the_hover_action_holds_the_hover_speed_at_its_loaded_voltage():
    settings = EnvSettings.from_kwargs(**SAG)
    hover_counts = (float(settings.hover_action[0]) + 1) / 2 * 65535
    b = CF21.battery
    voltage = b.open_circuit_v - b.resistance_ohm * b.current_a(np.full(4, hover_counts / 65535))
    c0, c1, c2 = CF21.pwm_curve
    vm = hover_counts / 65535 * voltage
    assert c0 + c1 * vm + c2 * vm * vm == pytest.approx(CF21.omega_hover, rel=1e-6)
    default = EnvSettings.from_kwargs(model="cf21", action="pwm").hover_action[0]
    assert settings.hover_action[0] > default  # the sagged battery needs more PWM than 3.7 V for the same speed


# ----------------------------------------------------------------------------------------------------
# The envs


def test_the_env_reports_the_sagging_voltage_in_its_info():
    env = gym.make("Quadcopter-v0", episode_seconds=2.0, **SAG)
    _, info = env.reset(seed=0, options=AT_REST)
    hover = env.unwrapped.settings.hover_action
    b, dt = CF21.battery, env.unwrapped.settings.dt
    start = float(info["battery_voltage_v"][0])
    counts = np.full(4, math.floor(0.5 * (float(hover[0]) + 1.0) * 65535 + 0.5))  # the firmware's rounding
    expected, _ = closed_form(b, counts, 100, dt, (b.open_circuit_v - start) / b.resistance_ohm)
    seen = []
    for _ in range(100):
        _, _, terminated, _, info = env.step(hover)
        assert not terminated
        seen.append(float(info["battery_voltage_v"][0]))
    np.testing.assert_allclose(seen, expected, atol=1e-12)
    assert seen[-1] < seen[0]  # discharging
    assert np.linalg.norm(info["state"][0:3] - [0.0, 0.0, 1.0]) < 0.05  # the hover holds a second of sag
    assert "battery_voltage_v" not in gym.make("Quadcopter-v0", model="cf21", action="pwm").reset(seed=0)[1]


def test_single_native_vector_and_sync_vector_envs_agree_bit_for_bit_with_the_sag():
    n, kwargs = 3, {**SAG, "episode_seconds": 0.12, "randomize": "cf21"}
    hover = actuator_pwm.hover_action(CF21)
    native = gym.make_vec("Quadcopter-v0", num_envs=n, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    same_step = {"autoreset_mode": AutoresetMode.SAME_STEP}
    sync = gym.make_vec("Quadcopter-v0", num_envs=n, vectorization_mode="sync", vector_kwargs=same_step, **kwargs)
    assert isinstance(native.unwrapped, QuadcopterVectorEnv)
    a, b = native.reset(seed=4), sync.reset(seed=4)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1]["battery_voltage_v"], b[1]["battery_voltage_v"])
    singles = [gym.make("Quadcopter-v0", **kwargs) for _ in range(n)]
    for i, env in enumerate(singles):
        env.reset(seed=4 + i)
    rng = np.random.default_rng(1)
    ends = 0
    for _ in range(40):
        actions = np.clip(hover + rng.uniform(-0.3, 0.3, (n, 4)), -1, 1).astype(np.float32)
        result, other = native.step(actions), sync.step(actions)
        for j in range(4):
            np.testing.assert_array_equal(result[j], other[j])
        np.testing.assert_array_equal(result[4]["battery_voltage_v"], other[4]["battery_voltage_v"])
        for i, env in enumerate(singles):
            o, _, te, tr, info = env.step(actions[i])
            if te or tr:  # same-step autoreset: the vector env's infos are of the new episode
                o, info = env.reset()
                ends += 1
            np.testing.assert_array_equal(result[0][i], o)
            np.testing.assert_array_equal(result[4]["battery_voltage_v"][i], info["battery_voltage_v"])
    assert ends >= n  # through autoresets


def test_the_sb3_vec_env_equals_dummy_vec_env_over_single_envs_with_the_sag():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv

    from quadcopter_env.envs.sb3 import make_sb3_vec_env

    kwargs = {**SAG, "episode_seconds": 0.1}
    adapter = make_sb3_vec_env(2, seed=5, **kwargs)
    dummy = DummyVecEnv([lambda: gym.make("Quadcopter-v0", **kwargs) for _ in range(2)])
    dummy.seed(5)
    np.testing.assert_array_equal(adapter.reset(), dummy.reset())
    rng = np.random.default_rng(2)
    hover = actuator_pwm.hover_action(CF21)
    for _ in range(25):  # through an autoreset
        actions = np.clip(hover + rng.uniform(-0.2, 0.2, (2, 4)), -1, 1).astype(np.float32)
        obs, rewards, dones, _ = adapter.step(actions)
        d_obs, d_rewards, d_dones, d_infos = dummy.step(actions)
        np.testing.assert_array_equal(obs, d_obs)
        np.testing.assert_array_equal(rewards, d_rewards)
        np.testing.assert_array_equal(dones, d_dones)
    assert all(3.0 < info["battery_voltage_v"][0] < CF21.battery.open_circuit_v for info in d_infos)
    adapter.close()


def test_the_default_pwm_battery_is_unchanged_by_the_sag_code():
    # The constant battery's row ignores the sag blocks: None and 3.7 V fly the same steps, bit for bit.
    runs = []
    for voltage in (None, fw.BATTERY_NOMINAL_V):
        env = gym.make("Quadcopter-v0", model="cf21", action="pwm", battery_voltage_v=voltage)
        env.reset(seed=3)
        runs.append([env.step(np.array([0.2, 0.1, 0.15, 0.12]))[0] for _ in range(20)])
    np.testing.assert_array_equal(runs[0], runs[1])
    assert actuator_pwm.row(CF21)[actuator_pwm.ROW.offset("sag")] == 0.0


@pytest.mark.parametrize(
    ("kwargs", "names"),
    [
        ({"model": "cf21", "action": "pwm", "battery_voltage_v": "sage"}, ["battery_voltage_v", "'sag'"]),
        ({"model": "cf2x", "action": "pwm", "battery_voltage_v": "sag"}, ["pwm_curve=None", "model='cf21'"]),
        ({"model": "cf21", "action": "ctbr", "battery_voltage_v": "sag"}, ["action='ctbr'", "leave"]),
    ],
)
def test_a_bad_battery_gives_one_line_naming_the_fix(kwargs, names):
    with pytest.raises(ValueError) as err:
        gym.make("Quadcopter-v0", **kwargs)
    message = str(err.value)
    assert "\n" not in message and all(name in message for name in names), message


def test_sag_without_a_model_battery_names_the_fix():
    with pytest.raises(ValueError, match=r"battery=None: use model='cf21'") as err:
        gym.make("Quadcopter-v0", model=dataclasses.replace(CF21, battery=None), action="pwm", battery_voltage_v="sag")
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match=r"QuadParams\.battery"):
        dataclasses.replace(CF21, battery={"open_circuit_v": 3.9})


# ----------------------------------------------------------------------------------------------------
# The identification


@pytest.fixture(scope="module")
def synthetic_battery(tmp_path_factory):
    folder = synthetic.write_synthetic_data(
        tmp_path_factory.mktemp("battery"), seconds=6.0, battery=synthetic.BATTERY
    )  # fmt: skip
    stand = read_thrust_stand(folder / STAND_CSV)
    flights = load_flights(folder, synthetic.FIT_NAMES)
    held_out = load_flights(folder, synthetic.HELD_OUT_NAMES)
    return battery_fit.fit_battery(stand, flights, held_out)


def test_the_identification_recovers_the_synthetic_battery(synthetic_battery):
    truth, got = synthetic.BATTERY, synthetic_battery.battery
    assert got.lag_s == pytest.approx(truth.lag_s, abs=0.0051)  # the 5 ms grid
    assert got.resistance_ohm == pytest.approx(truth.resistance_ohm, rel=0.05)
    assert got.charge_per_volt_c == pytest.approx(truth.charge_per_volt_c, rel=0.10)
    assert got.open_circuit_v == pytest.approx(truth.open_circuit_v, abs=0.01)
    assert got.idle_current_a == pytest.approx(truth.idle_current_a, abs=0.01)
    assert got.motor_current_a == pytest.approx(truth.motor_current_a, abs=0.02)
    assert got.motor_current2_a == pytest.approx(truth.motor_current2_a, abs=0.02)
    stand_r = dict((row[0], row[1]) for row in synthetic_battery.rows)["battery_resistance_stand_ohm"]
    assert stand_r == pytest.approx(truth.resistance_ohm, rel=0.05)
    ((name, rmse, constant),) = synthetic_battery.held_out
    assert name == "jana10" and rmse < 0.003 and rmse < constant / 3  # the log's 1 mV steps, then the model


def test_the_identification_leaves_out_flights_without_a_voltage_and_names_them(tmp_path):
    folder = synthetic.write_synthetic_data(tmp_path, seconds=2.0, names=("jana00", "jana01"))  # linear vbat
    stand = read_thrust_stand(synthetic.write_stand_csv(tmp_path / "stand.csv", battery=synthetic.BATTERY))
    flights = load_flights(folder, ("jana00", "jana01"))
    flights[0].vbat_V[:] = 3.7  # stuck, as from jana20 on
    flights[1].pwm[:] = np.random.default_rng(0).permutation(flights[1].pwm)  # PWMs that do not drive the rotors
    with pytest.raises(ValueError, match=r"no flight logs pm\.vbatMV"):
        battery_fit.fit_battery(stand, flights)
    _, notes = battery_fit.usable(flights)
    assert "jana00 left out: pm.vbatMV constant at 3.700 V" in notes[0] and "jana01 left out: its PWMs" in notes[1]
    with pytest.raises(ValueError, match=r"no i\[A\] readings"):
        battery_fit.fit_battery(read_thrust_stand(folder / STAND_CSV), flights)


def test_the_lagged_current_is_the_envs_discrete_lag():
    x = np.array([1.0, 3.0, 3.0, 0.5, 2.0])
    decay = math.exp(-0.01 / 0.02)
    y, expected = battery_fit.lagged(x, 0.01, 0.02), [x[0]]
    for value in x[1:]:
        expected.append(value + decay * (expected[-1] - value))
    np.testing.assert_allclose(y, expected, rtol=1e-14)
