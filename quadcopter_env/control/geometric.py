"""A geometric tracking controller on SE(3) with feed-forward, for the motor-speed action and its motor lag.

The controller of Lee, Leok and McClamroch (2010, "Geometric tracking control of a quadrotor UAV on SE(3)"),
as most quadrotor stacks fly it (Mellinger and Kumar's 2011 minimum-snap tracking uses the same law):

==================  ===================================================================================
quantity            law (frame N unless said; ``e_p = p - p*``, ``e_v = v - v*``, ``a*`` the reference's)
==================  ===================================================================================
force               ``F = m (-K_p e_p - K_v e_v - K_i z + a* + g n_z)``, ``z`` the integral of ``e_p`` over time,
                    each axis bounded by :data:`INTEGRAL_LIMIT_M_S` (anti-windup)
thrust axis         ``c_z* = F / |F|``, ``F``'s horizontal part first bounded to tilt ``c_z*`` at most
                    :data:`MAX_TILT_RAD` from vertical (``F_z`` at least a tenth of the weight); ``c_x*`` in
                    the plane of ``c_z*`` and the yaw reference's heading
thrust              ``f = F . c_z`` (N), the force's part along the vehicle's own thrust axis
attitude error      ``e_R = vee(R*^T R - R^T R*) / 2``, ``e_w = w_C`` (the reference's rate is not fed)
torque              ``M = J (-K_R e_R - K_w e_w) + w_C x J w_C`` (N m, frame C)
motors              ``omega_i^2`` from ``(f, M)`` through the layout's mixer (:func:`mixer_matrix`), clipped
motor lag           the motors' first-order lag is led: the command makes the predicted motor speed reach the
                    wanted one at the end of the control period (:class:`MotorLagPredictor`)
==================  ===================================================================================

As a controller of the env (``__call__``, observations to actions) it reads the blocks of the env's observation
layout: the attitude and body rates (``rotation_matrix`` or ``euler`` mode), the position error to the
reference, the velocity, and the tracking task's velocity error (without it, hover: the reference is at rest).
The reference's velocity is then ``v - e_v``, and its acceleration the change of that velocity over the last
control period (the first step of an episode takes 0), bounded by :data:`MAX_FEED_FORWARD_M_S2` so that a
waypoint's corner, where the reference velocity jumps, does not command an impulse.

The gains (:class:`GeometricGains`) are per unit mass and per unit inertia, so that one set serves every
airframe of the Crazyflie's size; they were chosen on the ``cf2x`` model (tests/test_geometric.py flies a
figure-eight with them). The controller is stateful (its motor prediction, the integral, the last reference
velocity): :meth:`GeometricController.reset` starts ``n`` episodes, then every call takes all ``n`` rows.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadcopter_env.actuators.motor_speeds import action_from_motor_speeds, motor_speeds_from_action
from quadcopter_env.layout import Layout, observation_layout
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.physics.rotations import body_rates_from_euler_rates, rotmat_from_euler

#: Bound (rad) on the tilt of the wanted thrust axis: inside the env's default tilt termination (1 rad).
MAX_TILT_RAD = 0.6
#: Bound (m s) on each axis of the position error's integral.
INTEGRAL_LIMIT_M_S = 0.5
#: Bound (m/s^2) on the norm of the reference acceleration the observation-reading controller feeds forward.
MAX_FEED_FORWARD_M_S2 = 9.81


def mixer_matrix(params: QuadParams) -> np.ndarray:
    """``(4, 4)`` thrust (N) and body moments (N m, frame C) per squared motor speed (rad/s)^2, action order."""
    from quadcopter_env.control.lqr import moment_matrix  # one owner of the layout's moments

    return np.vstack([np.full(4, float(params.k_force)), moment_matrix(params)])


class MotorLagPredictor:
    """The motors' speeds predicted from the commands sent, with the nominal model's asymmetric first-order
    lag (``omega <- cmd + (omega - cmd) exp(-dt / tau)``, ``tau`` = ``motor_tau_up_s`` when speeding up, else
    ``motor_tau_down_s``), from the hover speed at each episode's start; with instant motors it is the command.
    """

    def __init__(self, params: QuadParams, dt: float) -> None:
        tau_up, tau_down = float(params.motor_tau_up_s), float(params.motor_tau_down_s)
        self.instant = not tau_up > 0
        self.decay_up = 0.0 if self.instant else float(np.exp(-dt / tau_up))
        self.decay_down = 0.0 if self.instant else float(np.exp(-dt / tau_down))
        self.omega_hover = float(params.omega_hover)
        self.omega_rad_s: np.ndarray | None = None  #: (n, 4) predicted motor speeds

    def reset(self, n: int) -> None:
        """Start ``n`` episodes with every motor at the hover speed."""
        self.omega_rad_s = np.full((n, 4), self.omega_hover)

    def decay(self, cmd_rad_s: np.ndarray) -> np.ndarray:
        """The lag's decay over one period for each motor under the command ``cmd_rad_s``."""
        return np.where(cmd_rad_s > self.omega_rad_s, self.decay_up, self.decay_down)

    def advance(self, applied_rad_s: np.ndarray) -> None:
        """One control period under the commands ``applied_rad_s`` (what the env commanded)."""
        self.omega_rad_s = applied_rad_s + (self.omega_rad_s - applied_rad_s) * self.decay(applied_rad_s)


