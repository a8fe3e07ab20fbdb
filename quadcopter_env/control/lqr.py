"""Baseline controllers: the paper's constant motor commands and an LQR hover controller.

Every controller here is a :class:`Controller`, a callable from observations ``(..., 12)`` to env
actions ``(..., 4)`` in [-1, 1]. Evaluation code can run PPO (via :class:`PolicyController`), LQR
and the constant controllers through one path.

Observation (the env's default, float32): the blocks of :data:`quadcopter_env.layout.MEASUREMENTS` ``["euler"]``,
Euler angles ``a, b, c`` (rad), their rates (rad/s), the position error ``p - p*`` (m, frame N) and the
velocity (m/s, frame N); other modes are read through :func:`euler_layout`.

Action mapping (affine, per motor, order front, left, back, right for the '+' layout, M1..M4 for 'x')::

    omega_rad_s = omega_min + (action + 1) / 2 * (omega_max - omega_min)
"""

from __future__ import annotations

import types
from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
import scipy.linalg

from quadcopter_env.layout import ACTION_SIZE, MEASUREMENTS, Layout, observation_layout
from quadcopter_env.physics.params import QuadParams
from quadcopter_env.physics.rotations import euler_from_rotmat, euler_rates_from_body_rates, wrap_angle
from quadcopter_env.tasks.hover import OBS_SIZE, action_from_motor_speeds, motor_speeds_from_action

#: The blocks of the default observation, which :func:`euler_layout` returns and the LQR feeds back.
_EULER = MEASUREMENTS["euler"]
#: The yaw ``c`` and the position error among them.
_YAW, _POSITION_ERROR = _EULER.offset("euler_rad") + 2, _EULER["position_error_m"]
#: ``obs[i] = paper_state[OBS_FROM_PAPER[i]]``, paper state ``(x, y, z, a, b, c, x', ..., c')``.
OBS_FROM_PAPER: tuple[int, ...] = (3, 4, 5, 9, 10, 11, 0, 1, 2, 6, 7, 8)


@runtime_checkable
class Controller(Protocol):
    """Anything that maps observations ``(..., 12)`` to env actions ``(..., 4)`` in [-1, 1]."""

    def __call__(self, obs: np.ndarray) -> np.ndarray: ...


def _check_obs(obs: np.ndarray, size: int = OBS_SIZE) -> np.ndarray:
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape[-1:] != (size,):
        raise ValueError(f"observations must have shape (..., {size}), got {obs.shape}")
    return obs


#: Observation modes a model-based controller can read (the ``"imu"`` mode has no attitude to feed back).
STATE_OBSERVATIONS: tuple[str, ...] = ("euler", "rotation_matrix")


def _observation_layouts(observation: str, action_history: int) -> tuple[Layout, Layout]:
    """The observation layouts of ``observation`` mode with ``action_history`` actions, without and with the
    position error integral (a controller reads either)."""
    if observation not in STATE_OBSERVATIONS:
        raise ValueError(
            f"the LQR reads the observation modes {', '.join(map(repr, STATE_OBSERVATIONS))}, not {observation!r}"
        )
    plain, integral = (observation_layout(observation, flag, int(action_history)) for flag in (False, True))
    return plain, integral


def euler_layout(obs: np.ndarray, observation: str = "euler", action_history: int = 0) -> np.ndarray:
    """The 12 values of the default observation, ``(..., 12)`` float64, from an observation of ``observation``
    mode with what the realism keywords append (ignored): the 3 entries of ``position_error_integral``, if the
    env has them (told by the length), then ``action_history`` past actions. Every block is read where
    :func:`~quadcopter_env.layout.observation_layout` puts it.

    ``"rotation_matrix"`` (``R_NC`` row-major, ``w_C``, position error, velocity): Euler angles
    ``b = asin R02, a = atan2(-R12, R22), c = atan2(-R01, R00)`` and Euler rates ``J^-1 w_C``, singular at
    ``|b| = pi/2`` (gimbal lock) like the paper's own observation.
    """
    plain, integral = _observation_layouts(observation, action_history)
    shape = np.shape(obs)
    if shape[-1:] not in ((plain.size,), (integral.size,)):
        raise ValueError(
            f"observations must have shape (..., {plain.size}), or (..., {integral.size}) with "
            f"position_error_integral, got {shape}"
        )
    layout = plain if shape[-1] == plain.size else integral
    obs = np.asarray(obs, dtype=np.float64)
    if observation == "euler":
        return np.concatenate([obs[..., layout[block]] for block, _ in _EULER.blocks], axis=-1)
    R = obs[..., layout["R_NC"]].reshape(*obs.shape[:-1], 3, 3)
    euler = euler_from_rotmat(R)
    rates = euler_rates_from_body_rates(euler, obs[..., layout["w_C_rad_s"]])
    return np.concatenate(
        [euler, rates, obs[..., layout["position_error_m"]], obs[..., layout["velocity_m_s"]]], axis=-1
    )


