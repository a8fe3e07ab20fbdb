"""The fits recover known constants from synthetic stand and flight data with noise."""

import math

import numpy as np

from quadcopter_env.physics.params import PRESETS, load_params
from quadcopter_env.real import identify as ident
from quadcopter_env.real.flight import Flight
from quadcopter_env.real.rigid import RigidModel
from quadcopter_env.real.thrust_stand import ThrustStand

CURVE = (300.0, 650.0, 20.0)
DT = 0.002
RNG = np.random.default_rng(7)


def synthetic_stand(k=2.1e-8):
    pwm = np.repeat(np.arange(10000.0, 65001.0, 2500.0), 10)
    vbat = np.linspace(3.9, 3.0, pwm.size)
    w = ident.pwm_curve_rad_s(CURVE, pwm, vbat)[:, None] * np.array([1.01, 0.99, 1.0, 1.0]) + RNG.normal(
        0, 5, (pwm.size, 4)
    )
    thrust = k * np.sum(w**2, axis=1) + RNG.normal(0, 2e-3, pwm.size)
    return ThrustStand("synthetic", thrust, pwm, vbat, w, 0.0)


def synthetic_flight(n=4000, rotor=None, gyro=None, acc=None, pwm=None, vbat=None, name="syn"):
    t = np.arange(n) * DT
    quat = np.tile([1.0, 0, 0, 0], (n, 1))
    zeros = np.zeros((n, 3))
    return Flight(
        name=name,
        time_s=t,
        pos_W_m=zeros.copy(),
        vel_W_m_s=zeros.copy(),
        quat_WB=quat,
        gyro_B_rad_s=zeros.copy() if gyro is None else gyro,
        acc_B_m_s2=zeros.copy() if acc is None else acc,
        rotor_rad_s=np.full((n, 4), 2000.0) if rotor is None else rotor,
        pwm=np.full((n, 4), 45000.0) if pwm is None else pwm,
        vbat_V=np.linspace(3.7, 3.6, n) if vbat is None else vbat,
    )


def test_stand_fits_recover_k_and_curve():
    stand = synthetic_stand()
    k, linear, _ = ident.fit_stand_thrust(stand)
    assert abs(k.value / 2.1e-8 - 1) < 0.005 and linear is None
    curve, _, ratios = ident.fit_stand_pwm(stand)
    np.testing.assert_allclose(
        ident.pwm_curve_rad_s(curve, 40000.0, 3.5), ident.pwm_curve_rad_s(CURVE, 40000.0, 3.5), rtol=0.005
    )
    np.testing.assert_allclose(ratios, [1.01, 0.99, 1.0, 1.0], atol=0.005)


