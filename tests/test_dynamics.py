"""Physics invariants of model.md section 9 (items 1-8) and the batched dynamics API.

The reference solution here is written independently of the library: a plain numpy transcription
of model.md section 3 in vector form (general Euler equations ``I w' = M - w x I w``, Rodrigues
rotation matrix, ``q' = q (x) (0, w) / 2``), integrated with scipy
``solve_ivp(method="DOP853", rtol=1e-12, atol=1e-12)``, one call per zero-order-hold control period.
Paper (Euler-angle) states of the reference are built with scipy's ``Rotation.as_euler("XYZ")``
and an independently assembled ``J``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from quadcopter_env.physics.dynamics import (
    STATE_SIZE,
    euler_state_derivative,
    make_state,
    paper_state_from_state,
    rk4_step,
    state_derivative,
    state_from_paper_state,
)
from quadcopter_env.physics.params import PRESETS, QuadParams
from quadcopter_env.physics.rotations import euler_from_quat, quat_multiply, rotmat_from_quat

SEED = PRESETS["seed"]
CRAZYFLIE = PRESETS["crazyflie"]
TOL = 1e-12  # DOP853 tolerance of the reference


def time_scale(params: QuadParams) -> float:
    """sqrt(L/g): the natural time unit of the rotational dynamics (1 s seed, 64 ms crazyflie)."""
    return float(np.sqrt(params.arm_length / params.g))


# ------------------------------------------------------------------------------------------------
# Independent reference.


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def reference_rhs(t, y, u2, m, L, g, k, kt):
    """model.md section 3, quaternion form; ``u2`` = squared (clipped) motor speeds (f, l, b, r)."""
    v, q, w = y[3:6], y[6:10], y[10:13]
    qn = q / np.sqrt(q @ q)
    s, e = qn[0], qn[1:]
    K = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
    R = np.eye(3) + 2.0 * s * K + 2.0 * K @ K  # Rodrigues form of R(q)
    f, l, b, r = u2  # noqa: E741
    acc = R[:, 2] * (k * (f + l + b + r) / m) - np.array([0.0, 0.0, g])
    inertia = np.array([m * L * L / 2.0, m * L * L / 2.0, m * L * L])
    moment = np.array([k * L * (l - r), k * L * (b - f), kt * (f + b - l - r)])
    w_dot = (moment - _cross(w, inertia * w)) / inertia
    q_dot = 0.5 * np.concatenate([[-(q[1:] @ w)], q[0] * w + _cross(q[1:], w)])
    return np.concatenate([v, acc, q_dot, w_dot])


def _squared_speeds(omega: np.ndarray, params: QuadParams) -> np.ndarray:
    return np.clip(np.asarray(omega, dtype=float), params.omega_min, params.omega_max) ** 2


def reference_trajectory(x0, omegas, params: QuadParams, dt: float) -> np.ndarray:
    """States at the control instants, ``(len(omegas) + 1, 13)``; speeds held over each ``dt``."""
    args = (params.mass, params.arm_length, params.g, params.k_force, params.k_torque)
    out = [np.asarray(x0, dtype=float)]
    for omega in omegas:
        sol = solve_ivp(
            reference_rhs,
            (0.0, dt),
            out[-1],
            method="DOP853",
            rtol=TOL,
            atol=TOL,
            args=(_squared_speeds(omega, params), *args),
        )
        assert sol.success
        out.append(sol.y[:, -1])
    return np.array(out)


def reference_paper_state(x: np.ndarray) -> np.ndarray:
    """13-state -> paper state with scipy Euler angles and ``J`` assembled column by column
    (model.md 3): ``w_C = Rz(c)^T Ry(b)^T a' e_x + Rz(c)^T b' e_y + c' e_z``."""
    euler = Rotation.from_quat(x[[7, 8, 9, 6]]).as_euler("XYZ")
    b, c = euler[1], euler[2]
    col_a = Rotation.from_euler("YZ", [b, c]).inv().apply([1.0, 0.0, 0.0])
    col_b = Rotation.from_euler("Z", c).inv().apply([0.0, 1.0, 0.0])
    J = np.stack([col_a, col_b, [0.0, 0.0, 1.0]], axis=-1)
    rates = np.linalg.solve(J, x[10:13])
    return np.concatenate([x[0:3], euler, x[3:6], rates])


def library_trajectory(x0, omegas, params: QuadParams, dt: float, substeps: int = 1) -> np.ndarray:
    out = [np.asarray(x0, dtype=float)]
    for omega in omegas:
        out.append(rk4_step(out[-1], omega, params, dt, substeps))
    return np.array(out)


def state_error(a: np.ndarray, b: np.ndarray) -> float:
    """Max abs difference over the 13 components; the quaternion is compared sign-consistently."""
    a, b = np.asarray(a), np.asarray(b)
    rest = np.abs(np.delete(a - b, range(6, 10), axis=-1)).max()
    dq = np.minimum(np.abs(a[..., 6:10] - b[..., 6:10]).max(-1), np.abs(a[..., 6:10] + b[..., 6:10]).max(-1))
    return float(max(rest, dq.max()))


