"""The ``cf21`` preset (configs/cf21.yaml), its ``randomize="cf21"`` range and ``action="pwm"`` on its stand curve."""

from __future__ import annotations

import dataclasses
import math
import re

import gymnasium as gym
import numpy as np
import pytest

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators import pwm as actuator_pwm
from quadcopter_env.control.lqr import LagLQRController
from quadcopter_env.engine.settings import EnvSettings
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.params import CF21_UNCERTAINTY, COLUMNS, CONFIG_DIR, PRESETS, load_params
from quadcopter_env.real.identify import pwm_curve_rad_s
from quadcopter_env.sim.realism import IDENTIFIED_SIGMAS, RANDOMIZE_PROFILES

CF21 = PRESETS["cf21"]
YAML = CONFIG_DIR / "cf21.yaml"
AT_REST = {"position": [0.0, 0.0, 1.0], "velocity": [0.0, 0.0, 0.0], "euler": [0.0, 0.0, 0.0], "body_rates": [0, 0, 0]}


def yaml_uncertainties() -> dict[str, float]:
    """The ``+-`` of every field line of configs/cf21.yaml (``key: value  # +- sigma``)."""
    found = re.findall(r"^(\w+): \S+\s+# \+- (\S+)$", YAML.read_text(), flags=re.MULTILINE)
    return {key: float(sigma) for key, sigma in found}


# ----------------------------------------------------------------------------------------------------
# The preset


def test_the_cf21_preset_is_configs_cf21_yaml_field_by_field():
    loaded = load_params(YAML)
    for field in dataclasses.fields(CF21):
        if field.name != "source":
            assert getattr(CF21, field.name) == getattr(loaded, field.name), field.name
    assert loaded == CF21 and CF21.pwm_curve is not None and CF21.inertia is not None


def test_the_cf21_uncertainties_are_the_yamls():
    assert yaml_uncertainties() == CF21_UNCERTAINTY


def test_the_identified_data_commit_is_cited_in_the_yaml_and_the_docs():
    commit = re.search(r"commit ([0-9a-f]{40})", YAML.read_text()).group(1)
    model_md = (CONFIG_DIR.parent / "docs" / "model.md").read_text()
    assert commit in model_md and "`cf21`" in model_md


@pytest.mark.parametrize("action", ["motor_speeds", "pwm", "ctbr"])
def test_cf21_holds_its_hover_on_every_action(action):
    env = gym.make("Quadcopter-v0", model="cf21", action=action, episode_seconds=2.0)
    env.reset(seed=0, options=AT_REST)
    hover = env.unwrapped.settings.hover_action
    for _ in range(100):
        _, _, terminated, _, info = env.step(hover)
        assert not terminated
    # The PWM command is whole counts: the hover's thrust is off by less than one count's.
    assert np.linalg.norm(info["state"][0:3] - [0.0, 0.0, 1.0]) < 1e-3
    assert np.linalg.norm(info["state"][10:13]) < 1e-6


def test_the_lag_lqr_brings_cf21_to_its_target_from_the_start_distribution():
    env = gym.make("Quadcopter-v0", model="cf21", episode_seconds=5.0)
    lqr = LagLQRController(CF21, dt=env.unwrapped.settings.dt)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        start_error = np.linalg.norm(obs[6:9])
        lqr.reset(1)
        done = terminated = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(lqr(obs))
            done = terminated or truncated
        assert not terminated
        assert np.linalg.norm(obs[6:9]) < 0.05 * max(start_error, 0.1)


# ----------------------------------------------------------------------------------------------------
# randomize="cf21"


def test_the_cf21_range_is_three_sigma_on_the_log_of_the_yamls_uncertainties():
    ranges, sigma = RANDOMIZE_PROFILES["cf21"], yaml_uncertainties()
    nominal = {name: getattr(CF21, name) for name in sigma if name != "omega_max"}
    relative = {name: sigma[name] / value for name, value in nominal.items()}
    nominal["thrust_to_weight"] = 4 * CF21.k_force * CF21.omega_max**2 / (CF21.mass * CF21.g)
    relative["thrust_to_weight"] = 2 * sigma["omega_max"] / CF21.omega_max
    assert set(ranges) == set(nominal)
    for name, (lo, hi) in ranges.items():
        assert lo < nominal[name] < hi, name
        k = IDENTIFIED_SIGMAS * relative[name]
        assert lo == pytest.approx(nominal[name] * math.exp(-k), rel=1e-12), name
        assert hi == pytest.approx(nominal[name] * math.exp(k), rel=1e-12), name