# -------------------------------------------------------------------------------------------------
# The paper's constant controllers (model.md section 5).

#: Motor speeds as multiples of ``omega_hover``, order (front, left, back, right).
CONSTANT_CONTROLLERS: Mapping[str, tuple[float, float, float, float]] = types.MappingProxyType(
    {
        "zero": (0.0, 0.0, 0.0, 0.0),  # free fall
        "low": (0.5, 0.5, 0.5, 0.5),  # falls at 3/4 g, level
        "balanced": (1.0, 1.0, 1.0, 1.0),  # hover equilibrium
        "high": (2.0, 2.0, 2.0, 2.0),  # climbs at 3 g (crazyflie clips to 1.5 omega_hover)
        "roll": (0.0, 0.25, 0.0, 0.75),  # a < 0, c < 0; drifts +y; falls
        "pitch": (0.75, 0.0, 0.25, 0.0),  # b < 0 (nose up), c > 0; drifts -x; falls
        "yaw": (0.375, 0.125, 0.375, 0.125),  # c > 0 only; falls
    }
)


def _constant_multiples(name: str) -> np.ndarray:
    if name not in CONSTANT_CONTROLLERS:
        known = ", ".join(CONSTANT_CONTROLLERS)
        raise ValueError(f"unknown constant controller {name!r}; known: {known}")
    return np.asarray(CONSTANT_CONTROLLERS[name], dtype=np.float64)


def constant_motor_speeds(name: str, params: QuadParams) -> np.ndarray:
    """Motor speeds (rad/s) of a constant controller, ``(4,)`` or ``(N, 4)`` (per-vehicle params).

    Not clipped: crazyflie 'high' asks for 2 omega_hover > omega_max (the motors clip it).
    """
    omega_hover = np.asarray(params.omega_hover, dtype=np.float64)[..., None]
    return omega_hover * _constant_multiples(name)


def constant_action(name: str, params: QuadParams) -> np.ndarray:
    """Env action (float32) of a constant controller; speeds beyond the limits clip to +-1."""
    return action_from_motor_speeds(constant_motor_speeds(name, params), params)


class ConstantController:
    """One of the paper's constant controllers as a :class:`Controller` (ignores ``obs``)."""

    def __init__(self, name: str, params: QuadParams) -> None:
        self.name = name
        self.params = params
        self.action_const = constant_action(name, params)

    def motor_speeds(self, obs: np.ndarray) -> np.ndarray:
        """Motor speeds (rad/s) ``(..., 4)`` after the motor limits, for ``obs`` ``(..., 12)``."""
        return motor_speeds_from_action(self(obs), self.params)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = _check_obs(obs)
        return np.broadcast_to(self.action_const, (*obs.shape[:-1], ACTION_SIZE)).copy()

    def __repr__(self) -> str:
        return f"ConstantController({self.name!r})"


class PolicyController:
    """A policy with an SB3-style ``predict(obs, deterministic=...)`` as a :class:`Controller`."""

    def __init__(self, policy: Any, deterministic: bool = True) -> None:
        if not callable(getattr(policy, "predict", None)):
            raise ValueError(f"policy must have a predict(obs, deterministic=...) method, got {type(policy).__name__}")
        self.policy = policy
        self.deterministic = deterministic

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs32 = np.asarray(obs, dtype=np.float32)
        action, _ = self.policy.predict(obs32, deterministic=self.deterministic)
        return np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)


# -------------------------------------------------------------------------------------------------
# LQR hover controller.


