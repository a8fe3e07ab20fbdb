"""The validation's PWM-driven rows: motor models on logged PWM, checked against an ODE solver, the ``pwm``
actuator's compiled command and synthetic logs written from a known motor model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quadcopter_env.actuators import pwm as pwm_actuator
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.real import synthetic as syn
from quadcopter_env.real import validate as val
from quadcopter_env.real.flight import FLIGHTS_DIR, Flight, load_flight
from quadcopter_env.real.identify import RPM_TO_RAD_S

TRUTH_MOTORS = val.MotorModel(
    name=syn.TRUTH.name,
    curve=syn.PWM_CURVE,
    k_force=syn.TRUTH.thrust_coef[2],
    omega_range_rad_s=(0.0, math.inf),
    rise=(1.0 / syn.LAG["tau_up_s"], 0.0),
    fall=(1.0 / syn.LAG["tau_down_s"], 0.0),
    trims=syn.LAG["trims"],
)


@pytest.mark.parametrize("motor", [val.DRONE_MODELS_CF2X_L250_MOTORS, TRUTH_MOTORS], ids=["quadratic", "linear"])
@pytest.mark.parametrize(("w0", "c"), [(1500.0, 2300.0), (2300.0, 1500.0), (2000.0, 0.0)])
def test_step_is_the_exact_solution_of_the_motor_ode(motor, w0, c):
    """One held command over 0.3 s (several time constants) against an adaptive solver at tight tolerance."""
    up = c > w0
    a, b = motor.rise if up else motor.fall

    def rhs(_t, w):
        return a * (c - w) + b * (c * c - w * w)

    ref = solve_ivp(rhs, (0.0, 0.3), [w0], rtol=1e-12, atol=1e-9, dense_output=True)
    for t in (0.002, 0.05, 0.3):
        got = motor.step(np.full(4, w0), np.full(4, c), np.float64(t))
        np.testing.assert_allclose(got, ref.sol(t)[0], rtol=1e-9)
    assert motor.rate_rad_s2(np.full(4, c), np.full(4, w0))[0] == pytest.approx(rhs(0.0, w0), rel=1e-12)


def _actuator_speeds(params, counts: np.ndarray) -> np.ndarray:
    """The compiled ``pwm`` actuator's motor-speed commands (rad/s) for the commands ``counts`` (4,)."""
    row = pwm_actuator.row(params)
    action = 2.0 * counts / 65535.0 - 1.0
    cmd = np.zeros(4)
    pwm_actuator.command_s(row, np.zeros(0), params.as_array()[0], action.copy(), cmd)
    return cmd


@pytest.mark.parametrize("preset", ["cf2x", "cf21"])
def test_steady_speed_is_the_pwm_actuators_command(preset):
    params = PRESETS[preset]
    motor = val.motor_from_params(params, preset)
    rng = np.random.default_rng(3)
    counts = np.round(rng.uniform(0.0, 65535.0, (50, 4)))
    counts[0] = (0.0, 65535.0, 4096.0, 61440.0)  # a stop, the extrapolated top, two table nodes
    want = np.array([_actuator_speeds(params, c) for c in counts])
    got = motor.steady_rad_s(counts, np.full(counts.shape[0], 3.7))  # the actuator's default battery
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    assert motor.rise == pytest.approx((1.0 / params.motor_tau_up_s, 0.0))
    assert motor.fall == pytest.approx((1.0 / params.motor_tau_down_s, 0.0))


@pytest.fixture(scope="module")
def synthetic_flight(tmp_path_factory):
    """A held-out synthetic flight whose rotor speeds follow :data:`TRUTH_MOTORS` on its logged PWM."""
    folder = syn.write_synthetic_data(tmp_path_factory.mktemp("clone"), seconds=3.0, names=("jana10",))
    return load_flight(folder / FLIGHTS_DIR / "jana10")


def _score(motor, f):
    return val.score(syn.TRUTH, f, val.pwm_drive(motor, f, f.vbat_V))


def test_the_true_motor_model_recovers_the_logged_speeds_and_scores(synthetic_flight):
    f = synthetic_flight
    by_rotors = val.score(syn.TRUTH, f)
    by_pwm = _score(TRUTH_MOTORS, f)
    assert by_pwm.drive == "pwm" and by_rotors.drive == "rotors" and math.isnan(by_rotors.rotor_rmse_rpm)
    # Only the log's rounding (integer rpm, counts and mV) separates the two speed series.
    assert by_pwm.rotor_rmse_rpm < 1.0
    assert by_pwm.sf_rmse == pytest.approx(by_rotors.sf_rmse, abs=0.01)
    for pwm_m, rot_m in zip(by_pwm.pos_err_m, by_rotors.pos_err_m, strict=True):
        assert pwm_m == pytest.approx(rot_m, abs=2e-4)
    assert max(by_pwm.att_err_rad) < 0.02


