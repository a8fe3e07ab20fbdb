"""Pure, batched quadcopter dynamics (model.md sections 2-4 and 8). No gymnasium, no RNG, no state.

State layout ``(..., 13)``, float64:

=====  ========  =====  ======  ===============================================
index  name      unit   frame   meaning
=====  ========  =====  ======  ===============================================
0-2    p_N       m      N       position of the centre of mass
3-5    v_N       m/s    N       velocity (inertial, paper eq. 8)
6-9    q_NC      -      C -> N  unit quaternion ``[w, x, y, z]``
10-12  w_C       rad/s  C       angular velocity of C in N, body components
=====  ========  =====  ======  ===============================================

Motor speeds ``omega`` are ``(..., 4)`` in rad/s, order (front, left, back, right), clipped to
``[omega_min, omega_max]`` (the motors cannot go beyond) and held constant over a call.

The compiled scalar functions (``*_s``) are the one implementation of the physics: the batched functions
here and the environments' step kernels call them.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from quadcopter_env.layout import (
    P_ARM,
    P_G,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_K,
    P_KT,
    P_LAYOUT_X,
    P_MASS,
    P_TAU_DOWN,
    P_TAU_UP,
    P_WMAX,
    P_WMIN,
    STATE,
    STATE_SIZE,
)
from quadcopter_env.physics._batch import apply_rows
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.physics.rotations import (
    body_rates_from_euler_rates,
    euler_from_quat,
    euler_rates_from_body_rates,
    quat_from_euler,
)

P_N, V_N, Q_NC, W_C = STATE["p_N"], STATE["v_N"], STATE["q_NC"], STATE["w_C"]


@njit(cache=True, inline="always")
def wrench_plain_s(omega: Any, p: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """:func:`wrench_s` of an axisymmetric vehicle (``I_x = I_y``) without disturbance: the paper's case.

    Returns ``(T/m, M_x/I_t, M_y/I_t, M_z/I_z, (I_z - I_t)/I_t, g)``; speeds are clipped to the motor limits.
    """
    lo, hi = p[P_WMIN], p[P_WMAX]
    f = min(hi, max(lo, omega[0])) ** 2
    l = min(hi, max(lo, omega[1])) ** 2  # noqa: E741 (the paper's name for the left motor)
    b = min(hi, max(lo, omega[2])) ** 2
    r = min(hi, max(lo, omega[3])) ** 2
    m, L, k, kt = p[P_MASS], p[P_ARM], p[P_K], p[P_KT]
    if p[P_IXX] == 0.0:
        i_t, i_z = 0.5 * m * L * L, m * L * L
    else:
        i_t, i_z = p[P_IXX], p[P_IZZ]
    thrust = k * (f + l + b + r)
    if p[P_LAYOUT_X] == 0.0:
        m_x = k * L * (l - r)  # more left thrust rolls +a
        m_y = k * L * (b - f)  # more back thrust pitches +b (nose down)
        m_z = kt * (f + b - l - r)  # drag reaction opposes each rotor's spin
    else:  # the 'x' mixer of wrench_s, on M1..M4 = f, l, b, r
        d = k * L * _SQRT_HALF
        m_x = d * (b + r - f - l)
        m_y = d * (l + b - f - r)
        m_z = kt * (l + r - f - b)
    return thrust / m, m_x / i_t, m_y / i_t, m_z / i_z, (i_z - i_t) / i_t, p[P_G]


@njit(cache=True, inline="always")
def derivative_plain_t(s: tuple, wr: tuple) -> tuple:
    """:func:`derivative_t` for the wrench of :func:`wrench_plain_s` (axisymmetric, undisturbed)."""
    t_m, al_x, al_y, al_z, gyro, g = wr
    w, qx, qy, qz = s[6], s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    return (
        s[3],
        s[4],
        s[5],
        t_m * 2.0 * (qx * qz + w * qy),
        t_m * 2.0 * (qy * qz - w * qx),
        t_m * (1.0 - 2.0 * (qx * qx + qy * qy)) - g,
        -0.5 * (qx * wx + qy * wy + qz * wz),
        0.5 * (w * wx + qy * wz - qz * wy),
        0.5 * (w * wy + qz * wx - qx * wz),
        0.5 * (w * wz + qx * wy - qy * wx),
        al_x - gyro * wy * wz,
        al_y + gyro * wx * wz,
        al_z,
    )


#: Columns of a disturbance row: force (N, frame N), then torque (N m, frame C).
DISTURBANCE_SIZE = 6
_SQRT_HALF = math.sqrt(0.5)


@njit(cache=True, inline="always")
def wrench_s(omega: Any, p: np.ndarray, dist: np.ndarray) -> tuple:
    """Accelerations of the motor speeds ``omega`` (rad/s, an array or a 4-tuple) and one packed parameter
    row ``p``, with the disturbance row ``dist`` (:data:`DISTURBANCE_SIZE` values; zeros for none).

    Returns ``(T/m, alpha_x, alpha_y, alpha_z, gyro_x, gyro_y, gyro_z, g, a_x, a_y, a_z)``: thrust per mass,
    the angular accelerations of the moments ``M / I`` per body axis, Euler's gyroscopic coefficients
    ``((I_z - I_y)/I_x, (I_z - I_x)/I_y, (I_y - I_x)/I_z)``, gravity, and the disturbance force per mass
    (frame N). Speeds are clipped to the motor limits first. The inertia columns are 0 for the paper's point
    mass, derived here from m and L.
    """
    lo, hi = p[P_WMIN], p[P_WMAX]
    u0 = min(hi, max(lo, omega[0])) ** 2
    u1 = min(hi, max(lo, omega[1])) ** 2
    u2 = min(hi, max(lo, omega[2])) ** 2
    u3 = min(hi, max(lo, omega[3])) ** 2
    m, L, k, kt = p[P_MASS], p[P_ARM], p[P_K], p[P_KT]
    if p[P_IXX] == 0.0:
        i_x = i_y = 0.5 * m * L * L
        i_z = m * L * L
    else:
        i_x, i_y, i_z = p[P_IXX], p[P_IYY], p[P_IZZ]
    thrust = k * (u0 + u1 + u2 + u3)
    if p[P_LAYOUT_X] == 0.0:
        # '+': u0..u3 = front, left, back, right; front and back spin clockwise seen from above.
        m_x = k * L * (u1 - u3)  # more left thrust rolls +a
        m_y = k * L * (u2 - u0)  # more back thrust pitches +b (nose down)
        m_z = kt * (u0 + u2 - u1 - u3)  # drag reaction opposes each rotor's spin
    else:
        # 'x': M1 front-right, M2 back-right, M3 back-left, M4 front-left, each L/sqrt(2) off both axes;
        # M1 and M3 spin counter-clockwise seen from above, M2 and M4 clockwise (Bitcraze firmware).
        d = k * L * _SQRT_HALF
        m_x = d * (u2 + u3 - u0 - u1)  # the left pair (M3, M4) rolls +a
        m_y = d * (u1 + u2 - u0 - u3)  # the back pair (M2, M3) pitches +b
        m_z = kt * (u1 + u3 - u0 - u2)
    return (
        thrust / m,
        (m_x + dist[3]) / i_x,
        (m_y + dist[4]) / i_y,
        (m_z + dist[5]) / i_z,
        (i_z - i_y) / i_x,
        (i_z - i_x) / i_y,
        (i_y - i_x) / i_z,
        p[P_G],
        dist[0] / m,
        dist[1] / m,
        dist[2] / m,
    )


@njit(cache=True, inline="always")
def derivative_t(s: tuple, wr: tuple) -> tuple:
    """Time derivative of one 13-value state ``s`` (a tuple) under the wrench ``wr`` of :func:`wrench_s`.

    The one formula of the equations of motion. Tuples keep the RK4 stages in registers, which made the
    step about twice as fast as stages in work arrays.
    """
    t_m, al_x, al_y, al_z, g_x, g_y, g_z, g, a_x, a_y, a_z = wr
    w, qx, qy, qz = s[6], s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    return (
        s[3],
        s[4],
        s[5],
        # m r'' = T c_z - m g n_z + F, with c_z = R(q) e_z.
        t_m * 2.0 * (qx * qz + w * qy) + a_x,
        t_m * 2.0 * (qy * qz - w * qx) + a_y,
        t_m * (1.0 - 2.0 * (qx * qx + qy * qy)) - g + a_z,
        # q' = q (x) (0, w_C) / 2.
        -0.5 * (qx * wx + qy * wy + qz * wz),
        0.5 * (w * wx + qy * wz - qz * wy),
        0.5 * (w * wy + qz * wx - qx * wz),
        0.5 * (w * wz + qx * wy - qy * wx),
        # Euler's equations for a diagonal inertia: I w' = M - w x (I w).
        al_x - g_x * wy * wz,
        al_y + g_y * wx * wz,
        al_z - g_z * wx * wy,
    )


@njit(cache=True, inline="always")
def _load(x: np.ndarray) -> tuple:
    return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11], x[12])


@njit(cache=True, inline="always")
def _axpy(s: tuple, c: float, k: tuple) -> tuple:
    """``s + c k`` for 13-tuples."""
    return (
        s[0] + c * k[0], s[1] + c * k[1], s[2] + c * k[2], s[3] + c * k[3], s[4] + c * k[4],
        s[5] + c * k[5], s[6] + c * k[6], s[7] + c * k[7], s[8] + c * k[8], s[9] + c * k[9],
        s[10] + c * k[10], s[11] + c * k[11], s[12] + c * k[12],
    )  # fmt: skip


@njit(cache=True, inline="always")
def derivative_s(x: np.ndarray, wr: tuple, out: np.ndarray) -> None:
    """Time derivative of one 13-value state array under the wrench ``wr``, written into ``out``."""
    d = derivative_t(_load(x), wr)
    for j in range(STATE_SIZE):
        out[j] = d[j]


@njit(cache=True, inline="always")
def _rk4_with_s(x: np.ndarray, wr: tuple, h: float, substeps: int, derivative: Any) -> None:
    """``substeps`` classical RK4 steps of ``h`` s of the time derivative ``derivative(s, wr)`` (a compiled
    function, so each caller compiles its own copy), renormalising ``q``."""
    for _ in range(substeps):
        s = _load(x)
        k1 = derivative(s, wr)
        k2 = derivative(_axpy(s, 0.5 * h, k1), wr)
        k3 = derivative(_axpy(s, 0.5 * h, k2), wr)
        k4 = derivative(_axpy(s, h, k3), wr)
        _rk4_stage_update(x, s, h, k1, k2, k3, k4)


@njit(cache=True, _nrt=False)
def rk4_s(x: np.ndarray, wr: tuple, h: float, substeps: int) -> None:
    """Advance one state array in place by ``substeps`` classical RK4 steps of ``h`` s under the wrench ``wr``
    of :func:`wrench_s`, renormalising ``q``."""
    _rk4_with_s(x, wr, h, substeps, derivative_t)


@njit(cache=True, _nrt=False)
def rk4_plain_s(x: np.ndarray, wr: tuple, h: float, substeps: int) -> None:
    """:func:`rk4_s` under the wrench of :func:`wrench_plain_s`."""
    _rk4_with_s(x, wr, h, substeps, derivative_plain_t)


@njit(cache=True, _nrt=False)
def advance_s(x: np.ndarray, omega: np.ndarray, p: np.ndarray, dist: np.ndarray, disturbed: bool, h: float, n: int):
    """Advance one state by ``n`` RK4 steps of ``h`` s under held motor speeds ``omega``.

    An axisymmetric, undisturbed vehicle (the paper's case) takes the plain equations, which skip the terms
    that are zero for it; every other one the general equations (``disturbed``: ``dist`` is not all zero).
    """
    if not disturbed and (p[P_IXX] == 0.0 or p[P_IXX] == p[P_IYY]):
        rk4_plain_s(x, wrench_plain_s(omega, p), h, n)
    else:
        rk4_s(x, wrench_s(omega, p, dist), h, n)


@njit(cache=True, inline="always")
def _rk4_stage_update(x: np.ndarray, s: tuple, h: float, k1: tuple, k2: tuple, k3: tuple, k4: tuple) -> None:
    for j in range(STATE_SIZE):
        x[j] = s[j] + h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    norm = math.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for j in range(6, 10):
        x[j] /= norm


@njit(cache=True, inline="always")
def _lag_wrench_t(u0: float, u1: float, u2: float, u3: float, c: tuple) -> tuple:
    """:func:`wrench_s` of motor speeds ``u0..u3`` with the per-period constants ``c`` of :func:`rk4_motor_s`."""
    lo, hi, k, kt, arm, x_layout, inv_m, inv_x, inv_y, inv_z, g_x, g_y, g_z, g, tx, ty, tz, a_x, a_y, a_z = c
    u0 = min(hi, max(lo, u0)) ** 2
    u1 = min(hi, max(lo, u1)) ** 2
    u2 = min(hi, max(lo, u2)) ** 2
    u3 = min(hi, max(lo, u3)) ** 2
    if x_layout:
        m_x = arm * (u2 + u3 - u0 - u1)
        m_y = arm * (u1 + u2 - u0 - u3)
        m_z = kt * (u1 + u3 - u0 - u2)
    else:
        m_x = arm * (u1 - u3)
        m_y = arm * (u2 - u0)
        m_z = kt * (u0 + u2 - u1 - u3)
    return (
        k * (u0 + u1 + u2 + u3) * inv_m,
        (m_x + tx) * inv_x,
        (m_y + ty) * inv_y,
        (m_z + tz) * inv_z,
        g_x,
        g_y,
        g_z,
        g,
        a_x,
        a_y,
        a_z,
    )


@njit(cache=True, inline="always")
def lag_constants_t(p: np.ndarray, dist: np.ndarray) -> tuple:
    """The per-period constants of :func:`_lag_wrench_t` for the model row ``p`` and the disturbance ``dist``."""
    m, L = p[P_MASS], p[P_ARM]
    if p[P_IXX] == 0.0:
        i_x = i_y = 0.5 * m * L * L
        i_z = m * L * L
    else:
        i_x, i_y, i_z = p[P_IXX], p[P_IYY], p[P_IZZ]
    x_layout = p[P_LAYOUT_X] != 0.0
    k = p[P_K]
    return (
        p[P_WMIN], p[P_WMAX], k, p[P_KT], k * L * (_SQRT_HALF if x_layout else 1.0), x_layout,
        1.0 / m, 1.0 / i_x, 1.0 / i_y, 1.0 / i_z,
        (i_z - i_y) / i_x, (i_z - i_x) / i_y, (i_y - i_x) / i_z, p[P_G],
        dist[3], dist[4], dist[5], dist[0] / m, dist[1] / m, dist[2] / m,
    )  # fmt: skip


@njit(cache=True, inline="always")
def lag_begin_t(omega: np.ndarray, cmd: np.ndarray, p: np.ndarray, h: float, c: tuple) -> tuple:
    """The motors ``omega`` (rad/s) setting out towards ``cmd`` over RK4 steps of ``h`` s: one flat tuple of
    the commands, each motor's decay per half step, its distance to the command, then the wrench now (``c``:
    :func:`lag_constants_t`), for :func:`lag_substep_t` (flat floats: Numba's parallel analysis takes those)."""
    c0, c1, c2, c3 = cmd[0], cmd[1], cmd[2], cmd[3]
    # exp(-(h/2) / tau): the decay over half an RK4 step, rising or falling per motor.
    r_up, r_down = math.exp(-0.5 * h / p[P_TAU_UP]), math.exp(-0.5 * h / p[P_TAU_DOWN])
    r0 = r_up if c0 > omega[0] else r_down
    r1 = r_up if c1 > omega[1] else r_down
    r2 = r_up if c2 > omega[2] else r_down
    r3 = r_up if c3 > omega[3] else r_down
    e0, e1, e2, e3 = omega[0] - c0, omega[1] - c1, omega[2] - c2, omega[3] - c3
    start = _lag_wrench_t(c0 + e0, c1 + e1, c2 + e2, c3 + e3, c)
    return (c0, c1, c2, c3, r0, r1, r2, r3, e0, e1, e2, e3) + start  # noqa: RUF005 (Numba)


@njit(cache=True, inline="always")
def lag_substep_t(x: np.ndarray, c: tuple, lag: tuple, h: float) -> tuple:
    """One RK4 step of ``h`` s of the state ``x`` (in place) with the motors of ``lag`` (:func:`lag_begin_t`)
    on their way; returns ``lag`` at the step's end."""
    c0, c1, c2, c3, r0, r1, r2, r3 = lag[0], lag[1], lag[2], lag[3], lag[4], lag[5], lag[6], lag[7]
    e0, e1, e2, e3 = lag[8] * r0, lag[9] * r1, lag[10] * r2, lag[11] * r3
    wr_half = _lag_wrench_t(c0 + e0, c1 + e1, c2 + e2, c3 + e3, c)
    e0, e1, e2, e3 = e0 * r0, e1 * r1, e2 * r2, e3 * r3
    wr_end = _lag_wrench_t(c0 + e0, c1 + e1, c2 + e2, c3 + e3, c)
    s = _load(x)
    k1 = derivative_t(s, lag[12:])
    k2 = derivative_t(_axpy(s, 0.5 * h, k1), wr_half)
    k3 = derivative_t(_axpy(s, 0.5 * h, k2), wr_half)
    k4 = derivative_t(_axpy(s, h, k3), wr_end)
    _rk4_stage_update(x, s, h, k1, k2, k3, k4)
    return (c0, c1, c2, c3, r0, r1, r2, r3, e0, e1, e2, e3) + wr_end  # noqa: RUF005 (Numba)


@njit(cache=True, inline="always")
def lag_speeds_t(lag: tuple) -> tuple[float, float, float, float]:
    """The motor speeds (rad/s) of ``lag`` (:func:`lag_begin_t`) now."""
    return lag[0] + lag[8], lag[1] + lag[9], lag[2] + lag[10], lag[3] + lag[11]


@njit(cache=True, _nrt=False)
def rk4_motor_s(
    x: np.ndarray, omega: np.ndarray, cmd: np.ndarray, p: np.ndarray, dist: np.ndarray, h: float, substeps: int
) -> None:
    """Advance one state and its motor speeds ``omega`` (rad/s, in place) by ``substeps`` RK4 steps of ``h``
    s, the motors following the commands ``cmd`` with first-order lag (model.md section 11.3).

    Under a held command each motor's speed has the closed form ``cmd + (omega_0 - cmd) exp(-t / tau)``, and
    it never crosses ``cmd``, so its time constant (``tau_up`` or ``tau_down``) is fixed over the period.
    The motor speeds are therefore evaluated exactly at the RK4 stage times, and the body is RK4 of the
    augmented ODE with that time-varying wrench.
    """
    c = lag_constants_t(p, dist)
    lag = lag_begin_t(omega, cmd, p, h, c)
    for _ in range(substeps):
        lag = lag_substep_t(x, c, lag, h)
    omega[0], omega[1], omega[2], omega[3] = lag_speeds_t(lag)


@njit(cache=True)
def _derivative_rows(x: np.ndarray, omega: np.ndarray, p: np.ndarray, dist: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.shape[0]):
        derivative_s(x[i], wrench_s(omega[i], p[i], dist[i]), out[i])


@njit(cache=True)
def _rk4_rows(
    x: np.ndarray, omega: np.ndarray, p: np.ndarray, dist: np.ndarray, h: float, substeps: int, out: np.ndarray
) -> None:
    for i in range(x.shape[0]):
        out[i] = x[i]
        disturbed = False
        for j in range(DISTURBANCE_SIZE):
            disturbed = disturbed or dist[i, j] != 0.0
        advance_s(out[i], omega[i], p[i], dist[i], disturbed, h, substeps)


@njit(cache=True)
def _rk4_motor_rows(
    x: np.ndarray, omega: np.ndarray, cmd: np.ndarray, p: np.ndarray, h: float, substeps: int, out: np.ndarray
) -> None:
    dist = np.zeros(DISTURBANCE_SIZE)
    for i in range(x.shape[0]):
        out[i, :STATE_SIZE] = x[i]
        out[i, STATE_SIZE:] = omega[i]
        rk4_motor_s(out[i, :STATE_SIZE], out[i, STATE_SIZE:], cmd[i], p[i], dist, h, substeps)


def _param_rows(params: QuadParams) -> np.ndarray:
    """Packed parameters: ``(C,)`` for scalar fields, ``(N, C)`` for per-vehicle fields (broadcasts)."""
    packed = params.as_array()
    return packed[0] if params.num_vehicles is None else packed


def _disturbance(disturbance: Any) -> np.ndarray:
    if disturbance is None:
        return np.zeros(DISTURBANCE_SIZE)
    return np.asarray(disturbance, dtype=np.float64)


def state_derivative(
    x: np.ndarray, omega: np.ndarray, params: QuadParams, disturbance: np.ndarray | None = None
) -> np.ndarray:
    """``dx/dt`` of states ``x`` ``(..., 13)`` under motor speeds ``omega`` ``(..., 4)`` (rad/s).

    ``disturbance`` ``(..., 6)``: an external force (N, frame N) and torque (N m, frame C); None for none.
    """
    return apply_rows(_derivative_rows, STATE_SIZE, x, omega, _param_rows(params), _disturbance(disturbance))


def _check_step(dt: float, substeps: int) -> tuple[float, int]:
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be a positive integer, got {substeps!r}")
    return float(dt) / int(substeps), int(substeps)


def rk4_step(
    x: np.ndarray,
    omega: np.ndarray,
    params: QuadParams,
    dt: float,
    substeps: int = 1,
    disturbance: np.ndarray | None = None,
) -> np.ndarray:
    """Advance states ``x`` ``(..., 13)`` by ``dt`` seconds in ``substeps`` equal RK4 steps.

    Motor speeds ``omega`` ``(..., 4)`` (rad/s) are held over ``dt`` (the motor time constants are not
    used: see :func:`rk4_motor_step`); the quaternion is renormalised after every RK4 step. Leading axes of
    ``x``, ``omega``, ``disturbance`` and per-vehicle ``params`` broadcast.
    """
    h, n = _check_step(dt, substeps)
    return apply_rows(
        lambda a, b, c, d, out: _rk4_rows(a, b, c, d, h, n, out),
        STATE_SIZE,
        x,
        omega,
        _param_rows(params),
        _disturbance(disturbance),
    )


def rk4_motor_step(
    x: np.ndarray, omega: np.ndarray, cmd: np.ndarray, params: QuadParams, dt: float, substeps: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Advance states ``x`` ``(..., 13)`` and motor speeds ``omega`` ``(..., 4)`` by ``dt`` seconds, the
    motors following the held commands ``cmd`` ``(..., 4)`` (rad/s) with the first-order lag of ``params``
    (which must have motor time constants). Returns the new ``(x, omega)``.
    """
    if not params.has_motor_lag or np.any(np.asarray(params.motor_tau_up_s) <= 0):
        raise ValueError("rk4_motor_step needs params with motor_tau_up_s and motor_tau_down_s > 0")
    h, n = _check_step(dt, substeps)
    out = apply_rows(
        lambda a, b, c, d, o: _rk4_motor_rows(a, b, c, d, h, n, o),
        STATE_SIZE + 4,
        x,
        omega,
        cmd,
        _param_rows(params),
    )
    return out[..., :STATE_SIZE], out[..., STATE_SIZE:]


# ----------------------------------------------------------------------------------------------------
# The paper's 12-value Euler-angle state (model.md section 3): for observations, tests and teaching.


def paper_state_from_state(x: np.ndarray) -> np.ndarray:
    """``(..., 13)`` state -> paper state ``(x, y, z, a, b, c, x', y', z', a', b', c')`` ``(..., 12)``."""
    x = np.asarray(x, dtype=np.float64)
    euler = euler_from_quat(x[..., Q_NC])
    rates = euler_rates_from_body_rates(euler, x[..., W_C])
    return np.concatenate([x[..., P_N], euler, x[..., V_N], rates], axis=-1)


def state_from_paper_state(s: np.ndarray) -> np.ndarray:
    """Paper state ``(..., 12)`` -> ``(..., 13)`` state (quaternion from the angles, ``w_C = J q'``)."""
    s = np.asarray(s, dtype=np.float64)
    euler = s[..., 3:6]
    w_C = body_rates_from_euler_rates(euler, s[..., 9:12])
    return np.concatenate([s[..., 0:3], s[..., 6:9], quat_from_euler(euler), w_C], axis=-1)


def make_state(
    p_N: np.ndarray = (0.0, 0.0, 0.0),
    v_N: np.ndarray = (0.0, 0.0, 0.0),
    euler: np.ndarray = (0.0, 0.0, 0.0),
    w_C: np.ndarray = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Build ``(..., 13)`` states from position (m), velocity (m/s), paper Euler angles (rad), body rates."""
    parts = [np.asarray(v, dtype=np.float64) for v in (p_N, v_N, euler, w_C)]
    lead = np.broadcast_shapes(*(v.shape[:-1] for v in parts))
    p, v, e, w = (np.broadcast_to(part, (*lead, 3)) for part in parts)
    return np.concatenate([p, v, quat_from_euler(e), w], axis=-1)


def euler_state_derivative(s: np.ndarray, omega: np.ndarray, params: QuadParams) -> np.ndarray:
    """The paper's Euler-angle equations of motion (model.md section 3), written independently.

    ``s`` is the paper state ``(..., 12)``; returns its time derivative. Singular at ``cos b = 0``. The
    environments integrate the quaternion form; this one exists to cross-check it.
    """
    if params.layout != "plus" or params.inertia is not None:
        raise ValueError("euler_state_derivative is the paper's '+' point-mass model: layout 'plus', inertia None")
    s = np.asarray(s, dtype=np.float64)
    # Per-vehicle limits are (N,): add the motor axis so they broadcast over (N, 4), not (4,).
    lo, hi = np.asarray(params.omega_min)[..., None], np.asarray(params.omega_max)[..., None]
    u = np.clip(np.asarray(omega, dtype=np.float64), lo, hi) ** 2
    f, l, b2, r = u[..., 0], u[..., 1], u[..., 2], u[..., 3]  # noqa: E741
    m, L, g, k, kt = params.mass, params.arm_length, params.g, params.k_force, params.k_torque
    a, b, c = s[..., 3], s[..., 4], s[..., 5]
    da, db, dc = s[..., 9], s[..., 10], s[..., 11]
    sa, ca, sb, cb, sc, cc = np.sin(a), np.cos(a), np.sin(b), np.cos(b), np.sin(c), np.cos(c)
    thrust_per_mass = k * (f + l + b2 + r) / m
    accel = np.stack([thrust_per_mass * sb, -thrust_per_mass * sa * cb, thrust_per_mass * ca * cb - g], axis=-1)
    # w = J q'
    wx, wy, wz = cb * cc * da + sc * db, -cb * sc * da + cc * db, sb * da + dc
    dwx = 2 * k * (l - r) / (m * L) - wy * wz
    dwy = 2 * k * (b2 - f) / (m * L) + wx * wz
    dwz = kt * (f + b2 - l - r) / (m * L**2)
    # q'' = J^-1 (w' - J' q')
    jdot = np.stack(
        [
            -da * db * sb * cc - da * dc * cb * sc + db * dc * cc,
            da * db * sb * sc - da * dc * cb * cc - db * dc * sc,
            da * db * cb,
        ],
        axis=-1,
    )
    rhs = np.stack([dwx, dwy, dwz], axis=-1) - jdot
    tb = np.tan(b)
    qdd = np.stack(
        [
            (cc * rhs[..., 0] - sc * rhs[..., 1]) / cb,
            sc * rhs[..., 0] + cc * rhs[..., 1],
            -cc * tb * rhs[..., 0] + sc * tb * rhs[..., 1] + rhs[..., 2],
        ],
        axis=-1,
    )
    return np.concatenate([s[..., 6:9], s[..., 9:12], accel, qdd], axis=-1)
