"""Constant controllers (model.md section 5) and the hover LQR."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
import scipy.linalg

from quadcopter_env.control import lqr as ctl
from quadcopter_env.physics.dynamics import (
    make_state,
    paper_state_from_state,
    rk4_step,
    state_derivative,
    state_from_paper_state,
)
from quadcopter_env.physics.params import PRESETS, QuadParams
from quadcopter_env.physics.rotations import tilt_angle
from quadcopter_env.tasks import hover as tasks

PRESET_NAMES = ("seed", "crazyflie")
DT, SUBSTEPS = 0.01, 2


def observe(x: np.ndarray) -> np.ndarray:
    """The env's float32 observation of states ``(..., 13)`` for the target at the origin."""
    return tasks.observe(x, np.zeros(3)).astype(np.float32)


def simulate(
    controller: ctl.Controller, params: QuadParams, x0: np.ndarray, seconds: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed loop through the env's interface (float32 obs -> action -> motor speeds).

    Returns the states after each step ``(n, ..., 13)``, motor speeds ``(n, ..., 4)`` and the
    final state.
    """
    x, states, speeds = x0, [], []
    for _ in range(round(seconds / DT)):
        omega = ctl.motor_speeds_from_action(controller(observe(x)), params)
        x = rk4_step(x, omega, params, DT, SUBSTEPS)
        states.append(x)
        speeds.append(omega)
    return np.array(states), np.array(speeds), x


# -------------------------------------------------------------------------------------------------
# Constant controllers.

EXPECTED_MULTIPLES = {
    "zero": (0, 0, 0, 0),
    "low": (0.5, 0.5, 0.5, 0.5),
    "balanced": (1, 1, 1, 1),
    "high": (2, 2, 2, 2),
    "roll": (0, 0.25, 0, 0.75),
    "pitch": (0.75, 0, 0.25, 0),
    "yaw": (0.375, 0.125, 0.375, 0.125),
}


def test_constant_controller_table_is_the_papers() -> None:
    assert dict(ctl.CONSTANT_CONTROLLERS) == EXPECTED_MULTIPLES
    with pytest.raises(TypeError):
        ctl.CONSTANT_CONTROLLERS["zero"] = (1, 1, 1, 1)  # type: ignore[index]


def test_constant_motor_speeds_seed_values() -> None:
    p = PRESETS["seed"]  # omega_hover = 0.5 rad/s
    assert ctl.constant_motor_speeds("roll", p).tolist() == [0.0, 0.125, 0.0, 0.375]
    assert ctl.constant_motor_speeds("yaw", p).tolist() == [0.1875, 0.0625, 0.1875, 0.0625]
    assert ctl.constant_motor_speeds("high", p).tolist() == [1.0] * 4


@pytest.mark.parametrize("preset", PRESET_NAMES)
@pytest.mark.parametrize("name", list(EXPECTED_MULTIPLES))
def test_constant_speeds_and_actions(preset: str, name: str) -> None:
    p = PRESETS[preset]
    speeds = ctl.constant_motor_speeds(name, p)
    np.testing.assert_allclose(speeds, np.array(EXPECTED_MULTIPLES[name]) * p.omega_hover, rtol=1e-15)
    action = ctl.constant_action(name, p)
    assert action.dtype == np.float32 and action.shape == (4,)
    assert np.all(np.abs(action) <= 1.0)
    # The env's mapping takes the action back to the speeds, clipped to the motor limits.
    back = ctl.motor_speeds_from_action(action, p)
    np.testing.assert_allclose(back, np.minimum(speeds, p.omega_max), rtol=1e-6, atol=1e-6 * p.omega_max)


def test_constant_actions_at_the_limits() -> None:
    seed, cf = PRESETS["seed"], PRESETS["crazyflie"]
    assert ctl.constant_action("balanced", seed).tolist() == [0.0] * 4
    assert ctl.constant_action("zero", cf).tolist() == [-1.0] * 4
    assert ctl.constant_action("high", seed).tolist() == [1.0] * 4  # exactly omega_max
    assert ctl.constant_motor_speeds("high", cf)[0] > cf.omega_max  # beyond: clips to 1
    assert ctl.constant_action("high", cf).tolist() == [1.0] * 4
    np.testing.assert_allclose(ctl.constant_action("balanced", cf), 1.0 / 3.0, rtol=1e-7)


# z''/g and w_C' at rest at t = 0+ (model.md section 5).
SIGN_TABLE = {
    "zero": (-1.0, (0, 0, 0), (0, 0, 0)),
    "low": (-0.75, (0, 0, 0), (0, 0, 0)),
    "balanced": (0.0, (0, 0, 0), (0, 0, 0)),
    "roll": (-0.84375, (-0.25, 0, -0.15625), (-61.8, 0, -24.4)),
    "pitch": (-0.84375, (0, -0.25, 0.15625), (0, -61.8, 24.4)),
    "yaw": (-0.921875, (0, 0, 0.0625), (0, 0, 9.77)),
}


@pytest.mark.parametrize("name", list(SIGN_TABLE))
def test_constant_controllers_reproduce_the_sign_table(name: str) -> None:
    z_acc_g, w_dot_seed, w_dot_cf = SIGN_TABLE[name]
    for preset, w_dot, rtol in (("seed", w_dot_seed, 1e-14), ("crazyflie", w_dot_cf, 2e-3)):
        p = PRESETS[preset]
        xdot = state_derivative(make_state(), ctl.constant_motor_speeds(name, p), p)
        assert xdot[5] / p.g == pytest.approx(z_acc_g, rel=1e-14, abs=1e-14)
        np.testing.assert_allclose(xdot[10:13], w_dot, rtol=rtol, atol=1e-14)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_high_climbs_at_3g_or_clips_to_1_25g(preset: str) -> None:
    p = PRESETS[preset]
    xdot = state_derivative(make_state(), ctl.constant_motor_speeds("high", p), p)
    assert xdot[5] / p.g == pytest.approx({"seed": 3.0, "crazyflie": 1.25}[preset], rel=1e-12)


def test_unknown_constant_controller_lists_the_known_ones() -> None:
    known = "zero, low, balanced, high, roll, pitch, yaw"
    for func in (ctl.constant_motor_speeds, ctl.constant_action, ctl.ConstantController):
        with pytest.raises(ValueError, match=f"unknown constant controller 'hover'; known: {known}"):
            func("hover", PRESETS["seed"])


def test_constant_controller_is_a_controller_over_any_batch() -> None:
    p = PRESETS["crazyflie"]
    c = ctl.ConstantController("roll", p)
    assert isinstance(c, ctl.Controller)
    actions = c(np.zeros((3, 2, 12), np.float32))
    assert actions.shape == (3, 2, 4) and actions.dtype == np.float32
    np.testing.assert_array_equal(actions[2, 1], ctl.constant_action("roll", p))
    np.testing.assert_allclose(c.motor_speeds(np.zeros(12)), ctl.constant_motor_speeds("roll", p), rtol=1e-6)


def test_constant_speeds_for_per_vehicle_params() -> None:
    base = PRESETS["seed"]
    p = dataclasses.replace(base, mass=np.array([1.0, 4.0]), omega_max=np.array([1.0, 2.0]))
    np.testing.assert_allclose(ctl.constant_motor_speeds("low", p), [[0.25] * 4, [0.5] * 4])
    np.testing.assert_allclose(ctl.constant_action("balanced", p), [[0.0] * 4, [0.0] * 4])


def test_action_mapping_is_affine_and_clipped() -> None:
    p = dataclasses.replace(PRESETS["seed"], omega_min=0.2, omega_max=1.0)
    a = np.array([-1.0, 0.0, 1.0, 3.0])
    np.testing.assert_allclose(ctl.motor_speeds_from_action(a, p), [0.2, 0.6, 1.0, 1.0])
    np.testing.assert_allclose(ctl.action_from_motor_speeds([0.0, 0.6, 0.8, 2.0], p), [-1, 0, 0.5, 1], atol=1e-7)


# -------------------------------------------------------------------------------------------------
# LQR: the model.


def _stencil(f, h: float) -> np.ndarray:
    """Five-point central difference of ``f`` at 0 (error O(h^4))."""
    return (-f(2 * h) + 8 * f(h) - 8 * f(-h) + f(-2 * h)) / (12 * h)


def paper_state_rate(s: np.ndarray, omega_sq: np.ndarray, params: QuadParams) -> np.ndarray:
    """d/dt of the paper state: the quaternion model's derivative pushed through paper_state."""
    x = state_from_paper_state(s)
    x_dot = state_derivative(x, np.sqrt(omega_sq), params)

    def along(t: float) -> np.ndarray:
        y = x + t * x_dot
        y[6:10] /= np.linalg.norm(y[6:10])
        return paper_state_from_state(y)

    return _stencil(along, 1e-3)


@pytest.mark.parametrize("preset", PRESET_NAMES)
def test_linearisation_matches_finite_differences_of_the_dynamics(preset: str) -> None:
    p = PRESETS[preset]
    A, B = ctl.hover_linearization(p)
    hover_sq = p.omega_hover**2
    s0, u0 = np.zeros(12), np.full(4, hover_sq)
    np.testing.assert_allclose(paper_state_rate(s0, u0, p), 0.0, atol=1e-15)  # an equilibrium
    eye12, eye4 = np.eye(12), np.eye(4)
    A_fd = np.stack(
        [_stencil(lambda t, j=j: paper_state_rate(s0 + t * eye12[j], u0, p), 1e-3) for j in range(12)],
        axis=-1,
    )
    # Inputs normalised by omega_hover^2 so both presets have O(1..100) entries.
    Bn_fd = np.stack(
        [_stencil(lambda t, j=j: paper_state_rate(s0, u0 + t * hover_sq * eye4[j], p), 1e-3) for j in range(4)],
        axis=-1,
    )
    np.testing.assert_allclose(A_fd, A, rtol=0, atol=1e-10 * np.abs(A).max())
    np.testing.assert_allclose(Bn_fd, B * hover_sq, rtol=0, atol=1e-10 * np.abs(B * hover_sq).max())
    assert np.count_nonzero(A) == 8 and np.count_nonzero(B) == 12


def test_linearisation_entries_for_the_seed_preset() -> None:
    A, B = ctl.hover_linearization(PRESETS["seed"])  # m = L = g = k = k_tau = 1
    assert A[6, 4] == 1.0 and A[7, 3] == -1.0
    assert B[8].tolist() == [1, 1, 1, 1]
    assert B[9].tolist() == [0, 2, 0, -2] and B[10].tolist() == [-2, 0, 2, 0]
    assert B[11].tolist() == [1, -1, 1, -1]


# -------------------------------------------------------------------------------------------------
# LQR: the gain.


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation of ``x' = A x + B u``."""
    n, m = B.shape
    block = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return block[:n, :n], block[:n, n:]


def _cost_matrix(c: ctl.LQRController, K_n: np.ndarray) -> np.ndarray:
    """``P_K`` with cost ``x0' P_K x0`` of the linear loop under gain ``K_n`` (normalised input)."""
    if c.dt is None:
        closed = c.A - c.B @ K_n
        return scipy.linalg.solve_continuous_lyapunov(closed.T, -(c.Q + K_n.T @ c.R @ K_n))
    Ad, Bd = _zoh(c.A, c.B, c.dt)
    closed = Ad - Bd @ K_n
    return scipy.linalg.solve_discrete_lyapunov(closed.T, c.Q + K_n.T @ c.R @ K_n)


@pytest.mark.parametrize("preset", PRESET_NAMES)
@pytest.mark.parametrize("dt", [0.01, None])
def test_lqr_gain_is_optimal_and_stabilising(preset: str, dt: float | None) -> None:
    p = PRESETS[preset]
    c = ctl.LQRController(p, dt=dt)
    assert c.K.shape == (4, 12)
    if dt is None:
        assert np.max(c.closed_loop_eigenvalues.real) < 0.0
    else:
        assert np.max(np.abs(c.closed_loop_eigenvalues)) < 1.0
    # Optimality: every perturbed gain costs more, from every start (P_K' - P_K is PSD).
    K_n = c.K / c.omega_hover_sq
    P = _cost_matrix(c, K_n)
    rng = np.random.default_rng(1)
    for _ in range(5):
        dK = 1e-3 * np.abs(K_n).max() * rng.normal(size=K_n.shape)
        extra = _cost_matrix(c, K_n + dK) - P
        assert np.linalg.eigvalsh((extra + extra.T) / 2).min() > -1e-9 * np.abs(P).max()
        assert np.trace(extra) > 0
    # Default weights are Bryson's rule in natural units.
    np.testing.assert_allclose(np.diag(c.Q), ctl.default_q_weights(p))
    np.testing.assert_allclose(np.diag(c.R), 1.0)


def test_lqr_discrete_eigenvalues_of_the_crazyflie() -> None:
    c = ctl.LQRController(PRESETS["crazyflie"])
    # Slowest mode |z| < 0.98 per 10 ms step: time constant below 0.5 s.
    assert np.abs(c.closed_loop_eigenvalues).max() < 0.98
    # The discrete design at 100 Hz is close to the continuous one.
    cont = ctl.LQRController(PRESETS["crazyflie"], dt=None)
    np.testing.assert_allclose(c.K, cont.K, rtol=0.2, atol=0.2 * np.abs(cont.K).max())


def test_lqr_gain_is_computed_from_params() -> None:
    cf = PRESETS["crazyflie"]
    base = ctl.LQRController(cf)
    heavy = ctl.LQRController(dataclasses.replace(cf, mass=2 * cf.mass))
    assert not np.allclose(base.K, heavy.K)
    # Dynamic similarity: a vehicle scaled in length and time by factors keeps the same loop in
    # natural units. Seed-like with crazyflie's k_tau/(k L) and thrust-to-weight is the same.
    similar = dataclasses.replace(
        PRESETS["seed"],
        k_torque=cf.k_torque / (cf.k_force * cf.arm_length),
        omega_max=1.5 * PRESETS["seed"].omega_hover,
    )
    cont_cf = ctl.LQRController(cf, dt=None)
    cont_sim = ctl.LQRController(similar, dt=None)
    time_unit = np.sqrt(cf.arm_length / cf.g) / np.sqrt(similar.arm_length / similar.g)
    np.testing.assert_allclose(
        np.sort_complex(cont_cf.closed_loop_eigenvalues * time_unit),
        np.sort_complex(cont_sim.closed_loop_eigenvalues),
        rtol=1e-8,
    )


def test_lqr_feedback_signs_follow_the_physics() -> None:
    p = PRESETS["crazyflie"]
    c = ctl.LQRController(p)
    np.testing.assert_allclose(c.motor_speeds(np.zeros(12)), p.omega_hover, rtol=1e-15)
    f, l, b, r = range(4)  # noqa: E741

    def speeds(index: int, value: float) -> np.ndarray:
        obs = np.zeros(12)
        obs[index] = value
        return c.motor_speeds(obs)

    w = speeds(6, 0.05)  # ahead of the target in x: pitch nose up (b < 0), front > back
    assert w[f] > w[b] and w[l] == pytest.approx(w[r])
    w = speeds(7, 0.05)  # left of the target: roll a > 0 to accelerate -y, left > right
    assert w[l] > w[r] and w[f] == pytest.approx(w[b])
    w = speeds(8, 0.05)  # above the target: all motors below hover
    assert np.all(w < p.omega_hover) and np.ptp(w) < 1e-9 * p.omega_hover
    w = speeds(2, 0.1)  # yawed left: yaw back with more left/right (CCW rotors) drag torque
    assert w[l] > w[f] and w[r] > w[b]


def test_lqr_is_batched_and_clipped() -> None:
    p = PRESETS["crazyflie"]
    c = ctl.LQRController(p)
    rng = np.random.default_rng(0)
    obs = rng.normal(scale=0.2, size=(3, 5, 12)).astype(np.float32)
    speeds, actions = c.motor_speeds(obs), c(obs)
    assert speeds.shape == actions.shape == (3, 5, 4)
    assert actions.dtype == np.float32
    np.testing.assert_array_equal(actions, c.action(obs))
    np.testing.assert_allclose(speeds[2, 4], c.motor_speeds(obs[2, 4]), rtol=1e-15)
    assert np.all((speeds >= p.omega_min) & (speeds <= p.omega_max))
    big = np.zeros(12)
    big[8] = -100.0  # far below: full throttle
    assert c(big).tolist() == [1.0] * 4
    assert c(-big).tolist() == [-1.0] * 4
    # Yaw error is wrapped: 2 pi - 0.1 rad is -0.1 rad.
    yaw = np.zeros((2, 12))
    yaw[:, 2] = [-0.1, 2 * np.pi - 0.1]
    np.testing.assert_allclose(*c.motor_speeds(yaw), rtol=1e-12)


def test_lqr_argument_errors() -> None:
    p = PRESETS["seed"]
    with pytest.raises(ValueError, match=r"q_weights must be a finite \(12,\) diagonal"):
        ctl.LQRController(p, q_weights=np.ones(11))
    with pytest.raises(ValueError, match="r_weights"):
        ctl.LQRController(p, r_weights=np.array([[1.0, 2.0], [3.0, 4.0]]))
    with pytest.raises(ValueError, match="dt must be"):
        ctl.LQRController(p, dt=0.0)
    with pytest.raises(ValueError, match="scalar QuadParams"):
        ctl.LQRController(dataclasses.replace(p, mass=np.array([1.0, 2.0])))
    with pytest.raises(ValueError, match="g > 0"):
        ctl.LQRController(dataclasses.replace(p, g=0.0, omega_max=1.0))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 12\)"):
        ctl.LQRController(p).motor_speeds(np.zeros(13))