def test_motor_lag_recovers_time_constants_delay_and_trims():
    flights = []
    for i in range(2):
        n = 5000
        pwm = np.repeat(RNG.uniform(30000, 60000, (n // 100, 4)), 100, axis=0)
        vbat = np.linspace(3.7, 3.55, n)
        w = np.empty((n, 4))
        for j, trim in enumerate((0.95, 0.97, 0.96, 0.98)):
            x = ident.pwm_curve_rad_s(CURVE, pwm[:, j], vbat)
            w[:, j] = trim * ident.lag_simulate(x, np.full(n, DT), 0.05, 0.1, 2) + RNG.normal(0, 10, n)
        flights.append(synthetic_flight(n, rotor=w, pwm=pwm, vbat=vbat, name=f"syn{i}"))
    lag = ident.fit_motor_lag(flights, CURVE)
    assert lag["delay_n"] == 2
    assert abs(lag["tau_up"] / 0.05 - 1) < 0.05 and abs(lag["tau_down"] / 0.1 - 1) < 0.05
    np.testing.assert_allclose(lag["trims"], (0.95, 0.97, 0.96, 0.98), rtol=0.005)
    # A flight without a voltage and with a dead M1: the voltage comes back from M2..M4, M1 from its PWM.
    f = flights[0]
    true_m1 = f.rotor_rad_s[:, 0].copy()
    f.vbat_V = np.full(f.n, 3.7)
    f.rotor_rad_s[:, 0] = 0.0
    from quadcopter_env.real.flight import rotor_validity

    f.rotor_valid = rotor_validity(f.rotor_rad_s)
    assert not f.rotor_valid[:, 0].any() and f.rotor_valid[:, 1:].mean() > 0.8
    used = ident.impute_rotors([f], CURVE, lag)
    assert 3.55 < used["syn0"] < 3.7 and f.imputed_M == (1,)
    assert np.sqrt(np.mean((f.rotor_rad_s[:, 0] - true_m1) ** 2)) < 30.0


def _rotor_signal(n):
    t = np.arange(n) * DT
    phases = RNG.uniform(0, 2 * np.pi, (4, 3))
    freqs = np.array([0.7, 1.3, 2.9])
    return 2050 + np.stack(
        [np.sum(60 * np.sin(2 * np.pi * freqs * t[:, None] + phases[j]), axis=1) for j in range(4)], 1
    )


def test_flight_thrust_and_rotation_recover_constants():
    prior = PRESETS["cf2x"]
    ratio = np.asarray(prior.inertia_diag) / prior.inertia_diag[0]
    inertia = tuple(2.0e-5 * ratio)
    k, k_tau, j_r = 2.0e-8, 2.0e-10, 6.0e-8
    d = ident.ARM_LENGTH_M / math.sqrt(2)
    true = RigidModel("true", ident.MASS_KG, d, (0, 0, k), (0, 0, k_tau), inertia, rotor_inertia_kg_m2=j_r)
    flights = []
    for i in range(3):
        n = 6000
        w = _rotor_signal(n)
        gyro = np.zeros((n, 3))
        w_dot = np.gradient(w, DT, axis=0)
        for s in range(n - 1):  # integrate Euler's equations so the gyro's derivative is the model's
            gyro[s + 1] = gyro[s] + DT * true.ang_acc_B_rad_s2(0.5 * (w[s] + w[s + 1]), gyro[s], w_dot[s])
        gyro -= gyro.mean(axis=0)  # keep the rates small; the constant offset barely changes the torque balance
        acc = true.specific_force_B_m_s2(w, np.zeros((n, 3))) + RNG.normal(0, 0.1, (n, 3))
        flights.append(synthetic_flight(n, rotor=w, gyro=gyro, acc=acc, name=f"r{i}"))
    thrust = ident.fit_flight_thrust(flights, 0)
    assert abs(thrust["k"] / k - 1) < 0.002
    rot = ident.fit_rotation(flights, thrust["k"], prior)
    assert rot["shift"] == 0
    assert abs(rot["I_xx"][0] / inertia[0] - 1) < 0.05 and abs(rot["I_yy"][0] / inertia[1] - 1) < 0.05
    assert abs(rot["k_torque"][0] / k_tau - 1) < 0.05 and abs(rot["rotor_inertia"][0] / j_r - 1) < 0.1


def test_yaml_round_trip(tmp_path):
    est = {
        name: ident.Estimate(name, value, "", 0.0, "", 0.0, "syn")
        for name, value in {
            "k_stand": 2.1e-8,
            "k_force": 2.0e-8,
            "k_torque": 2e-10,
            "omega_max": 2900.0,
            "motor_tau_up_s": 0.05,
            "motor_tau_down_s": 0.1,
            "I_xx": 2e-5,
            "I_yy": 2.1e-5,
            "I_zz": 3.5e-5,
            "drag_xy": 0.01,
            "drag_z": 0.0,
            "motor_delay_s": 0.004,
            "imu_delay_s": 0.004,
            "rotor_inertia": 6e-8,
            "imu_delay_yaw_s": 0.0,
        }.items()
    }
    result = ident.Identification(est, CURVE, (1, 1, 1, 1), None, ["synthetic"], [])
    path = tmp_path / "p.yaml"
    path.write_text(result.yaml_text())
    params = load_params(path)
    assert params.k_force == 2.0e-8 and params.layout == "x" and params.inertia == (2e-5, 2.1e-5, 3.5e-5)
    np.testing.assert_allclose(params.pwm_curve, CURVE, rtol=1e-6)  # the YAML's 7 significant digits
    assert path.read_text().startswith("# Crazyflie 2.1") and "# source: synthetic" in path.read_text()


def test_committed_cf21_config_loads():
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "configs" / "cf21.yaml"
    params = load_params(path).check_can_lift()
    assert params.layout == "x" and params.mass == 0.0347 and params.has_motor_lag
    assert "IMRCLab/crazyflie-data-collection commit" in path.read_text()