def moment_matrix(params: QuadParams) -> np.ndarray:
    """``(3, 4)`` body moments (N m) per squared motor speed (rad/s)^2, in action order, for the layout.

    '+' (front, left, back, right): ``k L (u_l - u_r)``, ``k L (u_b - u_f)``, ``k_tau (u_f + u_b - u_l - u_r)``.
    'x' (M1 front-right, M2 back-right, M3 back-left, M4 front-left, each ``L / sqrt 2`` off both axes; M1,
    M3 counter-clockwise): ``d (u3 + u4 - u1 - u2)``, ``d (u2 + u3 - u1 - u4)``, ``k_tau (u2 + u4 - u1 - u3)``,
    ``d = k L / sqrt 2``.
    """
    k, L, kt = float(params.k_force), float(params.arm_length), float(params.k_torque)
    if params.layout == "plus":
        return np.array([[0.0, k * L, 0.0, -k * L], [-k * L, 0.0, k * L, 0.0], [kt, -kt, kt, -kt]])
    d = k * L / np.sqrt(2.0)
    return np.array([[-d, -d, d, d], [-d, d, d, -d], [-kt, kt, -kt, kt]])


def hover_linearization(params: QuadParams) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``(A, B)`` of the paper state about hover at yaw 0 (model.md sections 2, 3 and 11).

    State, paper order: ``(x, y, z, a, b, c, x', y', z', a', b', c')``. Inputs:
    ``u_i = omega_i^2 - omega_hover^2`` in (rad/s)^2, in action order. ``A`` is ``(12, 12)``, ``B`` is
    ``(12, 4)``. At hover the Euler rates are the body rates and the gyroscopic terms are of second order,
    so the angular rows are the moments per inertia of :func:`moment_matrix`. The motor lag is not in the
    model (the controller is designed for the nominal, instant motors).
    """
    if params.num_vehicles is not None:
        raise ValueError("hover_linearization needs scalar QuadParams; linearise each vehicle")
    m, g, k = params.mass, params.g, params.k_force
    A = np.zeros((12, 12))
    A[0:6, 6:12] = np.eye(6)
    A[6, 4] = g  # x'' = (T/m) sin b
    A[7, 3] = -g  # y'' = -(T/m) sin a cos b
    B = np.zeros((12, 4))
    B[8, :] = k / m  # z'' = (T/m) cos a cos b - g
    B[9:12] = moment_matrix(params) / np.array(params.inertia_diag, dtype=np.float64)[:, None]
    return A, B


#: Bryson's-rule maxima in observation order, in the vehicle's natural units (length ``L``, time
#: ``sqrt(L/g)``): angles (rad), Euler rates (``sqrt(g/L)``), position error (``L``), velocity
#: (``sqrt(g L)``). For the crazyflie: 0.5 rad, 1.97 rad/s, 0.20 m, 1.0 m/s. By dynamic
#: similarity every vehicle gets the same dimensionless loop (up to k_tau/(k L), omega_max).
BRYSON_MAX_OBS_NATURAL: tuple[float, ...] = (0.5,) * 3 + (0.125,) * 3 + (5.0,) * 3 + (1.6,) * 3
#: Bryson's-rule maximum of each normalised input ``(omega_i^2 - omega_hover^2) / omega_hover^2``.
BRYSON_MAX_INPUT: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)


def natural_units(params: QuadParams) -> np.ndarray:
    """``(12,)`` SI size of the natural unit of each observation: 1 rad, sqrt(g/L), L, sqrt(gL)."""
    L, g = float(params.arm_length), float(params.g)
    units = {"euler_rad": 1.0, "euler_rates_rad_s": np.sqrt(g / L), "position_error_m": L}
    units["velocity_m_s"] = np.sqrt(g * L)
    return np.concatenate([np.full(width, units[block]) for block, width in _EULER.blocks])


def default_q_weights(params: QuadParams) -> np.ndarray:
    """Bryson's-rule state weights ``1/max^2`` (observation order, SI units), ``(12,)``."""
    return 1.0 / np.square(np.array(BRYSON_MAX_OBS_NATURAL) * natural_units(params))


def default_r_weights() -> np.ndarray:
    """Bryson's-rule weights ``1/max^2`` of the normalised inputs, ``(4,)``."""
    return 1.0 / np.square(np.array(BRYSON_MAX_INPUT))


