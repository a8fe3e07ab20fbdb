"""Validation math on a synthetic flight whose truth is a known model."""

import math

import numpy as np

from quadcopter_env.physics.params import PRESETS
from quadcopter_env.real import validate as val
from quadcopter_env.real.flight import Flight
from quadcopter_env.real.rigid import RigidModel, model_from_params, rollout

DT = 0.002


def _flight(model, n=1500, speed=2000.0):
    t = np.arange(n) * DT
    rotors = np.full((n, 4), speed)
    hover_acc = np.zeros((n, 3))
    hover_acc[:, 2] = 4 * model.thrust_N(speed) / model.mass_kg
    # Climb under the net force: the logged state is the model's own trajectory.
    a_z = hover_acc[0, 2] - model.g_m_s2
    pos = np.zeros((n, 3))
    pos[:, 2] = 0.5 * a_z * t**2
    vel = np.zeros((n, 3))
    vel[:, 2] = a_z * t
    return Flight(
        "syn",
        t,
        pos,
        vel,
        np.tile([1.0, 0, 0, 0], (n, 1)),
        np.zeros((n, 3)),
        hover_acc,
        rotors,
        rotors * 20,
        np.full(n, 3.7),
    )


def test_true_model_scores_zero_and_a_wrong_one_its_error():
    true = model_from_params(PRESETS["cf2x"], "true")
    f = _flight(true)
    s = val.score(true, f)
    assert s.sf_rmse < 1e-9 and max(s.aa_rmse) < 1e-6
    assert max(s.pos_err_m) < 1e-9 and max(s.att_err_rad) < 1e-6
    wrong = RigidModel(
        "wrong", true.mass_kg, true.arm_d_m, (0, 0, 1.1 * true.thrust_coef[2]), true.yaw_coef, true.inertia_kg_m2
    )
    s = val.score(wrong, f)
    extra_acc = 0.1 * 4 * true.thrust_N(2000.0) / true.mass_kg
    assert math.isclose(s.sf_rmse, extra_acc, rel_tol=1e-9)
    assert math.isclose(s.pos_err_m[1], 0.5 * extra_acc * 0.5**2, rel_tol=0.02)  # 0.5 s horizon, z only


def test_rollout_roll_torque_matches_euler_equations():
    m = model_from_params(PRESETS["cf2x"], "m")
    w = np.array([[[2000.0, 2000.0, 2010.0, 2010.0]]])  # left rotors faster: +roll
    alpha = m.ang_acc_B_rad_s2(w[0, 0], np.zeros(3))
    assert alpha[0] > 0 and abs(alpha[1]) < 1e-9
    h = 10
    _, q = rollout(
        m,
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        np.array([[1.0, 0, 0, 0]]),
        np.zeros((1, 3)),
        np.repeat(w, h, axis=0),
        np.full((h, 1), DT),
    )
    angle = 2 * math.atan2(q[0, 1], q[0, 0])
    assert math.isclose(angle, 0.5 * alpha[0] * (h * DT) ** 2, rel_tol=1e-3)
