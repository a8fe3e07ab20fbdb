"""Attitude conventions of model.md section 1, checked against scipy's Rotation and round trips."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from quadcopter_env.physics.rotations import (
    body_rates_from_euler_rates,
    euler_from_quat,
    euler_from_rotmat,
    euler_jacobian,
    euler_rates_from_body_rates,
    quat_conjugate,
    quat_from_euler,
    quat_from_rotmat,
    quat_from_xyzw,
    quat_multiply,
    quat_to_xyzw,
    rotate_vector,
    rotmat_from_euler,
    rotmat_from_quat,
    tilt_angle,
    wrap_angle,
)

# Rounding tolerance: a handful of float64 ulps on O(1) trigonometric expressions.
EPS = 1e-14

RNG = np.random.default_rng(20)


def random_euler(n: int, b_max: float = np.pi / 2 - 1e-3) -> np.ndarray:
    """Angles on the canonical branch: a, c in (-pi, pi], b in [-pi/2, pi/2] (off the poles)."""
    return np.stack(
        [
            RNG.uniform(-np.pi, np.pi, n),
            RNG.uniform(-b_max, b_max, n),
            RNG.uniform(-np.pi, np.pi, n),
        ],
        -1,
    )


def random_quat(n: int) -> np.ndarray:
    q = RNG.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def same_rotation(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Distance between quaternions modulo sign: q and -q are one attitude."""
    return np.minimum(np.abs(p - q).max(-1), np.abs(p + q).max(-1))


euler_st = st.tuples(
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi / 2 + 1e-3, np.pi / 2 - 1e-3),
    st.floats(-np.pi, np.pi),
)


# ------------------------------------------------------------------------------------------------
# Euler angles, quaternions, rotation matrices vs scipy ("XYZ" = intrinsic x-y'-z'', R = Rx Ry Rz).


def test_rotmat_from_euler_is_rx_ry_rz_and_scipy_xyz():
    e = random_euler(200)
    R = rotmat_from_euler(e)
    np.testing.assert_allclose(R, Rotation.from_euler("XYZ", e).as_matrix(), rtol=0, atol=EPS)

    def rx(t):
        return np.array([[1, 0, 0], [0, np.cos(t), -np.sin(t)], [0, np.sin(t), np.cos(t)]])

    def ry(t):
        return np.array([[np.cos(t), 0, np.sin(t)], [0, 1, 0], [-np.sin(t), 0, np.cos(t)]])

    def rz(t):
        return np.array([[np.cos(t), -np.sin(t), 0], [np.sin(t), np.cos(t), 0], [0, 0, 1]])

    for (a, b, c), Ri in zip(e[:20], R[:20], strict=True):
        np.testing.assert_allclose(Ri, rx(a) @ ry(b) @ rz(c), rtol=0, atol=EPS)
    # Not the aerospace Z-Y-X convention.
    assert np.abs(R - Rotation.from_euler("ZYX", e[:, ::-1]).as_matrix()).max() > 0.1


def test_third_column_is_thrust_axis():
    e = random_euler(100)
    a, b = e[:, 0], e[:, 1]
    expected = np.stack([np.sin(b), -np.sin(a) * np.cos(b), np.cos(a) * np.cos(b)], -1)
    np.testing.assert_allclose(rotmat_from_euler(e)[..., :, 2], expected, rtol=0, atol=EPS)
    np.testing.assert_allclose(tilt_angle(quat_from_euler(e)), np.arccos(expected[:, 2]), atol=1e-7)


def test_quat_from_euler_matches_scipy_and_product_of_axis_quats():
    e = random_euler(200)
    q = quat_from_euler(e)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=EPS)
    assert same_rotation(q, quat_from_xyzw(Rotation.from_euler("XYZ", e).as_quat())).max() < EPS
    zero = np.zeros(len(e))
    half = e / 2
    qx = np.stack([np.cos(half[:, 0]), np.sin(half[:, 0]), zero, zero], -1)
    qy = np.stack([np.cos(half[:, 1]), zero, np.sin(half[:, 1]), zero], -1)
    qz = np.stack([np.cos(half[:, 2]), zero, zero, np.sin(half[:, 2])], -1)
    np.testing.assert_allclose(q, quat_multiply(quat_multiply(qx, qy), qz), rtol=0, atol=EPS)