def random_state(rng, params: QuadParams, rate_scale: float = 1.0, tilt: float = 0.4) -> np.ndarray:
    """A start state with body rates of ``rate_scale`` per natural time unit of ``params``."""
    w = rng.uniform(-1.0, 1.0, 3) * rate_scale / time_scale(params)
    return make_state(
        p_N=rng.uniform(-1.0, 1.0, 3) + np.array([0.0, 0.0, 1.0]),
        v_N=rng.uniform(-0.5, 0.5, 3),
        euler=[*rng.uniform(-tilt, tilt, 2), rng.uniform(-np.pi, np.pi)],
        w_C=w,
    )


def test_reference_rhs_is_not_the_library_by_accident():
    """Sanity of the reference: hover is an equilibrium; roll torque has the model.md sign."""
    wh = SEED.omega_hover
    x = make_state(euler=(0.0, 0.0, 0.7))
    args = (1.0, 1.0, 1.0, 1.0, 1.0)
    np.testing.assert_allclose(reference_rhs(0, x, np.full(4, wh**2), *args), 0.0, atol=1e-16)
    roll = reference_rhs(0, make_state(), np.array([0.0, 1.0, 0.0, 0.0]), *args)
    assert roll[10] == pytest.approx(2.0)  # M_x / I_t = k L / (m L^2 / 2)


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_state_derivative_matches_reference_rhs(params):
    rng = np.random.default_rng(1)
    for _ in range(50):
        x = random_state(rng, params, rate_scale=3.0, tilt=1.5)
        omega = rng.uniform(0.0, 1.2 * params.omega_max, 4)  # includes clipped speeds
        ref = reference_rhs(
            0.0,
            x,
            _squared_speeds(omega, params),
            params.mass,
            params.arm_length,
            params.g,
            params.k_force,
            params.k_torque,
        )
        # Same formulas, different arithmetic: agreement to a few ulps of the largest term.
        scale = np.abs(ref).max()
        np.testing.assert_allclose(state_derivative(x, omega, params), ref, rtol=0, atol=1e-13 * scale)


# ------------------------------------------------------------------------------------------------
# 1. Free fall.


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_free_fall_is_analytic(params):
    rng = np.random.default_rng(2)
    x0 = random_state(rng, params, rate_scale=2.0)  # tumbling: the attitude keeps rotating
    dt, n = 0.01, 150
    traj = library_trajectory(x0, np.zeros((n, 4)), params, dt)
    t = dt * np.arange(n + 1)[:, None]
    p_exact = x0[0:3] + x0[3:6] * t - 0.5 * params.g * t**2 * np.array([0.0, 0.0, 1.0])
    v_exact = x0[3:6] - params.g * t * np.array([0.0, 0.0, 1.0])
    # RK4 integrates this quadratic exactly: only rounding (1e-12 m over 150 steps of ~1 m).
    np.testing.assert_allclose(traj[:, 0:3], p_exact, rtol=0, atol=1e-12)
    np.testing.assert_allclose(traj[:, 3:6], v_exact, rtol=0, atol=1e-12)
    # Zero thrust: the translational motion is independent of the (changing) attitude.
    assert np.abs(traj[-1, 6:10] - x0[6:10]).max() > 0.1


# ------------------------------------------------------------------------------------------------
# 2. Hover equilibrium at any yaw.


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_hover_is_exactly_constant_at_any_yaw(params):
    yaws = np.concatenate([np.linspace(-np.pi, np.pi, 41), np.random.default_rng(3).uniform(-4, 4, 60)])
    x0 = make_state(p_N=[0.3, -0.2, 1.0], euler=np.stack([0 * yaws, 0 * yaws, yaws], axis=-1))
    omega = np.full(4, params.omega_hover)
    # The derivative is exactly zero: 4 k w_h^2 / m - g rounds to 0 and no term depends on yaw.
    assert np.array_equal(state_derivative(x0, omega, params), np.zeros_like(x0))
    x1 = rk4_step(x0, omega, params, 0.01)
    # The first step only renormalises q (|q| = 1 to an ulp after make_state): at most 1 ulp change.
    np.testing.assert_allclose(x1, x0, rtol=0, atol=2.3e-16)
    x = x1
    for _ in range(300):
        x = rk4_step(x, omega, params, 0.01)
    assert np.array_equal(x, x1)  # then bit-for-bit constant