def _weight_matrix(weights: np.ndarray, n: int, name: str) -> np.ndarray:
    w = np.asarray(weights, dtype=np.float64)
    if w.shape == (n,):
        w = np.diag(w)
    if w.shape != (n, n) or not np.all(np.isfinite(w)) or not np.allclose(w, w.T):
        raise ValueError(
            f"{name} must be a finite ({n},) diagonal or a symmetric ({n}, {n}) matrix, got shape {w.shape}"
        )
    return w


class LQRController:
    """Hover LQR from the model linearised at hover (yaw 0), computed from :class:`QuadParams`.

    Feedback on the observation: ``omega_i^2 = omega_hover^2 - (K obs)_i``, then the motor
    limits. The design input is ``(omega_i^2 - omega_hover^2) / omega_hover^2``: dimensionless,
    and thrust and moments are exactly linear in it.

    Args:
        params: scalar vehicle parameters (``g > 0``).
        q_weights: state weights, ``(12,)`` diagonal or ``(12, 12)``, observation order, SI
            units; default :func:`default_q_weights` (Bryson's rule in natural units).
        r_weights: weights of the normalised inputs, ``(4,)`` or ``(4, 4)``; default
            :func:`default_r_weights` (one ``omega_hover^2`` of swing per motor).
        dt: control period (s) of a discrete LQR on the zero-order-hold model, or ``None`` for
            a continuous LQR.
        observation: the env's observation mode it reads, ``"euler"`` or ``"rotation_matrix"``
            (see :func:`euler_layout`); ``action_history``: the past actions appended to it (ignored).

    Attributes:
        A, B: continuous model in observation order (``B`` for the normalised input).
        K: ``(4, 12)`` gain from observations to ``omega^2 - omega_hover^2`` in (rad/s)^2.
        closed_loop_eigenvalues: of ``A - B K_n`` (continuous) or ``Ad - Bd K_n`` (discrete).
    """

    def __init__(
        self,
        params: QuadParams,
        q_weights: np.ndarray | None = None,
        r_weights: np.ndarray | None = None,
        dt: float | None = 0.01,
        observation: str = "euler",
        action_history: int = 0,
    ) -> None:
        if dt is not None and not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a period in seconds > 0, or None, got {dt!r}")
        if params.num_vehicles is not None:
            raise ValueError("LQRController needs scalar QuadParams; build one per vehicle type")
        euler_layout(np.zeros(_observation_layouts(observation, action_history)[0].size), observation, action_history)
        self.observation, self.action_history = observation, int(action_history)
        if not float(params.g) > 0:
            raise ValueError(f"LQRController needs params.g > 0 to hover, got g={params.g!r}")
        self.params = params
        self.dt = dt
        self.omega_hover_sq = float(params.omega_hover) ** 2
        A_paper, B_paper = hover_linearization(params)
        perm = list(OBS_FROM_PAPER)
        self.A = A_paper[np.ix_(perm, perm)]
        self.B = B_paper[perm] * self.omega_hover_sq
        q_weights = default_q_weights(params) if q_weights is None else q_weights
        r_weights = default_r_weights() if r_weights is None else r_weights
        self.Q = _weight_matrix(q_weights, OBS_SIZE, "q_weights")
        self.R = _weight_matrix(r_weights, ACTION_SIZE, "r_weights")
        if dt is None:
            P = scipy.linalg.solve_continuous_are(self.A, self.B, self.Q, self.R)
            K_n = np.linalg.solve(self.R, self.B.T @ P)
            self.closed_loop_eigenvalues = np.linalg.eigvals(self.A - self.B @ K_n)
        else:
            n, m = self.B.shape
            block = np.zeros((n + m, n + m))
            block[:n, :n], block[:n, n:] = self.A, self.B
            zoh = scipy.linalg.expm(block * dt)
            Ad, Bd = zoh[:n, :n], zoh[:n, n:]
            P = scipy.linalg.solve_discrete_are(Ad, Bd, self.Q, self.R)
            K_n = np.linalg.solve(self.R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)
            self.closed_loop_eigenvalues = np.linalg.eigvals(Ad - Bd @ K_n)
        self.K = K_n * self.omega_hover_sq

    def motor_speeds(self, obs: np.ndarray) -> np.ndarray:
        """Motor speeds (rad/s) ``(..., 4)`` within the motor limits, for observations of its mode."""
        obs = euler_layout(obs, self.observation, self.action_history)
        obs[..., _YAW] = wrap_angle(obs[..., _YAW])  # yaw error to (-pi, pi]
        omega_sq = self.omega_hover_sq - obs @ self.K.T
        lo, hi = float(self.params.omega_min), float(self.params.omega_max)
        return np.sqrt(np.clip(omega_sq, lo * lo, hi * hi))

    def action(self, obs: np.ndarray) -> np.ndarray:
        """Env actions ``(..., 4)`` float32 in [-1, 1] for observations ``(..., 12)``."""
        return action_from_motor_speeds(self.motor_speeds(obs), self.params)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.action(obs)

    def __repr__(self) -> str:
        mode = "continuous" if self.dt is None else f"dt={self.dt}"
        return f"LQRController({self.params.source or 'QuadParams'}, {mode})"