@dataclasses.dataclass(frozen=True)
class GeometricGains:
    """Gains of :class:`GeometricController`, per axis (x, y, z), per unit mass or inertia.

    ============  ========  =====================================================
    gain          unit      acts on
    ============  ========  =====================================================
    position      1/s^2     position error ``e_p`` (frame N)
    integral      1/s^3     the integral of ``e_p`` over time (frame N)
    velocity      1/s       velocity error ``e_v`` (frame N)
    attitude      1/s^2     attitude error ``e_R`` (frame C)
    rate          1/s       body rates ``w_C``
    ============  ========  =====================================================
    """

    position: tuple[float, float, float] = (16.0, 16.0, 25.0)
    integral: tuple[float, float, float] = (16.0, 16.0, 25.0)
    velocity: tuple[float, float, float] = (8.0, 8.0, 10.0)
    attitude: tuple[float, float, float] = (400.0, 400.0, 100.0)
    rate: tuple[float, float, float] = (40.0, 40.0, 20.0)

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = np.asarray(getattr(self, field.name), dtype=np.float64)
            if value.shape != (3,) or not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(f"gain {field.name} must be 3 finite numbers >= 0, got {getattr(self, field.name)!r}")
            object.__setattr__(self, field.name, tuple(float(v) for v in value))


def _vee(S: np.ndarray) -> np.ndarray:
    return np.stack([S[..., 2, 1], S[..., 0, 2], S[..., 1, 0]], axis=-1)