# ------------------------------------------------------------------------------------------------
# 3. Constant tilt.


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_constant_tilt_acceleration_is_analytic(params):
    rng = np.random.default_rng(4)
    for _ in range(5):
        a, b, c = rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-np.pi, np.pi)
        x0 = make_state(p_N=rng.uniform(-1, 1, 3), v_N=rng.uniform(-1, 1, 3), euler=[a, b, c])
        omega = np.full(4, params.omega_hover)
        g = params.g
        acc = g * np.array([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)]) - [0, 0, g]
        dt, n = 0.01, 100
        traj = library_trajectory(x0, np.tile(omega, (n, 1)), params, dt)
        t = dt * np.arange(n + 1)[:, None]
        # No torque, w = 0: attitude, w stay put; p is an exact quadratic for RK4 (rounding only).
        np.testing.assert_array_equal(traj[:, 10:13], 0.0)
        np.testing.assert_allclose(traj[:, 6:10], np.tile(x0[6:10], (n + 1, 1)), rtol=0, atol=1e-15)
        np.testing.assert_allclose(traj[:, 3:6], x0[3:6] + acc * t, rtol=0, atol=1e-13 * max(1, g))
        np.testing.assert_allclose(
            traj[:, 0:3], x0[0:3] + x0[3:6] * t + 0.5 * acc * t**2, rtol=0, atol=1e-13 * max(1, g)
        )
        np.testing.assert_allclose(state_derivative(traj[-1], omega, params)[3:6], acc, atol=1e-13 * g)


# ------------------------------------------------------------------------------------------------
# 4. Motors off: energy, inertial angular momentum, w_z and |w_xy|.


@pytest.mark.parametrize("with_g", [True, False], ids=["g", "no-g"])
@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_motors_off_conserves_energy_and_angular_momentum(params, with_g):
    tau = time_scale(params)
    if not with_g:
        params = dataclasses.replace(params, g=0.0)
    x0 = make_state(
        p_N=(0.1, 0.2, 1.0),
        v_N=(0.3, -0.2, 0.1),
        euler=(0.3, -0.4, 0.5),
        w_C=np.array([1.5, -0.8, 2.0]) / tau,
    )
    inertia = np.array([params.inertia_t, params.inertia_t, params.inertia_z])

    def energy(x):
        return (
            0.5 * (inertia * x[..., 10:13] ** 2).sum(-1)
            + 0.5 * params.mass * (x[..., 3:6] ** 2).sum(-1)
            + params.mass * params.g * x[..., 2]
        )

    dt, n = 0.01 * tau, 1000  # 1000 steps, |w| h ~ 0.03 rad per RK4 substep
    traj = library_trajectory(x0, np.zeros((n, 4)), params, dt, substeps=4)
    e_scale = 0.5 * (inertia * x0[10:13] ** 2).sum() + 0.5 * params.mass * (x0[3:6] ** 2).sum()
    e_scale += params.mass * params.g * abs(x0[2])
    # RK4 is not symplectic: the tolerance is its O(h^4) truncation, not 0 (measured: energy 8e-13,
    # angular momentum 8e-12, relative; without the 4 substeps both grow 256-fold).
    np.testing.assert_allclose(energy(traj), energy(x0), rtol=0, atol=1e-11 * e_scale)
    H = np.einsum("nij,nj->ni", rotmat_from_quat(traj[:, 6:10]), inertia * traj[:, 10:13])
    H0 = H[0]
    np.testing.assert_allclose(H, np.tile(H0, (n + 1, 1)), rtol=0, atol=3e-11 * np.linalg.norm(H0))
    # w_z' = 0 exactly (axisymmetric body, no torque): RK4 keeps it bit for bit.
    np.testing.assert_array_equal(traj[:, 12], x0[12])
    wxy = np.hypot(traj[:, 10], traj[:, 11])
    # (w_x, w_y) rotate at rate w_z (I_z - I_t)/I_t; RK4's amplitude error is (w_z h)^6/144 per
    # step, 4e-13 in all (measured).
    np.testing.assert_allclose(wxy, wxy[0], rtol=2e-12)
    assert np.abs(traj[-1, 10:12] - x0[10:12]).max() > 0.1 * wxy[0]  # w_xy did rotate
    # ...and the tumbling matches the independent reference (torque-free precession) every 100
    # steps (measured 1.5e-10 / tau: RK4 phase error of the fast precession).
    ref = reference_trajectory(x0, np.zeros((10, 4)), params, 100 * dt)
    assert state_error(traj[::100], ref) < 1e-9 / tau


# ------------------------------------------------------------------------------------------------
# 5. Euler form vs quaternion form.


def _integrate_held(rhs, y0, omegas, params, dt):
    """DOP853 at TOL through each control period, motor speeds held: ``rhs(y, omega, params)``."""
    out = [np.asarray(y0, dtype=float)]
    for omega in omegas:
        sol = solve_ivp(
            lambda t, y, u=omega: rhs(y, u, params), (0.0, dt), out[-1], method="DOP853", rtol=TOL, atol=TOL
        )
        out.append(sol.y[:, -1])
    return np.array(out)


def _integrate_euler_form(s0, omegas, params, dt):
    return _integrate_held(euler_state_derivative, s0, omegas, params, dt)


def _integrate_quaternion_form(x0, omegas, params, dt):
    return _integrate_held(state_derivative, x0, omegas, params, dt)