#: Bryson's-rule maximum of the integral of each position error, in natural units ``L sqrt(L/g)``.
BRYSON_MAX_INTEGRAL_NATURAL: float = 5.0 * 2.0 * 14.6
#: Time constant (s) that stands for instant motors in the design (the prediction then equals the command).
INSTANT_TAU_S: float = 1e-4
#: Bound on each integral of the position error (m s): anti-windup while far from the target.
INTEGRAL_LIMIT_M_S: float = 3.0


class LagLQRController:
    """Hover LQR designed on the nominal model *with* its first-order motor lag, plus integral action.

    The design model is the hover linearisation of :func:`hover_linearization` augmented with one motor state
    per motor, ``s_i = (omega_i^2 - omega_hover^2) / omega_hover^2``, that follows its command with
    ``ds/dt = (s_cmd - s) / tau_design``, and (``integral=True``) with the integral of the position error,
    discretised exactly (zero-order hold of the control period; the integral by one forward step). The
    controller cannot observe the motor speeds: it predicts them from its own past commands with the nominal
    model's asymmetric first-order lag, exactly as the motors respond to a held command
    (``omega <- cmd + (omega - cmd) exp(-dt / tau)``, ``tau`` = ``motor_tau_up_s`` when speeding up, else
    ``motor_tau_down_s``), starting at the nominal hover speed at each episode. It knows nothing of
    randomised vehicles or disturbances; the integral removes the steady offset they cause.

    The controller is stateful: :meth:`reset` starts ``n`` episodes, then every call takes all ``n`` rows.

    Args:
        params: scalar nominal parameters; with instant motors (no lag) this is the LQR with integral action.
        q_weights, r_weights: as :class:`LQRController` (observation order, 12 and 4 values).
        dt: control period (s).
        tau_design_s: the one time constant of the linear design (default: ``motor_tau_down_s``, the slower).
        integral: add integral action on the three position errors.
        observation, action_history: the env's observation mode and appended action count.
    """

    stateful = True

    def __init__(
        self,
        params: QuadParams,
        q_weights: np.ndarray | None = None,
        r_weights: np.ndarray | None = None,
        dt: float = 0.01,
        tau_design_s: float | None = None,
        integral: bool = True,
        observation: str = "euler",
        action_history: int = 0,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a period in seconds > 0, got {dt!r}")
        if params.num_vehicles is not None:
            raise ValueError("LagLQRController needs scalar QuadParams; build one per vehicle type")
        self.base = LQRController(params, q_weights, r_weights, dt, observation, action_history)
        self.params, self.dt, self.integral = params, float(dt), bool(integral)
        self.observation, self.action_history = observation, int(action_history)
        tau_up, tau_down = float(params.motor_tau_up_s), float(params.motor_tau_down_s)
        if not tau_up > 0:  # instant motors: a motor state that follows its command at once
            tau_up = tau_down = INSTANT_TAU_S
        self.tau_design_s = tau_down if tau_design_s is None else float(tau_design_s)
        self.decay_up, self.decay_down = np.exp(-self.dt / tau_up), np.exp(-self.dt / tau_down)
        decay_design = np.exp(-self.dt / self.tau_design_s)
        self.equalise_up = (1.0 - decay_design) / (1.0 - self.decay_up)
        self.equalise_down = (1.0 - decay_design) / (1.0 - self.decay_down)
        self.omega_hover = float(params.omega_hover)
        A, B = self.base.A, self.base.B  # observation order, normalised input
        n_i = 3 if self.integral else 0
        n = 12 + 4 + n_i
        Ac = np.zeros((16, 16))
        Ac[:12, :12], Ac[:12, 12:16] = A, B
        Ac[12:16, 12:16] = -np.eye(4) / self.tau_design_s
        Bc = np.zeros((16, 4))
        Bc[12:16] = np.eye(4) / self.tau_design_s
        block = np.zeros((20, 20))
        block[:16, :16], block[:16, 16:] = Ac, Bc
        zoh = scipy.linalg.expm(block * self.dt)
        Ad, Bd = np.eye(n), np.zeros((n, 4))
        Ad[:16, :16], Bd[:16] = zoh[:16, :16], zoh[:16, 16:]
        if self.integral:
            Ad[16:19, _POSITION_ERROR] = self.dt * np.eye(3)  # z <- z + dt (p - p*)
        q_int = (
            1.0
            / (
                BRYSON_MAX_INTEGRAL_NATURAL
                * float(params.arm_length)
                * np.sqrt(float(params.arm_length) / float(params.g))
            )
            ** 2
        )
        Q = np.zeros((n, n))
        Q[:12, :12] = self.base.Q
        Q[12:16, 12:16] = 1e-6 * np.eye(4)
        Q[16:, 16:] = q_int * np.eye(n_i)
        P = scipy.linalg.solve_discrete_are(Ad, Bd, Q, self.base.R)
        self.K = np.linalg.solve(self.base.R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)  #: (4, n), normalised input
        self.closed_loop_eigenvalues = np.linalg.eigvals(Ad - Bd @ self.K)
        self.omega_est: np.ndarray | None = None  #: (n, 4) predicted motor speeds (rad/s)
        self.integral_m_s: np.ndarray | None = None  #: (n, 3) integral of the position error (m s)

    def reset(self, n: int) -> None:
        """Start ``n`` episodes: motors predicted at the nominal hover speed, integrals at zero."""
        self.omega_est = np.full((n, 4), self.omega_hover)
        self.integral_m_s = np.zeros((n, 3))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = euler_layout(obs, self.observation, self.action_history)
        single = x.ndim == 1
        x = np.atleast_2d(x)
        if self.omega_est is None or self.omega_est.shape[0] != x.shape[0]:
            self.reset(x.shape[0])
        x[:, _YAW] = wrap_angle(x[:, _YAW])
        s = self.omega_est**2 / self.omega_hover**2 - 1.0
        parts = [x, s] + ([self.integral_m_s] if self.integral else [])
        s_cmd = -np.concatenate(parts, axis=1) @ self.K.T
        lo, hi = float(self.params.omega_min), float(self.params.omega_max)
        omega_cmd = self.omega_hover * np.sqrt(
            np.clip(1.0 + s_cmd, (lo / self.omega_hover) ** 2, (hi / self.omega_hover) ** 2)
        )
        # Lag equalisation: command what makes the predicted motor reach the design model's next speed, so
        # the asymmetric motors respond like the symmetric design lag (clipped at the motor limits).
        rising = omega_cmd > self.omega_est
        gain = np.where(rising, self.equalise_up, self.equalise_down)
        omega_cmd = np.clip(self.omega_est + (omega_cmd - self.omega_est) * gain, lo, hi)
        action = action_from_motor_speeds(omega_cmd, self.params)
        applied = motor_speeds_from_action(action, self.params)  # what the env commands from the float32 action
        decay = np.where(applied > self.omega_est, self.decay_up, self.decay_down)
        self.omega_est = applied + (self.omega_est - applied) * decay
        if self.integral:
            self.integral_m_s = np.clip(
                self.integral_m_s + self.dt * x[:, _POSITION_ERROR], -INTEGRAL_LIMIT_M_S, INTEGRAL_LIMIT_M_S
            )
        return action[0] if single else action

    def __repr__(self) -> str:
        return f"LagLQRController({self.params.source or 'QuadParams'}, integral={self.integral})"