def test_a_wrong_map_or_time_constant_shows_in_the_rotor_error_and_the_drift(synthetic_flight):
    f = synthetic_flight
    good = _score(TRUTH_MOTORS, f)
    c0, c1, c2 = syn.PWM_CURVE
    wrong_map = _score(dataclasses.replace(TRUTH_MOTORS, curve=(c0, 1.05 * c1, c2)), f)
    slow = _score(dataclasses.replace(TRUTH_MOTORS, rise=(TRUTH_MOTORS.rise[0] / 3.0, 0.0)), f)
    no_trims = _score(dataclasses.replace(TRUTH_MOTORS, trims=(1.0, 1.0, 1.0, 1.0)), f)
    # 5 % more of c1 V_m (~1400 rad/s) is ~70 rad/s, ~650 rpm; the trims are 2-5 %; each moves the thrust by
    # several percent, ~0.5 m/s^2 and more.
    for wrong in (wrong_map, no_trims, slow):
        assert wrong.rotor_rmse_rpm > 300.0
        assert wrong.sf_rmse > good.sf_rmse + 0.4
        assert wrong.pos_err_m[1] > 20 * good.pos_err_m[1] and wrong.att_err_rad[1] > 10 * good.att_err_rad[1]


def test_rotor_rmse_is_in_rpm_over_valid_readings(synthetic_flight):
    f = dataclasses.replace(synthetic_flight, rotor_valid=None)
    drive = val.pwm_drive(TRUTH_MOTORS, f, f.vbat_V)
    offset = np.zeros((f.n, 4))
    offset[:, 2] = 60.0 * RPM_TO_RAD_S  # M3 modelled 60 rpm fast everywhere
    shifted = dataclasses.replace(drive, speeds_rad_s=f.rotor_rad_s + offset)
    assert val.rotor_rmse_rpm(shifted, f) == pytest.approx(60.0 / 2.0, rel=1e-9)  # one motor of four
    f.rotor_valid[:, [0, 1, 3]] = False
    assert val.rotor_rmse_rpm(shifted, f) == pytest.approx(60.0, rel=1e-9)


def test_cli_table_has_a_pwm_row_per_model(tmp_path, capsys):
    names = (*syn.FIT_NAMES, *syn.HELD_OUT_NAMES)
    syn.write_synthetic_data(tmp_path, seconds=3.0, names=names)
    assert val.main(["--data", str(tmp_path), "--data-commit", "synthetic"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {(ln.split()[1], ln.split()[2]): ln.split() for ln in lines if ln.startswith("jana10 ")}
    for model in ("cf2x", "cf21", "cf21-yaml", "cf2x_L250"):
        assert rows[(model, "rotors")][11] == "-"
        assert float(rows[(model, "pwm")][11]) >= 0.0
    # cf21's identified motor model (curve, trims, lag) is of the synthetic truth's kind, fitted on 3 s flights;
    # without the trims (the preset, as action="pwm") or on cf2x's 2015 table the speeds are far off.
    rpm = {model: float(rows[(model, "pwm")][11]) for model in ("cf21", "cf21-yaml", "cf2x")}
    assert rpm["cf21"] < 60.0 and rpm["cf21-yaml"] > 300.0 and rpm["cf2x"] > 300.0
    assert any(ln.startswith("pwm drive of cf2x_L250: learnsyslab/drone-models") for ln in lines)


def test_rotor_error_parts_split_offset_slow_and_fast():
    n, dt = 10000, 0.002
    t = np.arange(n) * dt
    logged = np.full((n, 4), 2000.0)
    f = Flight(
        "parts",
        t,
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
        np.zeros((n, 3)),
        np.zeros((n, 3)),
        logged,
        np.full((n, 4), 40000.0),
        np.full(n, 3.7),
    )
    offset_rpm = np.array([-40.0, 0.0, 25.0, 100.0])
    err_rpm = offset_rpm + 30.0 * np.sin(2 * np.pi * 0.25 * t)[:, None] + 10.0 * np.sin(2 * np.pi * 20.0 * t)[:, None]
    drive = val.PwmDrive(TRUTH_MOTORS, logged, logged + err_rpm * RPM_TO_RAD_S, f.vbat_V)
    mean, slow, fast = val.rotor_error_parts_rpm(drive, f)
    np.testing.assert_allclose(mean, offset_rpm, atol=0.5)  # the sine's mean over 19.9 s of whole-ish periods
    assert slow == pytest.approx(30.0 / math.sqrt(2.0), rel=0.02)
    assert fast == pytest.approx(10.0 / math.sqrt(2.0), rel=0.02)
    f.rotor_valid[:, 0] = False  # a failed sensor: no mean for it
    assert math.isnan(val.rotor_error_parts_rpm(drive, f)[0][0])