def _paper_error(a: np.ndarray, b: np.ndarray) -> float:
    d = a - b
    d[..., 3:6] = np.angle(np.exp(1j * d[..., 3:6]))  # angles modulo 2 pi
    return float(np.abs(d).max())


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_euler_form_agrees_with_quaternion_form(params):
    rng = np.random.default_rng(5)
    tau = time_scale(params)
    dt, n = 0.25 * tau, 8  # 2 natural time units, 8 zero-order-hold periods
    wh = params.omega_hover
    checked = 0
    for _ in range(8):
        x0 = random_state(rng, params, rate_scale=0.5, tilt=0.5)
        omegas = wh * rng.uniform(0.8, 1.2, (n, 4))
        ref = reference_trajectory(x0, omegas, params, dt)
        ref_paper = np.array([reference_paper_state(x) for x in ref])
        # Only paths that stay away from gimbal lock (|cos b| > 0.3) are in the claim.
        if np.abs(np.cos(ref_paper[:, 4])).min() < 0.3:
            continue
        checked += 1
        # The library's own conversion agrees with scipy + independent J.
        assert _paper_error(paper_state_from_state(ref), ref_paper) < 1e-12
        euler_form = _integrate_euler_form(paper_state_from_state(x0), omegas, params, dt)
        quat_form = _integrate_quaternion_form(x0, omegas, params, dt)
        # model.md 9.5 asks <= 1e-8; all three use DOP853 at 1e-12 and agree to <= 2e-12 (measured),
        # so 1e-10 leaves room for error growth along other paths and still catches any model slip.
        assert _paper_error(euler_form, ref_paper) < 1e-10
        assert state_error(quat_form, ref) < 1e-10
        assert _paper_error(euler_form, paper_state_from_state(quat_form)) < 1e-10
        # The environment's RK4 with steps of 0.01 natural time units: measured <= 5e-11.
        rk4 = library_trajectory(x0, omegas, params, dt, substeps=25)
        assert state_error(rk4, ref) < 1e-9
    assert checked >= 4


def test_euler_form_breaks_down_only_at_gimbal_lock():
    """The Euler form is singular at cos b = 0; the quaternion form is not (model.md 3 and 8)."""
    s = paper_state_from_state(make_state(euler=(0.2, np.pi / 2, 0.3), w_C=(0.5, 0.1, 0.2)))
    s[4] = np.pi / 2
    with np.errstate(divide="ignore", invalid="ignore"):
        d = euler_state_derivative(s, np.full(4, 0.3), SEED)
    assert not np.all(np.isfinite(d)) or np.abs(d).max() > 1e12
    x = make_state(euler=(0.2, np.pi / 2, 0.3), w_C=(0.5, 0.1, 0.2))
    assert np.all(np.isfinite(rk4_step(x, np.full(4, 0.3), SEED, 0.01, 10)))


# ------------------------------------------------------------------------------------------------
# 6. RK4 convergence order.


def test_rk4_error_ratio_is_16_per_halving():
    x0 = make_state(p_N=(0.1, 0.2, 1.0), v_N=(0.3, -0.2, 0.1), euler=(0.3, -0.4, 0.5), w_C=(1.5, -0.8, 2.0))
    omega = np.array([0.3, 0.6, 0.4, 0.5])
    T = 2.0
    ref = reference_trajectory(x0, [omega], SEED, T)[-1]
    errors = np.array([state_error(rk4_step(x0, omega, SEED, T, n), ref) for n in (40, 80, 160, 320)])
    # Smallest error (~6e-10) stays 500x above the reference's 1e-12 tolerance.
    assert errors[-1] > 500 * TOL
    ratios = errors[:-1] / errors[1:]
    # Asymptotic RK4 regime: measured 15.3, 15.7, 15.9; a 2nd/3rd-order bug would give 4 or 8.
    assert np.all((ratios > 14.5) & (ratios < 17.5)), ratios
    order = np.polyfit(np.log([40, 80, 160, 320]), -np.log(errors), 1)[0]
    assert 3.9 < order < 4.1


# ------------------------------------------------------------------------------------------------
# 7. Symmetries.


def _random_controls(rng, params, n, spread=0.3):
    return params.omega_hover * rng.uniform(1 - spread, 1 + spread, (n, 4))


QZ_PI = np.array([0.0, 0.0, 0.0, 1.0])


def test_symmetry_relabel_motors_and_turn_body_half_way():
    """(f,l,b,r) -> (b,r,f,l), c -> c + pi, (w_x, w_y) -> -(w_x, w_y): same motion (model.md 7a)."""
    rng = np.random.default_rng(7)
    for params in (SEED, CRAZYFLIE):
        x0 = random_state(rng, params, rate_scale=1.0)
        omegas = _random_controls(rng, params, 50)
        dt = 0.02 * time_scale(params)
        y0 = x0.copy()
        y0[6:10] = quat_multiply(x0[6:10], QZ_PI)
        y0[10:12] *= -1
        np.testing.assert_allclose(
            paper_state_from_state(y0)[5],
            np.angle(np.exp(1j * (paper_state_from_state(x0)[5] + np.pi))),
        )
        tx = library_trajectory(x0, omegas, params, dt)
        ty = library_trajectory(y0, omegas[:, [2, 3, 0, 1]], params, dt)
        mapped = tx.copy()
        mapped[:, 6:10] = quat_multiply(tx[:, 6:10], QZ_PI)
        mapped[:, 10:12] *= -1
        # Only the order of floating-point sums differs: rounding-level agreement (measured 3e-16).
        assert state_error(ty, mapped) < 1e-14 / time_scale(params)
        assert state_error(tx, tx[0]) > 0.01  # the trajectory is not trivial