def test_cf21_draws_lie_in_the_cf21_range_and_fill_it():
    ranges = RANDOMIZE_PROFILES["cf21"]
    envs = QuadcopterVectorEnv(256, model="cf21", action="pwm", randomize="cf21")
    _, infos = envs.reset(seed=0)
    drawn = infos["episode_params"]
    for name, (lo, hi) in ranges.items():
        if name == "thrust_to_weight":
            values = 4 * drawn[:, COLUMNS.index("k_force")] * drawn[:, COLUMNS.index("omega_max")] ** 2
            values = values / (drawn[:, COLUMNS.index("mass")] * drawn[:, COLUMNS.index("g")])
        else:
            values = drawn[:, COLUMNS.index(name)]
        assert np.all((values >= lo * (1 - 1e-12)) & (values <= hi * (1 + 1e-12))), name
        assert values.min() < lo + 0.05 * (hi - lo) and values.max() > hi - 0.05 * (hi - lo), name
    np.testing.assert_array_equal(drawn[:, COLUMNS.index("mass")], CF21.mass)  # weighed, not drawn
    envs.close()


# ----------------------------------------------------------------------------------------------------
# The pwm actuator on the stand curve


@pytest.mark.parametrize("battery_v", [fw.BATTERY_NOMINAL_V, 3.0, 4.2])
def test_the_pwm_command_is_the_stand_curve_at_the_battery_voltage(battery_v):
    row = actuator_pwm.row(CF21, EnvSettings.from_kwargs(model="cf21", action="pwm").realism)
    assert row[actuator_pwm.ROW.offset("battery_voltage_v")] == fw.BATTERY_NOMINAL_V
    settings = EnvSettings.from_kwargs(model="cf21", action="pwm", battery_voltage_v=battery_v)
    row = actuator_pwm.row(CF21, settings.realism)
    counts = np.array([1.0, 16384.0, 40000.0, 65535.0])
    action = counts / 65535 * 2 - 1
    cmd = np.zeros(4)
    actuator_pwm.command_s(row, np.zeros(0), CF21.as_array()[0], action.copy(), cmd)
    c0, c1, c2 = CF21.pwm_curve
    vm = counts / 65535 * battery_v
    closed = c0 + c1 * vm + c2 * vm**2
    np.testing.assert_allclose(cmd, np.clip(closed, CF21.omega_min, CF21.omega_max), rtol=1e-13)
    np.testing.assert_allclose(closed, pwm_curve_rad_s(CF21.pwm_curve, counts, battery_v), rtol=1e-13)
    # The hover action is the command of the hover speed on the same curve.
    hover_counts = (float(settings.hover_action[0]) + 1) / 2 * 65535
    vm = hover_counts / 65535 * battery_v
    assert c0 + c1 * vm + c2 * vm**2 == pytest.approx(CF21.omega_hover, rel=1e-6)


def test_a_zero_command_stops_the_motors_on_the_stand_curve():
    cmd = np.full(4, np.nan)
    actuator_pwm.command_s(actuator_pwm.row(CF21), np.zeros(0), CF21.as_array()[0], -np.ones(4), cmd)
    np.testing.assert_array_equal(cmd, CF21.omega_min)


def test_the_2015_table_models_keep_an_unused_row():
    row = actuator_pwm.row(PRESETS["cf2x"])
    assert row[actuator_pwm.ROW.offset("stand_curve")] == 0.0 and row.shape == (actuator_pwm.ROW_SIZE,)


def test_battery_voltage_errors_name_the_keyword_and_the_fix():
    with pytest.raises(ValueError, match=r"pwm_curve=None.*leave battery_voltage_v out or use model='cf21'"):
        EnvSettings.from_kwargs(model="cf2x", action="pwm", battery_voltage_v=3.7)
    with pytest.raises(ValueError, match=r"action='motor_speeds' has no battery: leave battery_voltage_v out"):
        EnvSettings.from_kwargs(model="cf21", battery_voltage_v=3.7)
    with pytest.raises(ValueError, match=r"battery_voltage_v must be a finite number > 0"):
        EnvSettings.from_kwargs(model="cf21", action="pwm", battery_voltage_v=-1.0)
    c0, c1, c2 = CF21.pwm_curve
    # Below the voltage whose full command gives the hover speed, no command lifts it.
    rise = CF21.omega_hover - c0
    lowest = 2 * rise / (c1 + math.sqrt(c1 * c1 + 4 * c2 * rise))
    with pytest.raises(ValueError, match=r"not above its hover speed .* raise battery_voltage_v"):
        EnvSettings.from_kwargs(model="cf21", action="pwm", battery_voltage_v=0.99 * lowest)
    EnvSettings.from_kwargs(model="cf21", action="pwm", battery_voltage_v=1.01 * lowest)