def test_custom_weights_change_the_gain() -> None:
    p = PRESETS["crazyflie"]
    base = ctl.LQRController(p)
    stiff = ctl.LQRController(p, q_weights=100 * ctl.default_q_weights(p))
    assert np.abs(stiff.K[:, 6:9]).max() > 3 * np.abs(base.K[:, 6:9]).max()
    full = ctl.LQRController(p, q_weights=np.diag(ctl.default_q_weights(p)), r_weights=np.eye(4))
    np.testing.assert_allclose(full.K, base.K)


# -------------------------------------------------------------------------------------------------
# LQR: closed loop on the nonlinear model.

START = {
    "p_N": (0.5, -0.5, 0.5),
    "v_N": (0.3, -0.2, 0.2),
    "euler": (0.3, -0.3, 0.4),
    "w_C": (1.0, -0.5, 0.5),
}


def start_corners() -> np.ndarray:
    """The spec start and every sign corner of position (0.5 m) and attitude (0.3, 0.3, 0.4)."""
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))
    corners = make_state(
        p_N=0.5 * signs[:, :3],
        v_N=np.array(START["v_N"]),
        euler=signs[:, 3:] * [0.3, 0.3, 0.4],
        w_C=np.array(START["w_C"]),
    )
    return np.concatenate([make_state(**START)[None], corners])