def _rotate_about_n_z(x, psi):
    c, s = np.cos(psi), np.sin(psi)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    y = np.array(x, copy=True)
    y[..., 0:3] = x[..., 0:3] @ Rz.T
    y[..., 3:6] = x[..., 3:6] @ Rz.T
    y[..., 6:10] = quat_multiply(np.array([np.cos(psi / 2), 0.0, 0.0, np.sin(psi / 2)]), x[..., 6:10])
    return y  # w_C is in body axes: unchanged


def test_symmetry_rotation_about_n_z():
    """Rotating the start state about n_z rotates the whole trajectory (model.md 7b)."""
    rng = np.random.default_rng(8)
    for params in (SEED, CRAZYFLIE):
        x0 = random_state(rng, params, rate_scale=1.0)
        omegas = _random_controls(rng, params, 50)
        dt = 0.02 * time_scale(params)
        tx = library_trajectory(x0, omegas, params, dt)
        ty = library_trajectory(_rotate_about_n_z(x0, 1.234), omegas, params, dt)
        assert state_error(ty, _rotate_about_n_z(tx, 1.234)) < 1e-14 / time_scale(params)  # rounding (measured 6e-16)
        assert state_error(ty, tx) > 0.1


def _mirror(x):
    """y -> -y: p_y, v_y flip; (a, c) -> -(a, c): q -> (w, -x, y, -z); w_C -> (-w_x, w_y, -w_z)."""
    y = np.array(x, copy=True)
    y[..., [1, 4]] *= -1
    y[..., [7, 9]] *= -1
    y[..., [10, 12]] *= -1
    return y


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_symmetry_mirror_is_exact_only_without_drag_torque(params):
    """Mirror y -> -y with l <-> r and (a, c) -> -(a, c) (model.md 7c): a mirror flips every rotor's
    spin, so the yaw drag torque breaks it unless k_tau = 0."""
    rng = np.random.default_rng(9)
    x0 = random_state(rng, params, rate_scale=1.0)
    omegas = _random_controls(rng, params, 60)
    dt = 0.02 * time_scale(params)
    e0, e1 = paper_state_from_state(x0)[3:6], paper_state_from_state(_mirror(x0))[3:6]
    np.testing.assert_allclose(e1, e0 * [-1, 1, -1], atol=1e-15)
    swapped = omegas[:, [0, 3, 2, 1]]
    no_drag = dataclasses.replace(params, k_torque=0.0)
    tx = library_trajectory(x0, omegas, no_drag, dt)
    ty = library_trajectory(_mirror(x0), swapped, no_drag, dt)
    assert state_error(ty, _mirror(tx)) < 1e-14 / time_scale(params)  # rounding (measured 4e-16)
    tx = library_trajectory(x0, omegas, params, dt)
    ty = library_trajectory(_mirror(x0), swapped, params, dt)
    assert state_error(ty, _mirror(tx)) > 1e-3 / time_scale(params)


@pytest.mark.parametrize("params", [SEED, CRAZYFLIE], ids=["seed", "crazyflie"])
def test_symmetry_time_reversal(params):
    """After T, flipping v and w and integrating T (controls reversed) returns to the start."""
    rng = np.random.default_rng(10)
    x0 = random_state(rng, params, rate_scale=1.0)
    omegas = _random_controls(rng, params, 40)
    dt = 0.05 * time_scale(params)

    def flip(x):
        y = np.array(x, copy=True)
        y[..., 3:6] *= -1
        y[..., 10:13] *= -1
        return y

    forward = library_trajectory(x0, omegas, params, dt, substeps=10)
    back = library_trajectory(flip(forward[-1]), omegas[::-1], params, dt, substeps=10)
    assert state_error(forward[-1], x0) > 0.1
    # RK4 is not a symmetric scheme: the round trip errs by its O(h^4) truncation (measured 7e-14).
    assert state_error(flip(back[-1]), x0) < 1e-12 / time_scale(params)
    np.testing.assert_allclose(back[::-1, 0:3], forward[:, 0:3], rtol=0, atol=1e-12)


# ------------------------------------------------------------------------------------------------
# 8. Sign table of model.md section 5.