def test_rotmat_from_quat_matches_scipy():
    q = random_quat(200)
    R = rotmat_from_quat(q)
    np.testing.assert_allclose(R, Rotation.from_quat(quat_to_xyzw(q)).as_matrix(), rtol=0, atol=EPS)
    np.testing.assert_allclose(np.einsum("nji,njk->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=EPS)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=EPS)
    np.testing.assert_allclose(rotmat_from_quat(-q), R, rtol=0, atol=0)  # q and -q: one attitude


def test_euler_extraction_matches_scipy_canonical_branch():
    q = random_quat(300)
    ours = euler_from_quat(q)
    theirs = Rotation.from_quat(quat_to_xyzw(q)).as_euler("XYZ")
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)  # asin near |b| = pi/2 loses digits
    np.testing.assert_allclose(euler_from_rotmat(rotmat_from_quat(q)), ours, rtol=0, atol=1e-12)
    assert np.all(np.abs(ours[:, [0, 2]]) <= np.pi) and np.all(np.abs(ours[:, 1]) <= np.pi / 2)


@settings(max_examples=200, deadline=None)
@given(euler_st)
def test_euler_quat_rotmat_round_trips(e):
    e = np.array(e)
    q = quat_from_euler(e)
    # Near the poles asin(R02) and atan2 of O(cos b) entries lose digits: rounding / |cos b|.
    tol = 1e-14 / abs(np.cos(e[1]))
    np.testing.assert_allclose(wrap_angle(euler_from_quat(q) - e), 0.0, atol=tol)
    R = rotmat_from_quat(q)
    np.testing.assert_allclose(wrap_angle(euler_from_rotmat(R) - e), 0.0, atol=tol)
    assert same_rotation(quat_from_rotmat(R), q) < EPS
    np.testing.assert_allclose(rotmat_from_euler(e), R, rtol=0, atol=0)


def test_quat_from_rotmat_every_branch():
    """Shepperd's method picks the largest of w, x, y, z: cover all four, and 180 degree turns."""
    q = np.concatenate(
        [
            random_quat(100),
            np.eye(4),  # identity and the three half turns
            [[0.0, 1.0, 1.0, 0.0], [0.0, 0.0, 1.0, -1.0], [1e-9, 0.6, 0.0, 0.8]],
        ]
    )
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    back = quat_from_rotmat(rotmat_from_quat(q))
    assert np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(back, axis=-1), 1.0, atol=EPS)
    assert same_rotation(back, q).max() < 1e-14
    for component in range(4):  # each branch was used
        assert np.any(np.argmax(np.abs(q), axis=-1) == component)


def test_quat_multiply_and_rotate_vector_match_scipy():
    p, q = random_quat(100), random_quat(100)
    pq = quat_multiply(p, q)
    scipy_pq = (Rotation.from_quat(quat_to_xyzw(p)) * Rotation.from_quat(quat_to_xyzw(q))).as_quat()
    assert same_rotation(pq, quat_from_xyzw(scipy_pq)).max() < EPS
    np.testing.assert_allclose(rotmat_from_quat(pq), rotmat_from_quat(p) @ rotmat_from_quat(q), atol=EPS)
    v = RNG.normal(size=(100, 3))
    np.testing.assert_allclose(rotate_vector(q, v), np.einsum("nij,nj->ni", rotmat_from_quat(q), v), atol=4 * EPS)
    np.testing.assert_allclose(quat_multiply(q, quat_conjugate(q)), np.tile([1.0, 0, 0, 0], (100, 1)), atol=EPS)
    # Hamilton basis: i j = k.
    assert quat_multiply([0, 1, 0, 0], [0, 0, 1, 0]).tolist() == [0, 0, 0, 1]


def test_xyzw_round_trip_and_order():
    q = random_quat(50).reshape(5, 10, 4)
    xyzw = quat_to_xyzw(q)
    assert xyzw.shape == q.shape
    np.testing.assert_array_equal(xyzw[..., 3], q[..., 0])  # scalar last
    np.testing.assert_array_equal(xyzw[..., :3], q[..., 1:])
    np.testing.assert_array_equal(quat_from_xyzw(xyzw), q)
    np.testing.assert_array_equal(quat_to_xyzw(quat_from_xyzw(xyzw)), xyzw)
    # scipy is scalar-last too: a quarter turn about z.
    np.testing.assert_allclose(
        quat_to_xyzw(quat_from_euler([0, 0, np.pi / 2])),
        Rotation.from_euler("z", 90, degrees=True).as_quat(),
    )


# ------------------------------------------------------------------------------------------------
# Euler rates <-> body rates, J.


def _independent_jacobian(e: np.ndarray) -> np.ndarray:
    """J by definition: w_C = Rz(c)^T Ry(b)^T a' e_x + Rz(c)^T b' e_y + c' e_z (scipy rotations)."""
    b, c = e[1], e[2]
    col_a = Rotation.from_euler("YZ", [b, c]).inv().apply([1.0, 0.0, 0.0])
    col_b = Rotation.from_euler("Z", c).inv().apply([0.0, 1.0, 0.0])
    return np.stack([col_a, col_b, [0.0, 0.0, 1.0]], -1)


