"""Rigid-body model of an X-layout Crazyflie driven by measured rotor speeds, for fits and validation.

Frames as in :mod:`quadcopter_env.real.flight`; motors M1 front-right, M2 back-right, M3 back-left,
M4 front-left (the project's ``MOTOR_ORDER["x"]``), each ``d`` off both body axes. With per-motor
thrust ``F_i`` and drag torque ``Q_i``:

| quantity | formula |
|---|---|
| thrust ``F_i`` (N) | ``c0 + c1 w_i + c2 w_i^2`` (w in rad/s) |
| roll torque (N m) | ``d (F3 + F4 - F1 - F2)`` |
| pitch torque (N m) | ``d (F2 + F3 - F1 - F4)`` |
| yaw torque (N m) | ``Q2 + Q4 - Q1 - Q3``, ``Q_i = e0 + e1 w_i + e2 w_i^2 + J_r dw_i/dt`` (drag, spin-up reaction) |
| specific force in B (m/s^2) | ``(0, 0, sum F_i) / m - drag * v_B / m`` |
| angular acceleration (rad/s^2) | ``I^-1 (torque - w x I w) + alpha_bias`` |
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from quadcopter_env.physics.params import QuadParams
from quadcopter_env.physics.rotations import quat_multiply

_RPM = 2.0 * math.pi / 60.0
ROLL = np.array([-1.0, -1.0, 1.0, 1.0])
PITCH = np.array([-1.0, 1.0, 1.0, -1.0])
YAW = np.array([-1.0, 1.0, -1.0, 1.0])


@dataclasses.dataclass(frozen=True)
class RigidModel:
    """A parameter set to predict a Crazyflie's motion from rotor speeds.

    | field | unit | meaning |
    |---|---|---|
    | ``name`` | | row label |
    | ``mass_kg`` | kg | |
    | ``arm_d_m`` | m | each rotor's offset from both body axes (``L / sqrt(2)`` on the X layout) |
    | ``thrust_coef`` | N, N s, N s^2 | ``(c0, c1, c2)`` per motor, rotor speed in rad/s |
    | ``yaw_coef`` | N m, N m s, N m s^2 | ``(e0, e1, e2)`` per motor |
    | ``inertia_kg_m2`` | kg m^2 | diagonal ``(I_xx, I_yy, I_zz)`` |
    | ``drag_B_N_s_m`` | N/(m/s) | linear drag per body axis, ``F = -drag * v_B`` |
    | ``alpha_bias_rad_s2`` | rad/s^2 | constant angular acceleration (trim: centre-of-mass offset) |
    | ``delay_s`` | s | rotor speeds act on thrust (and roll, pitch) this long after they are logged |
    | ``delay_yaw_s`` | s | the same for the yaw torque (drag and spin-up reaction) |
    | ``rotor_inertia_kg_m2`` | kg m^2 | ``J_r`` of one rotor (motor and propeller) about its axis |
    | ``g_m_s2`` | m/s^2 | gravity |
    """

    name: str
    mass_kg: float
    arm_d_m: float
    thrust_coef: tuple[float, float, float]
    yaw_coef: tuple[float, float, float]
    inertia_kg_m2: tuple[float, float, float]
    drag_B_N_s_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    alpha_bias_rad_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay_s: float = 0.0
    delay_yaw_s: float = 0.0
    rotor_inertia_kg_m2: float = 0.0
    g_m_s2: float = 9.81

    def thrust_N(self, w: np.ndarray) -> np.ndarray:
        c0, c1, c2 = self.thrust_coef
        return c0 + c1 * w + c2 * w * w

    def torque_B_N_m(
        self, w: np.ndarray, w_dot: np.ndarray | None = None, w_yaw: np.ndarray | None = None
    ) -> np.ndarray:
        """(..., 3) body torque of (..., 4) rotor speeds; ``w_yaw`` (default ``w``) and its rate of change
        ``w_dot`` (rad/s^2) give the yaw torque (they may be delayed differently)."""
        F = self.thrust_N(w)
        e0, e1, e2 = self.yaw_coef
        wz = w if w_yaw is None else w_yaw
        Q = e0 + e1 * wz + e2 * wz * wz
        if w_dot is not None:
            Q = Q + self.rotor_inertia_kg_m2 * w_dot
        return np.stack([self.arm_d_m * F @ ROLL, self.arm_d_m * F @ PITCH, Q @ YAW], axis=-1)

    def specific_force_B_m_s2(self, w: np.ndarray, vel_B_m_s: np.ndarray) -> np.ndarray:
        """(..., 3) accelerometer reading predicted from rotor speeds and body velocity."""
        f = -np.asarray(self.drag_B_N_s_m) * vel_B_m_s / self.mass_kg
        f[..., 2] += np.sum(self.thrust_N(w), axis=-1) / self.mass_kg
        return f

    def ang_acc_B_rad_s2(
        self,
        w: np.ndarray,
        gyro_B_rad_s: np.ndarray,
        w_dot: np.ndarray | None = None,
        w_yaw: np.ndarray | None = None,
    ) -> np.ndarray:
        """(..., 3) angular acceleration from rotor speeds and body rates (Euler's equations); ``w_dot`` and
        ``w_yaw`` as in :meth:`torque_B_N_m`."""
        inertia = np.asarray(self.inertia_kg_m2)
        gyroscopic = np.cross(gyro_B_rad_s, inertia * gyro_B_rad_s)
        torque = self.torque_B_N_m(w, w_dot, w_yaw)
        return (torque - gyroscopic) / inertia + np.asarray(self.alpha_bias_rad_s2)


def model_from_params(params: QuadParams, name: str, **extra: object) -> RigidModel:
    """A :class:`RigidModel` of an X-layout :class:`QuadParams` (``k w^2`` thrust, ``k_tau w^2`` yaw torque);
    ``extra`` sets drag, bias or delay. ``ValueError`` for the '+' layout (the logs are of the X airframe)."""
    if params.layout != "x":
        raise ValueError(f"{name}: layout {params.layout!r} cannot fly these logs; use an X-layout model (cf2x)")
    return RigidModel(
        name=name,
        mass_kg=float(params.mass),
        arm_d_m=float(params.arm_length) / math.sqrt(2.0),
        thrust_coef=(0.0, 0.0, float(params.k_force)),
        yaw_coef=(0.0, 0.0, float(params.k_torque)),
        inertia_kg_m2=tuple(float(v) for v in params.inertia_diag),
        g_m_s2=float(params.g),
        **extra,  # type: ignore[arg-type]
    )


#: learnsyslab/drone-models commit whose ``drone_models/data/params.toml`` section ``[cf2x_L250]`` gives
#: :data:`DRONE_MODELS_CF2X_L250` (coefficients there are per rpm; converted here to rad/s).
DRONE_MODELS_COMMIT = "6b8319a13233404ce7a60a792df37e968d1884e5"
DRONE_MODELS_CF2X_L250 = RigidModel(
    name="cf2x_L250",
    mass_kg=0.0319,
    arm_d_m=0.03253,  # its L multiplies the mixing matrix's +-1 directly: the per-axis offset
    thrust_coef=(0.0, -5.382196214637237e-7 / _RPM, 2.4582929831265485e-10 / _RPM**2),
    yaw_coef=(0.0, 1.410454111996297e-9 / _RPM, 1.4592584373980652e-12 / _RPM**2),
    inertia_kg_m2=(16.8e-6, 16.8e-6, 29.8e-6),
    drag_B_N_s_m=(0.01471782, 0.01471782, 0.01277641),  # its drag_matrix is -these, F_B = D v_B
    rotor_inertia_kg_m2=34.52e-9,  # its prop_inertia (the yaw reaction term of first_principles/model.py)
)


def attitude_error_rad(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """(...,) angle of the rotation between two (..., 4) unit quaternions (rad)."""
    dot = np.abs(np.sum(q_a * q_b, axis=-1)) / (np.linalg.norm(q_a, axis=-1) * np.linalg.norm(q_b, axis=-1))
    return 2.0 * np.arccos(np.clip(dot, 0.0, 1.0))


def _derivative(
    model: RigidModel,
    v: np.ndarray,
    q: np.ndarray,
    w_B: np.ndarray,
    rotors: np.ndarray,
    rotor_acc: np.ndarray | None,
    rotors_yaw: np.ndarray | None,
) -> tuple:
    from quadcopter_env.real.flight import quat_to_rot

    R = quat_to_rot(q)
    vel_B = np.einsum("nji,nj->ni", R, v)
    acc_W = np.einsum("nij,nj->ni", R, model.specific_force_B_m_s2(rotors, vel_B))
    acc_W[:, 2] -= model.g_m_s2
    omega_quat = np.concatenate([np.zeros((w_B.shape[0], 1)), w_B], axis=1)
    q_dot = 0.5 * quat_multiply(q, omega_quat)
    return v, acc_W, q_dot, model.ang_acc_B_rad_s2(rotors, w_B, rotor_acc, rotors_yaw)


def rollout(
    model: RigidModel,
    pos_W_m: np.ndarray,
    vel_W_m_s: np.ndarray,
    quat_WB: np.ndarray,
    gyro_B_rad_s: np.ndarray,
    rotors_rad_s: np.ndarray,
    dt_s: np.ndarray,
    rotor_acc_rad_s2: np.ndarray | None = None,
    rotors_yaw_rad_s: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate (RK4) batches of rigid-body states over ``h`` steps, each holding its rotor speeds.

    | argument | shape | meaning |
    |---|---|---|
    | ``pos_W_m`` .. ``gyro_B_rad_s`` | (b, 3) / (b, 4) | start states |
    | ``rotors_rad_s`` | (h, b, 4) | rotor speeds of each step (zero-order hold) |
    | ``dt_s`` | (h, b) | each step's length |
    | ``rotor_acc_rad_s2`` | (h, b, 4) or None | rotor angular accelerations (the yaw reaction), held too |
    | ``rotors_yaw_rad_s`` | (h, b, 4) or None | rotor speeds for the yaw torque (default ``rotors_rad_s``) |

    Returns the position (b, 3) and quaternion (b, 4) after the ``h`` steps.
    """
    p, q = rollout_path(
        model, pos_W_m, vel_W_m_s, quat_WB, gyro_B_rad_s, rotors_rad_s, dt_s, rotor_acc_rad_s2, rotors_yaw_rad_s
    )
    return p[-1], q[-1]


def rollout_path(
    model: RigidModel,
    pos_W_m: np.ndarray,
    vel_W_m_s: np.ndarray,
    quat_WB: np.ndarray,
    gyro_B_rad_s: np.ndarray,
    rotors_rad_s: np.ndarray,
    dt_s: np.ndarray,
    rotor_acc_rad_s2: np.ndarray | None = None,
    rotors_yaw_rad_s: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rollout` with every step kept: positions (h+1, b, 3) and quaternions (h+1, b, 4), row 0 the start."""
    p, v, q, w = (np.array(a, dtype=np.float64) for a in (pos_W_m, vel_W_m_s, quat_WB, gyro_B_rad_s))
    path_p, path_q = [p], [q]
    for k in range(rotors_rad_s.shape[0]):
        u, h = rotors_rad_s[k], dt_s[k][:, None]
        ud = None if rotor_acc_rad_s2 is None else rotor_acc_rad_s2[k]
        uz = None if rotors_yaw_rad_s is None else rotors_yaw_rad_s[k]
        k1 = _derivative(model, v, q, w, u, ud, uz)
        k2 = _derivative(model, v + 0.5 * h * k1[1], q + 0.5 * h * k1[2], w + 0.5 * h * k1[3], u, ud, uz)
        k3 = _derivative(model, v + 0.5 * h * k2[1], q + 0.5 * h * k2[2], w + 0.5 * h * k2[3], u, ud, uz)
        k4 = _derivative(model, v + h * k3[1], q + h * k3[2], w + h * k3[3], u, ud, uz)
        p = p + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        v = v + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        q = q + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        w = w + h / 6.0 * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        path_p.append(p)
        path_q.append(q)
    return np.stack(path_p), np.stack(path_q)