# config: (f, l, b, r) / w_h, exact z''/g, exact w' in units of (g/L, g/L, g k_tau / (k L^2)).
CONFIGS = {
    "zero": ((0, 0, 0, 0), -1.0, (0, 0, 0)),
    "low": ((0.5, 0.5, 0.5, 0.5), -0.75, (0, 0, 0)),
    "balanced": ((1, 1, 1, 1), 0.0, (0, 0, 0)),
    "high": ((2, 2, 2, 2), 3.0, (0, 0, 0)),
    "roll": ((0, 0.25, 0, 0.75), -0.84375, (-0.25, 0, -0.15625)),
    "pitch": ((0.75, 0, 0.25, 0), -0.84375, (0, -0.25, 0.15625)),
    "yaw": ((0.375, 0.125, 0.375, 0.125), -0.921875, (0, 0, 0.0625)),
}
# The table's printed (rounded) columns, checked as printed.
TABLE_ZDD = {
    "zero": -1,
    "low": -0.75,
    "balanced": 0,
    "high": 3,
    "roll": -0.844,
    "pitch": -0.844,
    "yaw": -0.922,
}
TABLE_WDOT = {  # (printed values, half a unit of the last printed digit)
    "seed": {
        "roll": ((-0.25, 0, -0.156), 5e-4),
        "pitch": ((0, -0.25, 0.156), 5e-4),
        "yaw": ((0, 0, 0.0625), 5e-5),
    },
    "crazyflie": {
        "roll": ((-61.8, 0, -24.4), 0.05),
        "pitch": ((0, -61.8, 24.4), 0.05),
        "yaw": ((0, 0, 9.77), 0.005),
    },
}


@pytest.mark.parametrize("config", list(CONFIGS))
@pytest.mark.parametrize("name", ["seed", "crazyflie"])
def test_sign_table_initial_values(name, config):
    params = PRESETS[name]
    ratios, zdd, wdot = CONFIGS[config]
    if name == "crazyflie" and config == "high":
        zdd = 1.25  # clipped to omega_max = 1.5 w_h: 4 k (1.5 w_h)^2 = 2.25 m g
    g, L = params.g, params.arm_length
    units = np.array([g / L, g / L, g * params.k_torque / (params.k_force * L**2)])
    d = state_derivative(make_state(p_N=(0, 0, 1)), np.array(ratios) * params.omega_hover, params)
    assert d[5] / g == pytest.approx(zdd, abs=1e-12)
    np.testing.assert_allclose(d[3:5], 0.0, atol=1e-15 * g)  # no sideways push at rest
    np.testing.assert_allclose(d[10:13], np.array(wdot) * units, rtol=1e-12, atol=1e-12 * units.max())
    # The printed table, to half a unit of its last printed digit.
    printed = TABLE_ZDD[config] if not (name == "crazyflie" and config == "high") else 1.25
    assert d[5] / g == pytest.approx(printed, abs=5e-4)
    if config in TABLE_WDOT[name]:
        values, half_unit = TABLE_WDOT[name][config]
        np.testing.assert_allclose(d[10:13], values, rtol=0, atol=half_unit)


def test_seed_high_is_unclipped_and_crazyflie_high_clips():
    assert SEED.omega_max == pytest.approx(2 * SEED.omega_hover, rel=1e-15)
    rest = make_state()
    d_hi = state_derivative(rest, np.full(4, 2 * CRAZYFLIE.omega_hover), CRAZYFLIE)
    d_max = state_derivative(rest, np.full(4, CRAZYFLIE.omega_max), CRAZYFLIE)
    assert np.array_equal(d_hi, d_max)
    assert d_hi[5] / CRAZYFLIE.g == pytest.approx(1.25, abs=1e-12)
    assert state_derivative(rest, np.full(4, 1.0), SEED)[5] == pytest.approx(3.0, abs=1e-15)


@pytest.mark.parametrize("name", ["seed", "crazyflie"])
def test_sign_table_growth_and_drift(name):
    """Signs after half a natural time unit (0.5 s seed, 32 ms crazyflie), from rest at (0,0,1)."""
    params = PRESETS[name]
    tau = time_scale(params)
    n, dt = 50, 0.01 * tau

    def run(config):
        ratios = np.array(CONFIGS[config][0])
        traj = library_trajectory(make_state(p_N=(0, 0, 1)), np.tile(ratios * params.omega_hover, (n, 1)), params, dt)
        end = paper_state_from_state(traj[-1])
        return end[0:3] - [0, 0, 1], end[3:6]

    for config in ("zero", "low", "high", "yaw"):
        dp, ang = run(config)
        assert ang[0] == 0 and ang[1] == 0  # level, exactly
        assert dp[0] == 0 and dp[1] == 0
        if config == "yaw":
            assert ang[2] > 1e-3  # c > 0 only
        else:
            assert ang[2] == 0
    assert run("zero")[0][2] == pytest.approx(-0.5 * params.g * (n * dt) ** 2, rel=1e-12)
    assert run("low")[0][2] < 0
    assert run("yaw")[0][2] < 0
    assert run("high")[0][2] > 0
    dp, ang = run("balanced")  # equilibrium: stays at rest
    assert np.all(dp == 0) and np.all(ang == 0)

    dp, (a, b, c) = run("roll")
    assert a < -1e-2 and c < -1e-2  # primary
    assert 1e-6 < b < 0.1 * abs(a)  # second order, b > 0
    assert dp[1] > 0 and abs(dp[0]) < 0.1 * dp[1]  # drifts +y (left)
    assert dp[2] < 0  # falls

    dp, (a, b, c) = run("pitch")
    assert b < -1e-2 and c > 1e-2  # nose up, c > 0
    assert 1e-6 < a < 0.1 * abs(b)  # then a > 0
    assert dp[0] < 0 and abs(dp[1]) < 0.1 * abs(dp[0])  # drifts -x
    assert dp[2] < 0


