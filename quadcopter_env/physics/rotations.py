"""Attitude conventions and conversions (model.md section 1).

Frames: **N** is inertial with z up; **C** is the body: ``c_x`` points to the front motor, ``c_y`` to the
left motor, ``c_z = c_x x c_y`` is the thrust axis. Seen from above::

                 front (0)  c_x
                    ^  CW
                    |
    left (1)  <-----+-----  right (3)
      CCW   c_y     |        CCW
                    |
                 back (2)  CW

Motor order everywhere is (front, left, back, right). Front and back spin clockwise seen from above,
left and right counter-clockwise.

Euler angles are the paper's: roll ``a`` about n_x, then pitch ``b`` about the new y, then yaw ``c`` about the
new z (intrinsic X-Y'-Z'', ``R_NC = Rx(a) Ry(b) Rz(c)``; scipy ``from_euler("XYZ", ...)``). This is **not** the
aerospace Z-Y-X convention. The canonical branch is ``a, c in (-pi, pi]``, ``b in [-pi/2, pi/2]``.

Quaternions are ``[w, x, y, z]`` (scalar first, Hamilton product), ``q_NC`` maps body components to N
components: ``v_N = q_NC (x) v_C (x) q_NC*``. Rerun and ROS use ``[x, y, z, w]``: convert only at that boundary
with :func:`quat_to_xyzw` / :func:`quat_from_xyzw`.

All public functions take arrays with any leading batch shape and a trailing axis of 3, 4 or (3, 3).
The scalar ``*_s`` functions are compiled with numba and used inside the simulator kernels; the batched
functions here call them too, so each formula exists once.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from quadcopter_env.physics._batch import apply_rows

# ----------------------------------------------------------------------------------------------------
# Scalar kernels (compiled, shared with the simulator).


@njit(cache=True, inline="always")
def euler_from_quat_s(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """Paper Euler angles (a, b, c) of a unit quaternion, canonical branch."""
    r02 = 2.0 * (x * z + w * y)
    r12 = 2.0 * (y * z - w * x)
    r22 = 1.0 - 2.0 * (x * x + y * y)
    r01 = 2.0 * (x * y - w * z)
    r00 = 1.0 - 2.0 * (y * y + z * z)
    b = math.asin(min(1.0, max(-1.0, r02)))
    return math.atan2(-r12, r22), b, math.atan2(-r01, r00)


@njit(cache=True, inline="always")
def quat_from_euler_s(a: float, b: float, c: float) -> tuple[float, float, float, float]:
    """Unit quaternion ``qx(a) (x) qy(b) (x) qz(c)`` of the paper Euler angles."""
    ca, sa = math.cos(0.5 * a), math.sin(0.5 * a)
    cb, sb = math.cos(0.5 * b), math.sin(0.5 * b)
    cc, sc = math.cos(0.5 * c), math.sin(0.5 * c)
    return (
        ca * cb * cc - sa * sb * sc,
        sa * cb * cc + ca * sb * sc,
        ca * sb * cc - sa * cb * sc,
        ca * cb * sc + sa * sb * cc,
    )


@njit(cache=True, inline="always")
def euler_rates_from_body_rates_s(
    a: float, b: float, c: float, wx: float, wy: float, wz: float
) -> tuple[float, float, float]:
    """Euler rates ``q_dot = J^-1 w_C`` (model.md section 3); singular at cos b = 0 (gimbal lock)."""
    cb, tb = math.cos(b), math.tan(b)
    cc, sc = math.cos(c), math.sin(c)
    return (cc * wx - sc * wy) / cb, sc * wx + cc * wy, (-cc * wx + sc * wy) * tb + wz


@njit(cache=True, inline="always")
def body_rates_from_euler_rates_s(
    a: float, b: float, c: float, a_dot: float, b_dot: float, c_dot: float
) -> tuple[float, float, float]:
    """Body rates ``w_C = J q_dot`` with ``J = [[cb cc, sc, 0], [-cb sc, cc, 0], [sb, 0, 1]]``."""
    cb, sb = math.cos(b), math.sin(b)
    cc, sc = math.cos(c), math.sin(c)
    return cb * cc * a_dot + sc * b_dot, -cb * sc * a_dot + cc * b_dot, sb * a_dot + c_dot


@njit(cache=True)
def _euler_from_quat_batch(q: np.ndarray, out: np.ndarray) -> None:
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = euler_from_quat_s(q[i, 0], q[i, 1], q[i, 2], q[i, 3])


@njit(cache=True)
def _quat_from_euler_batch(e: np.ndarray, out: np.ndarray) -> None:
    for i in range(e.shape[0]):
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = quat_from_euler_s(e[i, 0], e[i, 1], e[i, 2])


@njit(cache=True)
def _euler_rates_batch(e: np.ndarray, w: np.ndarray, out: np.ndarray) -> None:
    for i in range(e.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = euler_rates_from_body_rates_s(
            e[i, 0], e[i, 1], e[i, 2], w[i, 0], w[i, 1], w[i, 2]
        )


@njit(cache=True)
def _body_rates_batch(e: np.ndarray, r: np.ndarray, out: np.ndarray) -> None:
    for i in range(e.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = body_rates_from_euler_rates_s(
            e[i, 0], e[i, 1], e[i, 2], r[i, 0], r[i, 1], r[i, 2]
        )


# ----------------------------------------------------------------------------------------------------
# Batched public API.


def euler_from_quat(q_NC: np.ndarray) -> np.ndarray:
    """Paper Euler angles ``(a, b, c)`` (rad) of unit quaternions ``(..., 4)`` -> ``(..., 3)``."""
    return apply_rows(_euler_from_quat_batch, 3, q_NC)


def quat_from_euler(euler: np.ndarray) -> np.ndarray:
    """Unit quaternions ``[w, x, y, z]`` of paper Euler angles ``(..., 3)`` (rad) -> ``(..., 4)``."""
    return apply_rows(_quat_from_euler_batch, 4, euler)


def euler_rates_from_body_rates(euler: np.ndarray, w_C: np.ndarray) -> np.ndarray:
    """Euler-angle rates (rad/s) from body rates ``w_C`` (rad/s, frame C): ``J^-1 w_C``."""
    return apply_rows(_euler_rates_batch, 3, euler, w_C)


def body_rates_from_euler_rates(euler: np.ndarray, euler_rates: np.ndarray) -> np.ndarray:
    """Body rates ``w_C`` (rad/s, frame C) from Euler-angle rates (rad/s): ``J q_dot``."""
    return apply_rows(_body_rates_batch, 3, euler, euler_rates)


def euler_jacobian(euler: np.ndarray) -> np.ndarray:
    """The paper's ``J`` (``w_C = J q_dot``), shape ``(..., 3, 3)``; ``det J = cos b``."""
    euler = np.asarray(euler, dtype=np.float64)
    b, c = euler[..., 1], euler[..., 2]
    cb, sb, cc, sc = np.cos(b), np.sin(b), np.cos(c), np.sin(c)
    zero, one = np.zeros_like(b), np.ones_like(b)
    rows = [[cb * cc, sc, zero], [-cb * sc, cc, zero], [sb, zero, one]]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rotmat_from_quat(q_NC: np.ndarray) -> np.ndarray:
    """Rotation matrix ``R_NC`` (body components -> N components) of unit quaternions, ``(..., 3, 3)``."""
    q = np.asarray(q_NC, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


def rotmat_from_euler(euler: np.ndarray) -> np.ndarray:
    """``R_NC = Rx(a) Ry(b) Rz(c)`` of paper Euler angles ``(..., 3)``, shape ``(..., 3, 3)``."""
    return rotmat_from_quat(quat_from_euler(euler))


def euler_from_rotmat(R_NC: np.ndarray) -> np.ndarray:
    """Paper Euler angles of rotation matrices ``(..., 3, 3)``: ``b = asin R02``, ``a = atan2(-R12, R22)``,
    ``c = atan2(-R01, R00)``."""
    R = np.asarray(R_NC, dtype=np.float64)
    b = np.arcsin(np.clip(R[..., 0, 2], -1.0, 1.0))
    return np.stack(
        [np.arctan2(-R[..., 1, 2], R[..., 2, 2]), b, np.arctan2(-R[..., 0, 1], R[..., 0, 0])],
        axis=-1,
    )


def quat_from_rotmat(R_NC: np.ndarray) -> np.ndarray:
    """Unit quaternions (``w >= 0``) of rotation matrices ``(..., 3, 3)`` (Shepperd's stable method)."""
    R = np.asarray(R_NC, dtype=np.float64)
    lead = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    # Each candidate is 4x one quaternion component squared; build from the largest for stability.
    cand = np.stack([1 + tr, 1 + 2 * R[:, 0, 0] - tr, 1 + 2 * R[:, 1, 1] - tr, 1 + 2 * R[:, 2, 2] - tr], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty((R.shape[0], 4))
    s = 2.0 * np.sqrt(np.maximum(cand[np.arange(len(k)), k], 0.0))
    r21, r12 = R[:, 2, 1], R[:, 1, 2]
    r02, r20 = R[:, 0, 2], R[:, 2, 0]
    r10, r01 = R[:, 1, 0], R[:, 0, 1]
    formulas = {
        0: (s / 4, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s),
        1: ((r21 - r12) / s, s / 4, (r01 + r10) / s, (r02 + r20) / s),
        2: ((r02 - r20) / s, (r01 + r10) / s, s / 4, (r12 + r21) / s),
        3: ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, s / 4),
    }
    with np.errstate(divide="ignore", invalid="ignore"):
        for branch, comps in formulas.items():
            rows = k == branch
            q[rows] = np.stack(comps, axis=-1)[rows]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(*lead, 4)


def quat_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p (x) q`` of ``[w, x, y, z]`` quaternions."""
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    pw, px, py, pz = np.moveaxis(p, -1, 0)
    qw, qx, qy, qz = np.moveaxis(q, -1, 0)
    return np.stack(
        [
            pw * qw - px * qx - py * qy - pz * qz,
            pw * qx + px * qw + py * qz - pz * qy,
            pw * qy - px * qz + py * qw + pz * qx,
            pw * qz + px * qy - py * qx + pz * qw,
        ],
        axis=-1,
    )


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Conjugate (inverse of a unit quaternion) ``[w, -x, -y, -z]``."""
    return np.asarray(q, dtype=np.float64) * np.array([1.0, -1.0, -1.0, -1.0])


def rotate_vector(q_NC: np.ndarray, v_C: np.ndarray) -> np.ndarray:
    """Components in N of body vectors ``v_C``: ``q (x) (0, v) (x) q*``."""
    v = np.asarray(v_C, dtype=np.float64)
    pure = np.concatenate([np.zeros((*v.shape[:-1], 1)), v], axis=-1)
    return quat_multiply(quat_multiply(q_NC, pure), quat_conjugate(q_NC))[..., 1:]


def quat_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder ``[w, x, y, z]`` to ``[x, y, z, w]`` (Rerun, ROS, scipy)."""
    return np.roll(np.asarray(q_wxyz), -1, axis=-1)


def quat_from_xyzw(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder ``[x, y, z, w]`` (Rerun, ROS, scipy) to ``[w, x, y, z]``."""
    return np.roll(np.asarray(q_xyzw), 1, axis=-1)


def tilt_angle(q_NC: np.ndarray) -> np.ndarray:
    """Angle (rad) between the thrust axis c_z and n_z: ``acos(1 - 2(x^2 + y^2)) = acos(cos a cos b)``."""
    q = np.asarray(q_NC, dtype=np.float64)
    return np.arccos(np.clip(1.0 - 2.0 * (q[..., 1] ** 2 + q[..., 2] ** 2), -1.0, 1.0))


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to ``(-pi, pi]``."""
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=np.float64), 2.0 * np.pi)