def test_lqr_brings_the_crazyflie_to_the_target_from_perturbed_starts() -> None:
    p = PRESETS["crazyflie"]
    x0 = start_corners()  # 65 vehicles in one batch
    states, speeds, x = simulate(ctl.LQRController(p), p, x0, seconds=4.0)
    error_m = np.linalg.norm(states[..., 0:3], axis=-1)
    t = DT * np.arange(1, len(states) + 1)
    assert error_m[t >= 2.0].max() < 0.01  # within 1 cm after 2 s, for every start
    s = paper_state_from_state(x)
    assert np.abs(s[:, 0:3]).max() < 1e-5  # m
    assert np.abs(s).max() < 1e-4  # attitude (yaw 0), velocity and rates still decaying
    assert np.degrees(tilt_angle(states[..., 6:10]).max()) < 50.0
    assert np.all(states[..., 2] > -1.0)  # never more than 0.5 m below the start corners
    assert speeds.min() >= p.omega_min and speeds.max() <= p.omega_max


def test_lqr_keeps_the_seed_vehicle_bounded() -> None:
    p = PRESETS["seed"]
    states, _, x = simulate(ctl.LQRController(p), p, make_state(**START), seconds=40.0)
    error_m = np.linalg.norm(states[..., 0:3], axis=-1)
    # The seed vehicle is slow (time unit sqrt(L/g) = 1 s) and this start spins it at 1 natural
    # unit, so the loop saturates and wanders a few metres before it settles.
    assert error_m.max() < 10.0
    assert np.degrees(tilt_angle(states[..., 6:10]).max()) < 80.0
    assert error_m[-1] < 0.01
    assert np.abs(paper_state_from_state(x)[3:6]).max() < 0.01