def test_jacobian_matches_definition_and_derivative_of_R():
    e = random_euler(50, b_max=1.4)
    J = euler_jacobian(e)
    for ei, Ji in zip(e, J, strict=True):
        np.testing.assert_allclose(Ji, _independent_jacobian(ei), rtol=0, atol=EPS)
    # skew(w_C) = R^T dR/dt along the Euler rates; central difference, O(h^2) ~ 1e-10.
    rates = RNG.uniform(-1, 1, e.shape)
    h = 1e-5
    dR = (rotmat_from_euler(e + h * rates) - rotmat_from_euler(e - h * rates)) / (2 * h)
    W = np.einsum("nji,njk->nik", rotmat_from_euler(e), dR)
    w = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], -1)
    np.testing.assert_allclose(w, body_rates_from_euler_rates(e, rates), rtol=0, atol=1e-9)
    np.testing.assert_allclose(w, np.einsum("nij,nj->ni", J, rates), rtol=0, atol=1e-9)


def test_jacobian_determinant_is_cos_b():
    e = random_euler(200, b_max=np.pi / 2)
    np.testing.assert_allclose(np.linalg.det(euler_jacobian(e)), np.cos(e[:, 1]), rtol=0, atol=EPS)
    # Gimbal lock: J is singular at b = +-pi/2.
    assert abs(np.linalg.det(euler_jacobian([0.3, np.pi / 2, 0.7]))) < EPS


@settings(max_examples=200, deadline=None)
@given(euler_st, arrays(np.float64, 3, elements=st.floats(-20, 20)))
def test_euler_rates_body_rates_round_trip(e, w):
    e = np.array(e)
    rates = euler_rates_from_body_rates(e, w)
    # J^-1 has entries up to 1/|cos b| <= 1e3: relative rounding grows with it.
    tol = 1e-13 * (1 + np.abs(w).max()) / abs(np.cos(e[1]))
    np.testing.assert_allclose(body_rates_from_euler_rates(e, rates), w, rtol=0, atol=tol)
    np.testing.assert_allclose(euler_jacobian(e) @ rates, w, rtol=0, atol=tol)
    back = euler_rates_from_body_rates(e, body_rates_from_euler_rates(e, rates))
    np.testing.assert_allclose(back, rates, rtol=0, atol=tol / abs(np.cos(e[1])))


def test_euler_rates_inverse_of_jacobian():
    e = random_euler(50, b_max=1.3)
    J = euler_jacobian(e)
    inv = np.stack([euler_rates_from_body_rates(e, np.broadcast_to(col, e.shape)) for col in np.eye(3)], -1)
    np.testing.assert_allclose(inv, np.linalg.inv(J), rtol=0, atol=1e-13)


# ------------------------------------------------------------------------------------------------
# Helpers and batching.


def test_wrap_angle_range():
    x = np.concatenate([np.linspace(-20, 20, 1001), [np.pi, -np.pi, 3 * np.pi, 0.0]])
    w = wrap_angle(x)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.exp(1j * w), np.exp(1j * x), atol=1e-13)
    assert wrap_angle(-np.pi) == np.pi and wrap_angle(0.5) == 0.5


def test_tilt_angle():
    assert tilt_angle(quat_from_euler([0, 0, 2.0])) == 0.0  # yaw does not tilt
    assert tilt_angle(quat_from_euler([0.3, 0, 0])) == pytest.approx(0.3, abs=1e-7)
    assert tilt_angle(quat_from_euler([np.pi, 0, 0])) == pytest.approx(np.pi, abs=1e-7)


@pytest.mark.parametrize("shape", [(), (7,), (2, 3), (2, 1, 4)])
def test_batched_shapes(shape):
    n = int(np.prod(shape))
    e = random_euler(n).reshape(*shape, 3)
    w = RNG.normal(size=(*shape, 3))
    q = quat_from_euler(e)
    assert q.shape == (*shape, 4)
    assert euler_from_quat(q).shape == (*shape, 3)
    assert rotmat_from_quat(q).shape == (*shape, 3, 3)
    assert quat_from_rotmat(rotmat_from_quat(q)).shape == (*shape, 4)
    assert euler_from_rotmat(rotmat_from_quat(q)).shape == (*shape, 3)
    assert euler_jacobian(e).shape == (*shape, 3, 3)
    rates = euler_rates_from_body_rates(e, w)
    assert rates.shape == body_rates_from_euler_rates(e, rates).shape == (*shape, 3)
    flat_e, flat_q = e.reshape(-1, 3), q.reshape(-1, 4)
    np.testing.assert_array_equal(flat_q, quat_from_euler(flat_e))
    for i in range(n):
        np.testing.assert_array_equal(flat_q[i], quat_from_euler(flat_e[i]))
        np.testing.assert_array_equal(
            rates.reshape(-1, 3)[i], euler_rates_from_body_rates(flat_e[i], w.reshape(-1, 3)[i])
        )