class GeometricController:
    """Geometric SE(3) tracking (module docstring) to motor-speed actions, for the nominal model ``params``.

    Args:
        params: scalar nominal parameters (its mass, inertia, mixer, motor range and lag).
        dt: control period (s), for the motor lag's lead.
        gains: :class:`GeometricGains` (default: the ones chosen on ``cf2x``).
        observation: the env's observation layout it reads when called on observations
            (``EnvSettings.observation_layout``; default: the default env's).
    """

    stateful = True

    def __init__(
        self,
        params: QuadParams,
        dt: float = 0.01,
        gains: GeometricGains | None = None,
        observation: Layout | None = None,
    ) -> None:
        if params.num_vehicles is not None:
            raise ValueError("GeometricController needs scalar QuadParams; build one per vehicle type")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a period in seconds > 0, got {dt!r}")
        self.params, self.dt = params, float(dt)
        self.gains = GeometricGains() if gains is None else gains
        self.mass_kg, self.g = float(params.mass), float(params.g)
        self.J = np.asarray(params.inertia_diag, dtype=np.float64)
        self.unmix = np.linalg.inv(mixer_matrix(params))
        self.omega_min, self.omega_max = float(params.omega_min), float(params.omega_max)
        self.motors = MotorLagPredictor(params, self.dt)
        self.observation = observation_layout() if observation is None else observation
        blocks = {name for name, width in self.observation.blocks if width}
        if not ({"R_NC", "w_C_rad_s"} <= blocks or {"euler_rad", "euler_rates_rad_s"} <= blocks):
            raise ValueError(
                f"the geometric controller reads the attitude: observation='euler' or 'rotation_matrix', not the "
                f"blocks {', '.join(sorted(blocks))}"
            )
        self.reference_velocity_N: np.ndarray | None = None  #: (n, 3) of the last call (m/s)
        self.integral_m_s: np.ndarray | None = None  #: (n, 3) integral of the position error (m s)

    def reset(self, n: int) -> None:
        """Start ``n`` episodes (the motor prediction at the hover speed, no reference velocity yet)."""
        self.motors.reset(n)
        self.reference_velocity_N = None
        self.integral_m_s = np.zeros((n, 3))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Env actions ``(n, 4)`` for observations ``(n, obs_size)`` of its layout (one row per episode)."""
        obs = np.asarray(obs, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        layout, n = self.observation, obs.shape[0]
        if self.integral_m_s is None or self.integral_m_s.shape[0] != n:
            self.reset(n)
        if "R_NC" in dict(layout.blocks):
            R_NC, w_C = obs[:, layout["R_NC"]].reshape(n, 3, 3), obs[:, layout["w_C_rad_s"]]
        else:
            euler = obs[:, layout["euler_rad"]]
            R_NC, w_C = (
                rotmat_from_euler(euler),
                body_rates_from_euler_rates(euler, obs[:, layout["euler_rates_rad_s"]]),
            )
        v_N = obs[:, layout["velocity_m_s"]]
        e_v = obs[:, layout["velocity_error_m_s"]] if dict(layout.blocks).get("velocity_error_m_s") else v_N
        v_ref = v_N - e_v
        a_ref = np.zeros_like(v_ref)
        if self.reference_velocity_N is not None:
            a_ref = (v_ref - self.reference_velocity_N) / self.dt
            norm = np.linalg.norm(a_ref, axis=-1, keepdims=True)
            a_ref *= np.minimum(1.0, MAX_FEED_FORWARD_M_S2 / np.maximum(norm, 1e-12))
        self.reference_velocity_N = v_ref
        action = self.action(R_NC, w_C, obs[:, layout["position_error_m"]], e_v, a_ref)
        return action[0] if single else action

    def wanted_motor_speeds(
        self, R_NC: np.ndarray, w_C: np.ndarray, e_p_N: np.ndarray, e_v_N: np.ndarray, a_ref_N: np.ndarray,
        yaw_ref_rad: np.ndarray | float = 0.0,
    ) -> np.ndarray:  # fmt: skip
        """Motor speeds ``(n, 4)`` (rad/s) that give the control law's thrust and torque, clipped to the motors'
        range (no lag lead; the position error's integral advances by one period): rows of ``R_NC`` ``(n, 3, 3)``,
        ``w_C``, ``e_p_N``, ``e_v_N``, ``a_ref_N`` ``(n, 3)``."""
        k = self.gains
        if self.integral_m_s is None or self.integral_m_s.shape != np.shape(e_p_N):
            self.reset(np.shape(e_p_N)[0])
        self.integral_m_s = np.clip(self.integral_m_s + self.dt * e_p_N, -INTEGRAL_LIMIT_M_S, INTEGRAL_LIMIT_M_S)
        F = self.mass_kg * (
            -np.asarray(k.position) * e_p_N
            - np.asarray(k.velocity) * e_v_N
            - np.asarray(k.integral) * self.integral_m_s
            + a_ref_N
            + np.array([0.0, 0.0, self.g])
        )
        F[..., 2] = np.maximum(F[..., 2], 0.1 * self.mass_kg * self.g)
        horizontal = np.linalg.norm(F[..., :2], axis=-1)
        bound = F[..., 2] * np.tan(MAX_TILT_RAD)
        F[..., :2] *= (np.minimum(1.0, bound / np.maximum(horizontal, 1e-12)))[..., None]
        z_d = F / np.linalg.norm(F, axis=-1, keepdims=True)
        yaw = np.broadcast_to(np.asarray(yaw_ref_rad, dtype=np.float64), z_d.shape[:-1])
        heading = np.stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)], axis=-1)
        y_d = np.cross(z_d, heading)
        y_d /= np.maximum(np.linalg.norm(y_d, axis=-1, keepdims=True), 1e-9)
        x_d = np.cross(y_d, z_d)
        R_d = np.stack([x_d, y_d, z_d], axis=-1)  # columns: the wanted body axes in N
        thrust_N = np.einsum("...i,...i->...", F, R_NC[..., :, 2])
        RdT_R = np.swapaxes(R_d, -1, -2) @ R_NC
        e_R = 0.5 * _vee(RdT_R - np.swapaxes(RdT_R, -1, -2))
        torque_C = self.J * (-np.asarray(k.attitude) * e_R - np.asarray(k.rate) * w_C) + np.cross(w_C, self.J * w_C)
        wrench = np.concatenate([np.maximum(thrust_N, 0.0)[..., None], torque_C], axis=-1)
        omega_sq = wrench @ self.unmix.T
        return np.sqrt(np.clip(omega_sq, self.omega_min**2, self.omega_max**2))

    def action(
        self, R_NC: np.ndarray, w_C: np.ndarray, e_p_N: np.ndarray, e_v_N: np.ndarray, a_ref_N: np.ndarray,
        yaw_ref_rad: np.ndarray | float = 0.0,
    ) -> np.ndarray:  # fmt: skip
        """Env actions ``(n, 4)`` float32 for the rows of :meth:`wanted_motor_speeds`: the wanted speeds with the
        motor lag led, and the motor prediction advanced by what the env will command."""
        wanted = self.wanted_motor_speeds(R_NC, w_C, e_p_N, e_v_N, a_ref_N, yaw_ref_rad)
        cmd = wanted
        if not self.motors.instant:
            # The command that brings a lagging motor to the wanted speed in one period, within the motor range.
            decay = self.motors.decay(wanted)
            cmd = np.clip((wanted - decay * self.motors.omega_rad_s) / (1.0 - decay), self.omega_min, self.omega_max)
        action = action_from_motor_speeds(cmd, self.params)
        self.motors.advance(motor_speeds_from_action(action, self.params))
        return action

    def __repr__(self) -> str:
        return f"GeometricController({self.params.source or 'QuadParams'})"