# ------------------------------------------------------------------------------------------------
# Batching, per-vehicle parameters, unit quaternion, API checks.


@pytest.mark.parametrize("shape", [(), (1,), (5,), (2, 3), (2, 1, 3)])
def test_batching_over_leading_shapes(shape):
    rng = np.random.default_rng(11)
    flat = int(np.prod(shape))
    xs = np.array([random_state(rng, SEED, 2.0, 1.0) for _ in range(flat)]).reshape(*shape, 13)
    om = rng.uniform(0, 1.2, (*shape, 4))
    d = state_derivative(xs, om, SEED)
    y = rk4_step(xs, om, SEED, 0.05, 3)
    assert d.shape == y.shape == (*shape, STATE_SIZE)
    for idx in np.ndindex(*shape):
        # Same compiled kernel row by row: bit-for-bit equal.
        assert np.array_equal(d[idx], state_derivative(xs[idx], om[idx], SEED))
        assert np.array_equal(y[idx], rk4_step(xs[idx], om[idx], SEED, 0.05, 3))
    paper = paper_state_from_state(xs)
    assert paper.shape == (*shape, 12)
    assert euler_state_derivative(paper, om, SEED).shape == (*shape, 12)


def test_broadcasting_between_state_and_motor_batches():
    rng = np.random.default_rng(12)
    x = random_state(rng, SEED)
    om = rng.uniform(0, 1, (4, 4))
    y = rk4_step(x, om, SEED, 0.01)
    assert y.shape == (4, 13)
    for i in range(4):
        assert np.array_equal(y[i], rk4_step(x, om[i], SEED, 0.01))
    xs = np.stack([x, random_state(rng, SEED)])[:, None, :]  # (2, 1, 13) with (4, 4) -> (2, 4, 13)
    assert rk4_step(xs, om, SEED, 0.01).shape == (2, 4, 13)


def _per_vehicle(n: int) -> tuple[QuadParams, list[QuadParams]]:
    rng = np.random.default_rng(13)
    rows = []
    for _ in range(n):
        m, L = rng.uniform(0.5, 2.0), rng.uniform(0.3, 1.5)
        rows.append(
            QuadParams(
                mass=m,
                arm_length=L,
                g=rng.uniform(0.5, 10),
                k_force=rng.uniform(0.5, 2),
                k_torque=rng.uniform(0, 1),
                omega_min=rng.uniform(0, 0.5),
                omega_max=rng.uniform(1, 3),
            )
        )
    fields = {f: np.array([getattr(r, f) for r in rows]) for f in ("mass", "arm_length", "g", "k_force")}
    fields |= {f: np.array([getattr(r, f) for r in rows]) for f in ("k_torque", "omega_min", "omega_max")}
    return QuadParams(**fields), rows


@pytest.mark.parametrize("n", [3, 4])  # n = 4 = motor count would hide a wrong broadcast axis
def test_per_vehicle_params(n):
    batched, rows = _per_vehicle(n)
    assert batched.num_vehicles == n
    rng = np.random.default_rng(14)
    xs = np.array([random_state(rng, SEED, 1.0, 0.5) for _ in range(n)])
    om = rng.uniform(0.0, 4.0, (n, 4))  # many speeds outside [omega_min, omega_max]: clipping per vehicle
    d = state_derivative(xs, om, batched)
    y = rk4_step(xs, om, batched, 0.02, 2)
    paper = paper_state_from_state(xs)
    e = euler_state_derivative(paper, om, batched)
    for i, p in enumerate(rows):
        assert np.array_equal(d[i], state_derivative(xs[i], om[i], p))
        assert np.array_equal(y[i], rk4_step(xs[i], om[i], p, 0.02, 2))
        np.testing.assert_allclose(e[i], euler_state_derivative(paper[i], om[i], p), rtol=1e-14, atol=1e-14)
    # A (B, N, 13) batch broadcasts the per-vehicle axis.
    big = rk4_step(np.stack([xs, xs]), np.stack([om, om]), batched, 0.02, 2)
    assert np.array_equal(big[1], y)
    with pytest.raises(ValueError):  # a batch that does not match the vehicle count
        rk4_step(xs[:2], om[:2], batched, 0.01)