def test_continuous_design_also_flies_the_crazyflie() -> None:
    p = PRESETS["crazyflie"]
    _, _, x = simulate(ctl.LQRController(p, dt=None), p, make_state(**START), seconds=4.0)
    assert np.abs(paper_state_from_state(x)).max() < 1e-4


# -------------------------------------------------------------------------------------------------
# One path for every controller.


class _FakePolicy:
    """Stands in for an SB3 model: ``predict`` returns (action, state)."""

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        assert obs.dtype == np.float32 and deterministic
        return np.full((*obs.shape[:-1], 4), 2.0), None


def test_every_controller_runs_through_one_path() -> None:
    p = PRESETS["crazyflie"]
    obs = observe(np.broadcast_to(make_state(**START), (3, 13)))
    runners = [
        ctl.LQRController(p),
        ctl.ConstantController("balanced", p),
        ctl.PolicyController(_FakePolicy()),
    ]
    for controller in runners:
        assert isinstance(controller, ctl.Controller)
        action = controller(obs)
        assert action.shape == (3, 4) and action.dtype == np.float32
        assert np.all(np.abs(action) <= 1.0)
    assert runners[2](obs).tolist() == [[1.0] * 4] * 3  # clipped
    with pytest.raises(ValueError, match="predict"):
        ctl.PolicyController(object())