def test_euler_form_matches_quaternion_form_pointwise():
    """The Euler form's q'' equals d/dt of J^-1 w along the reference flow (central difference)."""
    rng = np.random.default_rng(15)
    for params in (SEED, CRAZYFLIE):
        for _ in range(10):
            x = random_state(rng, params, rate_scale=2.0, tilt=0.8)
            om = params.omega_hover * rng.uniform(0.5, 1.4, 4)
            s = paper_state_from_state(x)
            d_euler = euler_state_derivative(s, om, params)
            d_quat = state_derivative(x, om, params)
            np.testing.assert_allclose(d_euler[0:3], s[6:9], rtol=0, atol=0)
            np.testing.assert_allclose(d_euler[6:9], d_quat[3:6], rtol=1e-13, atol=1e-13 * params.g)
            # Central difference of the paper rates along the exact (reference) flow: O(h^2) ~ 1e-9.
            h = 1e-4 * time_scale(params)
            fwd = reference_trajectory(x, [om], params, h)[-1]
            bwd = reference_trajectory(x, [om], params, -h)[-1]
            numeric = (reference_paper_state(fwd)[9:12] - reference_paper_state(bwd)[9:12]) / (2 * h)
            scale = np.abs(d_euler[9:12]).max() + 1.0 / time_scale(params) ** 2
            np.testing.assert_allclose(d_euler[9:12], numeric, rtol=0, atol=1e-6 * scale)


def test_quaternion_stays_unit():
    rng = np.random.default_rng(16)
    x = np.array([random_state(rng, SEED, 5.0, 1.5) for _ in range(20)])
    for _ in range(300):
        x = rk4_step(x, rng.uniform(0, 1, (20, 4)), SEED, 0.05)
    # Renormalised after every RK4 step: |q| = 1 to a few ulps, never drifting.
    np.testing.assert_allclose(np.linalg.norm(x[:, 6:10], axis=-1), 1.0, rtol=0, atol=4.5e-16)
    assert np.abs(x[:, 10:13]).max() > 1.0  # really tumbling


def test_motor_speeds_are_clipped_to_limits():
    p = dataclasses.replace(SEED, omega_min=0.2, omega_max=0.8)
    x = make_state(euler=(0.1, 0.2, 0.3), w_C=(0.1, -0.2, 0.3))
    raw = np.array([-1.0, 0.1, 0.9, 5.0])
    clipped = np.array([0.2, 0.2, 0.8, 0.8])
    assert np.array_equal(state_derivative(x, raw, p), state_derivative(x, clipped, p))
    assert np.array_equal(rk4_step(x, raw, p, 0.01), rk4_step(x, clipped, p, 0.01))
    s = paper_state_from_state(x)
    assert np.array_equal(euler_state_derivative(s, raw, p), euler_state_derivative(s, clipped, p))


def test_rk4_step_validates_and_does_not_mutate():
    x = make_state(w_C=(0.1, 0.2, 0.3))
    before = x.copy()
    rk4_step(x, np.full(4, 0.5), SEED, 0.01, 5)
    assert np.array_equal(x, before)
    for dt in (0.0, -0.01, np.nan, np.inf):
        with pytest.raises(ValueError, match="dt"):
            rk4_step(x, np.zeros(4), SEED, dt)
    for n in (0, -1, 1.5):
        with pytest.raises(ValueError, match="substeps"):
            rk4_step(x, np.zeros(4), SEED, 0.01, n)
    # n substeps of dt/n equal n calls of dt/n.
    y = x
    for _ in range(4):
        y = rk4_step(y, np.full(4, 0.6), SEED, 0.0025)
    np.testing.assert_allclose(rk4_step(x, np.full(4, 0.6), SEED, 0.01, 4), y, rtol=0, atol=1e-16)


def test_paper_state_round_trip_and_make_state():
    rng = np.random.default_rng(17)
    s = np.concatenate(
        [
            rng.uniform(-2, 2, (50, 3)),
            np.stack([rng.uniform(-3, 3, 50), rng.uniform(-1.4, 1.4, 50), rng.uniform(-3, 3, 50)], -1),
            rng.uniform(-2, 2, (50, 6)),
        ],
        axis=-1,
    )
    x = state_from_paper_state(s)
    assert x.shape == (50, 13)
    np.testing.assert_allclose(paper_state_from_state(x), s, rtol=0, atol=1e-12)
    for xi, si in zip(x, s, strict=True):
        np.testing.assert_allclose(reference_paper_state(xi), si, rtol=0, atol=1e-12)
    m = make_state(p_N=s[:, 0:3], v_N=s[:, 6:9], euler=s[:, 3:6], w_C=x[:, 10:13])
    np.testing.assert_array_equal(m, x)
    np.testing.assert_allclose(euler_from_quat(m[:, 6:10]), s[:, 3:6], atol=1e-12)
    assert make_state().tolist() == [0.0] * 6 + [1.0, 0.0, 0.0, 0.0] + [0.0] * 3
