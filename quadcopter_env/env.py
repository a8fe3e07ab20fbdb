"""``Quadcopter-v0``: hover a quadcopter at a target point, on the exact analytic model."""

from __future__ import annotations

import dataclasses
import math
import numbers
import sys
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from quadcopter_env import actuators
from quadcopter_env._checks import positive_integer, real_number
from quadcopter_env.layout import (
    C_MAX_STEPS,
    C_TASK,
    CONSTANTS,
    P_IXX,
    P_IYY,
    P_IZZ,
    W_OMEGA,
    W_TERMS,
    Layout,
    observation_low,
    vehicle_width,
)
from quadcopter_env.params import COLUMNS, FIELDS, QuadParams, resolve_params
from quadcopter_env.realism import KEYWORDS as REALISM_KEYWORDS
from quadcopter_env.realism import V_DIST, V_HOVER_ACTION, V_MOTOR, V_OMEGA_HOVER, RealismSettings
from quadcopter_env.registration import TASKS
from quadcopter_env.rotations import (
    body_rates_from_euler_rates_s,
    euler_from_quat_s,
    quat_from_euler_s,
)
from quadcopter_env.simulator import compiled_entry, compose, next_double_address
from quadcopter_env.tasks import (
    REWARD_TERMS,
    TERMINATION_REASONS,
    HoverTask,
    RewardWeights,
    hover_action,
    termination_reason,
)

#: Longest RK4 step (s) the accuracy study allows: 4 steps per 10 ms control period are the fewest that keep
#: every control step of the crazyflie within 1e-6 of a DOP853 reference (worst 5.2e-7 at 4, 1.6e-6 at 3, on
#: trajectories tumbling up to 25 rad/s before the tilt limit; benchmarks/substep_error.py measures it).
#: The substep count follows ``control_hz`` so that no RK4 step is longer.
MAX_RK4_STEP_S = 0.0025
#: RK4 steps per control period at the default 100 Hz: ``substeps_for(100.0)``.
DEFAULT_SUBSTEPS = 4

RESET_OPTIONS = ("position", "velocity", "euler", "euler_rates", "body_rates")


@dataclasses.dataclass(frozen=True, eq=False)
class EnvSettings:
    """Everything that fixes the simulation of one ``Quadcopter-v0``, validated once at construction.

    The single and the vector env both build one; fields of ``params`` may be ``(N,)`` arrays in the
    vector env.
    """

    params: QuadParams
    control_hz: float = 100.0
    substeps: int | None = None  #: None: the fewest that keep RK4 steps within MAX_RK4_STEP_S
    episode_seconds: float = 10.0
    task: HoverTask = dataclasses.field(default_factory=HoverTask)
    reward_weights: RewardWeights = dataclasses.field(default_factory=RewardWeights)
    allow_coarse_rk4: bool = False  #: accept explicit substeps whose RK4 step exceeds MAX_RK4_STEP_S
    realism: RealismSettings = dataclasses.field(default_factory=RealismSettings)

    def __post_init__(self) -> None:
        self.params.check_can_lift()
        control_hz = real_number("control_hz", self.control_hz, unit="Hz", positive=True)
        object.__setattr__(self, "control_hz", control_hz)
        if not isinstance(self.allow_coarse_rk4, (bool, np.bool_)):
            raise ValueError(f"allow_coarse_rk4 must be True or False, got {self.allow_coarse_rk4!r}")
        object.__setattr__(self, "substeps", check_substeps(control_hz, self.substeps, bool(self.allow_coarse_rk4)))
        seconds = real_number("episode_seconds", self.episode_seconds, unit="s", positive=True)
        if seconds * control_hz < 1:
            raise ValueError(f"episode_seconds must last at least one control step (1/control_hz), got {seconds!r}")
        object.__setattr__(self, "episode_seconds", seconds)
        if self.realism.observation == "euler" and self.task.max_tilt_rad >= math.pi / 2:
            raise ValueError(
                f"max_tilt_rad must lie in (0, pi/2) with the Euler observation (gimbal lock at pi/2), got "
                f"{self.task.max_tilt_rad!r}: observation='rotation_matrix' allows up to pi (no tilt termination)"
            )

    @classmethod
    def from_kwargs(
        cls,
        model: str | Path | QuadParams = "crazyflie",
        control_hz: float = 100.0,
        substeps: int | None = None,
        episode_seconds: float = 10.0,
        reward_weights: RewardWeights | Mapping[str, float] | None = None,
        allow_coarse_rk4: bool = False,
        task: str = "hover",
        **task_kwargs: Any,
    ) -> EnvSettings:
        """Build settings from the env's constructor keywords (``task`` names a registered task, its keywords
        go to its settings class, :class:`HoverTask` by default; realism keywords to
        :class:`~quadcopter_env.realism.RealismSettings`)."""
        if not isinstance(task, str) or task not in TASKS:
            raise ValueError(f"task must be one of {', '.join(map(repr, TASKS))}, got {task!r}")
        component = TASKS[task]
        realism = {key: task_kwargs.pop(key) for key in REALISM_KEYWORDS if key in task_kwargs}
        fields = {f.name for f in dataclasses.fields(component.SETTINGS)}
        unknown = sorted(set(task_kwargs) - fields)
        if unknown:
            known = ", ".join(
                [
                    "model",
                    "control_hz",
                    "substeps",
                    "episode_seconds",
                    "reward_weights",
                    "allow_coarse_rk4",
                    "task",
                    *sorted(fields),
                    *REALISM_KEYWORDS,
                ]
            )
            raise TypeError(f"unknown Quadcopter-v0 keyword(s) {unknown}; known keywords: {known}, render_mode")
        return cls(
            params=resolve_params(model),
            control_hz=control_hz,
            substeps=substeps,
            episode_seconds=episode_seconds,
            task=component.SETTINGS(**task_kwargs),
            reward_weights=component.WEIGHTS.from_any(reward_weights),
            allow_coarse_rk4=allow_coarse_rk4,
            realism=RealismSettings.from_kwargs(**realism),
        )

    @property
    def dt(self) -> float:
        """Control period (s)."""
        return 1.0 / self.control_hz

    @property
    def max_steps(self) -> int:
        """Control steps after which an episode is truncated."""
        return max(1, round(self.episode_seconds * self.control_hz))

    @property
    def task_component(self) -> types.ModuleType:
        """The task's compiled component: the module of the task's settings class (:mod:`quadcopter_env.tasks`)."""
        return sys.modules[type(self.task).__module__]

    @property
    def actuator_component(self) -> types.ModuleType:
        """The actuator's compiled component (:mod:`quadcopter_env.actuators`: motor speeds)."""
        return actuators

    def constants(self, max_steps: int) -> np.ndarray:
        """The kernels' constants row (:data:`~quadcopter_env.layout.CONSTANTS`, then the task's and the
        actuator's rows), with the nominal model of vehicle 0 and the step budget ``max_steps``."""
        task = self.task_component
        row = CONSTANTS.pack(
            np.zeros(C_TASK + task.ROW_SIZE + self.actuator_component.ROW_SIZE),
            h_s=self.dt / self.substeps,
            substeps=self.substeps,
            max_steps=max_steps,
            options=self.realism.options_array(self.params, self.dt),
            params=self.params.as_array()[0],
        )
        row[C_TASK : C_TASK + task.ROW_SIZE] = task.row(self.task, self.reward_weights)
        return row

    def vehicle_rows(self, n: int) -> np.ndarray:
        """The ``(n, W)`` vehicle rows of the kernels (``V_*`` columns) for the nominal model, motors at hover."""
        p, r = self.params, self.realism
        width = vehicle_width(
            r.measurement_size, r.observation_delay_steps, r.action_history, self.task_component.STATE_SIZE,
            self.actuator_component.STATE_SIZE,
        )  # fmt: skip
        rows = np.zeros((n, width))
        rows[:, : len(COLUMNS)] = p.as_array(n)
        rows[:, V_HOVER_ACTION] = hover_action(p.omega_hover, p.omega_min, p.omega_max)
        rows[:, V_OMEGA_HOVER] = p.omega_hover
        rows[:, V_MOTOR : V_MOTOR + 4] = rows[:, V_OMEGA_HOVER, None]
        return rows

    @property
    def observation_layout(self) -> Layout:
        """The observation's blocks (:func:`quadcopter_env.layout.observation_layout`) with the task's."""
        return self.realism.observation_layout_with(self.task_component.OBSERVATION)

    @property
    def obs_size(self) -> int:
        """Length of one observation."""
        return self.observation_layout.size

    def start_state(self, rng: np.random.Generator, options: Mapping[str, Any] | None) -> np.ndarray:
        """A start state: drawn from the task's start distribution, then overridden by ``reset`` options.

        The draw always happens, so the generator advances the same way with or without options.
        """
        x = self.task.sample_start(rng)
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"reset options must be a dict (keys: {', '.join(RESET_OPTIONS)}), got {options!r}")
        if not options:
            return x
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; known options: {', '.join(RESET_OPTIONS)}")
        if "euler_rates" in options and "body_rates" in options:
            raise ValueError("reset options: give euler_rates or body_rates, not both")
        values = {name: _vector3(options[name], name) for name in RESET_OPTIONS if name in options}
        if "position" in values:
            x[0:3] = values["position"]
        if "velocity" in values:
            x[3:6] = values["velocity"]
        if "euler" in values:
            euler = values["euler"]
            if abs(euler[1]) >= math.pi / 2:
                raise ValueError(f"reset option euler: pitch b must lie in (-pi/2, pi/2), got {euler[1]!r}")
            x[6:10] = quat_from_euler_s(euler[0], euler[1], euler[2])
        else:  # keep the drawn quaternion bit for bit; its angles only serve the Euler-rate map
            euler = np.array(euler_from_quat_s(x[6], x[7], x[8], x[9]))
        if "body_rates" in values:
            x[10:13] = values["body_rates"]
        if "euler_rates" in values:
            x[10:13] = body_rates_from_euler_rates_s(*euler, *values["euler_rates"])
        reason = str(termination_reason(x, self.task))
        if reason:
            given = ", ".join(f"{name}={options[name]!r}" for name in RESET_OPTIONS if name in options)
            raise ValueError(
                f"reset options {given} give a start state that is already terminated ({reason}): "
                "start inside the flight volume, above the ground and within max_tilt_rad"
            )
        return x


def substeps_for(control_hz: float) -> int:
    """The fewest RK4 steps per control period that keep each within :data:`MAX_RK4_STEP_S`."""
    return max(1, math.ceil(1.0 / (control_hz * MAX_RK4_STEP_S) - 1e-9))


def check_substeps(control_hz: float, substeps: Any, allow_coarse_rk4: bool = False) -> int:
    """The substep count: :func:`substeps_for` when None; an explicit count only if its RK4 step is allowed.

    ``allow_coarse_rk4=True`` takes any positive count, for a comparison at a given step (such as one RK4 step
    per 10 ms control step); the integration error is then larger than the accuracy study allows.
    """
    if substeps is None:
        return substeps_for(control_hz)
    n = positive_integer("substeps", substeps)
    h_s = 1.0 / control_hz / n
    if h_s > MAX_RK4_STEP_S * (1.0 + 1e-9) and not allow_coarse_rk4:
        raise ValueError(
            f"substeps={n} at control_hz={control_hz:g} makes RK4 steps of {h_s * 1e3:.4g} ms, longer than the "
            f"{MAX_RK4_STEP_S * 1e3:g} ms the accuracy study allows (benchmarks/substep_error.py): use "
            f"substeps>={substeps_for(control_hz)} or leave substeps out, or pass allow_coarse_rk4=True to "
            "accept the larger error"
        )
    return n


def _vector3(value: Any, name: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = np.full(0, np.nan)
    if array.shape != (3,) or not np.all(np.isfinite(array)) or _not_real(value):
        raise ValueError(f"reset option {name} must be 3 finite numbers, got {value!r}")
    return array


def _not_real(value: Any) -> bool:
    """Whether ``value`` holds booleans, complex numbers or strings (which numpy would convert)."""
    return np.asarray(value).dtype.kind not in "fiu"


def _max_episode_steps_of_make() -> int | None:
    """``max_episode_steps=K`` of the ``gym.make`` call now setting the env's spec, or None.

    ``gym.make`` keeps K to itself: it wraps a ``TimeLimit`` outside the env and hands the env a spec
    without it. The env truncates itself after ``episode_seconds``, so a K longer than that would be cut
    short while ``env.spec`` claimed K. ``make`` sets the spec from its own frame (two up from here: the
    spec setter, then ``make``), so K is read there; from any other caller the env keeps its own budget.
    """
    frame = sys._getframe(2)
    if frame.f_code is not gym.envs.registration.make.__code__:
        return None
    given = frame.f_locals.get("max_episode_steps")
    if isinstance(given, numbers.Integral) and not isinstance(given, bool) and given > 0:
        return int(given)
    return None  # None, or -1 (no TimeLimit): the env's own budget


def check_action_shape(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The action as an array of ``shape``, or a ``ValueError`` saying what is wrong with it."""
    try:
        if _not_real(action):
            raise ValueError(f"action must be real numbers (not bool, complex or text), got {action!r}")
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        message = str(err) if str(err).startswith("action must") else f"action must be numbers of shape {shape}"
        raise ValueError(message if "got" in message else f"{message}, got {action!r}") from err
    if array.shape != shape:
        raise ValueError(f"action must have shape {shape} (front, left, back, right), got shape {array.shape}")
    return array


def kernel_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` itself if it is a float32 or float64 array of ``shape`` (any strides: the compiled steps read
    it as it is and never write it), else a new float64 array of it, or a ``ValueError`` saying why not."""
    if type(action) is np.ndarray and action.shape == shape and (action.dtype == _F32 or action.dtype == _F64):
        return action
    return check_action_shape(action, shape)


def any_strides_example(shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """An array of ``shape`` and ``dtype`` that Numba types with any layout (``A``), to compile a step for."""
    return np.empty((*shape[:-1], 2 * shape[-1]), dtype=dtype)[..., ::2]


class QuadcopterEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    A '+'-layout quadcopter (motors front, left, back, right) must fly to and hover at a target point
    1 m above the origin with yaw 0. The model is the exact analytic rigid-body model of the paper
    "quadcopter package" (dinay-kingkiller), corrected: thrust ``k w^2`` per motor along the body z axis,
    roll/pitch moments ``k L (w_l^2 - w_r^2)``, ``k L (w_b^2 - w_f^2)``, yaw moment
    ``k_tau (w_f^2 + w_b^2 - w_l^2 - w_r^2)``, gravity along ``-n_z``, point-mass inertia. It is integrated
    with classical RK4 on a 13-value quaternion state (no gimbal lock) with ``substeps`` steps per control
    period, motor speeds held constant over the period; the substep count follows ``control_hz`` so that no
    RK4 step exceeds :data:`MAX_RK4_STEP_S` (2.5 ms, the accuracy study of benchmarks/substep_error.py).
    There is no noise, drag or ground contact.

    Frames: N is inertial with z up; C is the body with ``c_x`` to the front motor, ``c_y`` to the left
    motor, ``c_z`` the thrust axis. Euler angles are the paper's roll ``a`` about x, then pitch ``b`` about
    the new y, then yaw ``c`` about the new z (intrinsic X-Y'-Z'', not aerospace Z-Y-X).

    ## Action Space

    ``Box(-1, 1, (4,), float32)``: motor speed commands mapped affinely to ``[omega_min, omega_max]`` of the
    model (rad/s). Values outside [-1, 1] are clipped. A NaN/inf, a wrongly shaped action, or one of
    booleans, complex numbers or text raises ``ValueError``. For the default ``crazyflie`` model the hover
    action is 1/3 on every motor.

    | Num | Action         | Unit of the mapped value | Min         | Max         |
    |-----|----------------|--------------------------|-------------|-------------|
    | 0   | front motor    | rad/s                    | omega_min   | omega_max   |
    | 1   | left motor     | rad/s                    | omega_min   | omega_max   |
    | 2   | back motor     | rad/s                    | omega_min   | omega_max   |
    | 3   | right motor    | rad/s                    | omega_min   | omega_max   |

    Front and back rotors spin clockwise seen from above, left and right counter-clockwise.

    ## Observation Space

    ``Box(float32, (12,))``, the paper's 12-value state relative to the target:

    | Num | Observation                    | Unit  | Frame | Min    | Max   |
    |-----|--------------------------------|-------|-------|--------|-------|
    | 0   | roll ``a``                     | rad   | -     | -pi    | pi    |
    | 1   | pitch ``b``                    | rad   | -     | -pi/2  | pi/2  |
    | 2   | yaw ``c``                      | rad   | -     | -pi    | pi    |
    | 3   | roll rate ``a_dot``            | rad/s | -     | -inf   | inf   |
    | 4   | pitch rate ``b_dot``           | rad/s | -     | -inf   | inf   |
    | 5   | yaw rate ``c_dot``             | rad/s | -     | -inf   | inf   |
    | 6   | ``x - x*``                     | m     | N     | -inf   | inf   |
    | 7   | ``y - y*``                     | m     | N     | -inf   | inf   |
    | 8   | ``z - z*``                     | m     | N     | -inf   | inf   |
    | 9   | ``vx``                         | m/s   | N     | -inf   | inf   |
    | 10  | ``vy``                         | m/s   | N     | -inf   | inf   |
    | 11  | ``vz``                         | m/s   | N     | -inf   | inf   |

    Euler rates are ``J^-1 w_C``; termination at ``max_tilt_rad < pi/2`` keeps ``|b|`` away from gimbal lock.

    ``observation="rotation_matrix"`` (18 entries: no gimbal lock, so tilts up to pi can be flown) and
    ``observation="imu"`` (12 entries: what the vehicle's ICM-20948 measures, through its noise and int16
    registers, :mod:`quadcopter_env.sensors`) replace the attitude entries; position error and velocity stay
    the last six entries of every mode:

    | Num (rotation_matrix) | Observation                                   | Unit  | Frame  |
    |-----------------------|-----------------------------------------------|-------|--------|
    | 0-8                   | ``R_NC`` row-major: ``R_00, R_01, ..., R_22`` | -     | N <- C |
    | 9-11                  | body rates ``w_C`` (x, y, z)                  | rad/s | C      |
    | 12-14                 | ``x - x*``, ``y - y*``, ``z - z*``            | m     | N      |
    | 15-17                 | ``vx``, ``vy``, ``vz``                        | m/s   | N      |

    | Num (imu) | Observation                                                     | Unit  | Frame |
    |-----------|-----------------------------------------------------------------|-------|-------|
    | 0-2       | accelerometer: specific force ``(0, 0, T/m) + R_NC^T F_dist / m`` | m/s^2 | C     |
    | 3-5       | gyroscope: body rates ``w_C``                                   | rad/s | C     |
    | 6-8       | ``x - x*``, ``y - y*``, ``z - z*``                              | m     | N     |
    | 9-11      | ``vx``, ``vy``, ``vz``                                          | m/s   | N     |

    The realism keywords extend it, in this order: the measurement of ``observation`` (12 or 18 entries),
    then with ``position_error_integral=b`` three entries, then with ``action_history=K`` the last K actions
    (4 K entries, oldest first):

    | Num          | Observation                                              | Unit | Frame | Min | Max |
    |--------------|----------------------------------------------------------|------|-------|-----|-----|
    | M, M+1, M+2  | ``sum dt (x - x*)``, ``... (y - y*)``, ``... (z - z*)``  | m s  | N     | -b  | b   |

    (M = 12, or 18 with ``"rotation_matrix"``.) Each entry adds the position error the policy observes
    (after noise and delay, as in the measurement) times the control period at every step, clipped to
    ``+-b`` (anti-windup); it is 0 in the first observation of every episode. A vehicle's firmware computes
    the same sum from its state estimate.

    ## Rewards

    The reward is the sum of named, weighted terms (weights from ``reward_weights``; each term is also in
    ``info["reward_<name>"]``):

    | Term        | Value per step                                        | Default weight |
    |-------------|-------------------------------------------------------|----------------|
    | alive       | ``+w`` while not terminated                           | 1.5            |
    | position    | ``-w min(|p - p*|, 1)`` (m)                           | 1.0            |
    | velocity    | ``-w min(|v|, 2)`` (m/s)                              | 0.06           |
    | attitude    | ``-w tilt`` (rad, c_z against n_z)                    | 0.1            |
    | yaw         | ``-w min(|c|, 1)`` (rad)                              | 0.1            |
    | body_rate   | ``-w min(|w_C|, 5)`` (rad/s)                          | 0.02           |
    | effort      | ``-w min(|action - hover_action|^2, 1)``              | 0.01           |
    | crash       | ``-w`` on the terminating step                        | 10.0           |

    Surviving always pays: with the default weights the penalties of a step sum to at most 1.43 while flying
    (the caps bound them; the tilt is below ``max_tilt_rad``), less than the alive bonus, so every step alive
    earns at least 0.07 and the step a crash ends at most -10. The return rises with every step survived and,
    at equal length, the closer the vehicle holds the target. The caps lie beyond the start distribution.

    ## Starting State

    Position ``target_N`` + uniform ``+-start_position_m`` per axis (default 0.5 m), roll and pitch uniform
    in ``+-0.35`` rad, yaw ``+-0.5`` rad (``start_euler_rad``), velocity ``+-0.5`` m/s per axis
    (``start_velocity_m_s``), body rates ``+-1`` rad/s per axis (``start_body_rate_rad_s``), all from the
    seeded generator. ``reset(options=...)`` sets any of ``position`` (m, N), ``velocity`` (m/s, N),
    ``euler`` (rad), and ``euler_rates`` (rad/s) or ``body_rates`` (rad/s, C) exactly; the rest is drawn. A
    start state that would already terminate raises ``ValueError`` naming the reason. ``step`` before the
    first ``reset`` raises: through ``gym.make`` Gymnasium's ``OrderEnforcing`` wrapper raises
    ``gymnasium.error.ResetNeeded``; the bare class raises ``RuntimeError``.

    ## Episode End

    ### Termination (the physics failed)
    1. The centre of mass is at or below ``ground_z_m`` (default 0 m): the vehicle hit the ground.
    2. Any position axis is further than ``flight_half_width_m`` (default 2 m) from the target.
    3. The tilt exceeds ``max_tilt_rad`` (default 1.0 rad).
    4. The state is not finite.

    ``info["termination"]`` names the reason (``""`` while flying).

    ### Truncation (time only)
    After ``episode_seconds`` (default 10 s, i.e. 1000 steps at 100 Hz); ``env.spec.max_episode_steps``
    shows this budget in steps. ``gym.make(..., max_episode_steps=K)`` makes every episode K steps long
    instead, shorter or longer (the env takes K from ``make`` and ``make``'s ``TimeLimit`` agrees with it),
    as ``gym.make_vec(..., max_episode_steps=K)`` does for the vector env.

    ## Information

    ``info`` holds ``reward_<term>`` for each term, ``state`` (the true 13-value state
    ``p_N, v_N, q_NC [w x y z], w_C``, float64) and ``motor_speeds_rad_s`` (the applied speeds, float64).

    ## Arguments

    | Keyword                 | Default              | Meaning                                               |
    |-------------------------|----------------------|-------------------------------------------------------|
    | model                   | ``"crazyflie"``      | preset (``"crazyflie"``, ``"seed"``, ``"cf2x"``), YAML |
    |                         |                      | path, or QuadParams                                   |
    | control_hz              | 100.0                | control rate (Hz)                                     |
    | substeps                | None (4 at 100 Hz)   | RK4 steps per control period; None: the fewest within |
    |                         |                      | MAX_RK4_STEP_S; more may be given, fewer are refused  |
    | allow_coarse_rk4        | False                | True: accept fewer substeps (larger error), e.g. one  |
    |                         |                      | RK4 step per control step for a comparison            |
    | episode_seconds         | 10.0                 | episode length before truncation (s)                  |
    | task                    | ``"hover"``          | a registered task (docs/extending.md); its keywords follow |
    | target_N                | (0, 0, 1)            | target position (m, N)                                |
    | max_tilt_rad            | 1.0                  | tilt that terminates (rad), in (0, pi/2); up to pi    |
    |                         |                      | (never) with a non-Euler observation                  |
    | flight_half_width_m     | 2.0                  | flight volume half width around the target (m), scalar or 3 |
    | ground_z_m              | 0.0                  | ground height (m)                                     |
    | start_position_m        | 0.5                  | start position range (m), scalar or 3                 |
    | start_euler_rad         | (0.35, 0.35, 0.5)    | start roll, pitch, yaw range (rad)                    |
    | start_velocity_m_s      | 0.5                  | start velocity range (m/s), scalar or 3               |
    | start_body_rate_rad_s   | 1.0                  | start body-rate range (rad/s), scalar or 3            |
    | reward_weights          | see Rewards          | mapping of term name to weight, or ``RewardWeights``  |
    | render_mode             | None                 | None; ``"rgb_array"``: ``render()`` returns an RGB frame; |
    |                         |                      | ``"human"``: a pygame window shows every step         |
    | disturbance             | None                 | None, ``"l2f"``, mapping: constant force, torque, OU gust |
    | observation             | ``"euler"``          | ``"euler"`` (12), ``"rotation_matrix"`` (18) or ``"imu"`` (12) |
    | action_history          | 0                    | the last K actions appended to the observation, oldest first |
    | position_error_integral | None                 | None, or b > 0 (m s): the observed position error's   |
    |                         |                      | integral appended, each axis clipped to +-b           |
    | observation_noise       | None                 | None, ``"l2f"`` or a mapping of Gaussian sigmas per component |
    | observation_delay_steps | 0                    | the policy sees the measurement of k control steps ago |
    | randomize               | None                 | None, ``"cf2x"``, mapping name -> (low, high) |
    | imu                     | ±2000 dps, ±8 g      | ``SensorConfig`` of the ``"imu"`` observation          |

    The realism keywords (docs/model.md section 11, :mod:`quadcopter_env.realism`) are off by default. With
    ``model="cf2x"`` (X layout) the actions are the Bitcraze motors M1 front-right, M2 back-right, M3
    back-left, M4 front-left. With them, ``info`` also holds ``disturbance`` (force N, frame N; torque N m,
    frame C) and ``episode_params`` (the drawn model, ``params.COLUMNS`` order); ``state`` stays the truth.

    Unknown keywords and bad values raise at construction, naming the keyword; numbers must be real numbers
    (not text or booleans), counts integers.

    ## Version History

    - v0: initial version.
    - v0, later: the native vector env's default autoreset mode is Gymnasium's default ``NEXT_STEP`` (was
      ``SAME_STEP``; the SB3 adapter asks for ``SAME_STEP`` itself, so training is unchanged) and
      ``DISABLED`` is supported; ``max_episode_steps`` given to ``gym.make`` or ``gym.make_vec`` sets the
      episode length. ``substeps`` defaults to the fewest within :data:`MAX_RK4_STEP_S` for the
      ``control_hz`` given (4 at the default 100 Hz, so the default physics is bit for bit unchanged).
    - v0, later: realism options as keywords (``disturbance``, ``observation``, ``action_history``,
      ``observation_noise``, ``observation_delay_steps``, ``randomize``, ``imu``) and the ``cf2x`` preset, all
      off by default: the default trajectories are bit for bit unchanged (tests/test_regression.py).
    - v0, later, reward revision: alive bonus 0.6 -> 1.5 and every penalty quantity capped (distance 1 m, speed
      2 m/s, yaw 1 rad, body rate 5 rad/s, effort 1), so that every step alive earns more than a crash. Under
      the first weights (unbounded penalties) an agent more than 0.6 m from the target earned more by
      crashing at once than by flying on. Same terms, info keys, spaces and dynamics.
    - v0, later: in the native vector env, ``infos["termination"]`` of a step that reports no reason (all
      ``""``) is one read-only array shared by such steps, as the masks of one step are one read-only array.
    - v0, later: the realism option ``position_error_integral`` (the clipped integral of the observed position
      error, 3 entries after the measurement, before the action history), off by default: the default
      trajectories and every existing option's observations are bit for bit unchanged.
    - v0, later: in the native vector env, the all-True info mask is one read-only array shared by every step
      (it was one per step).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self.settings = EnvSettings.from_kwargs(**kwargs)
        self.settings.realism.check_params(self.settings.params)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": self.settings.control_hz}
        self._window: Any = None
        if render_mode == "human":
            from quadcopter_env.render import HumanWindow

            self._window = HumanWindow(self.settings.control_hz)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.observation_space = observation_space(self.settings.realism, self.settings.task_component.OBSERVATION)

        s = self.settings
        self._kernels = compose(s.task_component, s.actuator_component)
        self._constants = s.constants(s.max_steps)
        self._vehicle = s.vehicle_rows(1)
        self._x = np.zeros((1, 13))
        self._work = np.zeros(W_TERMS + s.task_component.NUM_TERMS)  # W_* columns, then the reward terms
        self._obs_size = s.obs_size
        self._set_max_steps(s.max_steps)
        task = s.task_component
        self._reasons = task.TERMINATION_REASONS
        # The reward terms' info keys of a task other than hover (whose info step() spells out), else None.
        keys = tuple(f"reward_{name}" for name in task.REWARD_TERMS)
        self._term_keys = None if keys == _INFO_KEYS[: len(keys)] and task.NUM_TERMS == 8 else keys
        self._reset_info = {**dict.fromkeys(keys, 0.0), "state": None, "motor_speeds_rad_s": None, "termination": ""}
        self._rng_states = np.zeros(1, dtype=np.uintp)
        self._next_double: int | None = None  # the generator's C function, set by _bind_rng
        self._bound: Any = None  # the bit generator the kernels draw from
        self._was_reset = False
        # The kernels' machine code, resolved once (compiled_entry): the step's by action dtype.
        self._step_kernels: dict[np.dtype, Any] = {}
        self._reset_kernel: Any = None
        # info keys besides the reward terms, by realism option: (disturbance, randomize), or () for none
        extra = (s.realism.disturbance is not None, s.realism.randomize is not None)
        self._extra_info = extra if any(extra) else ()
        self._spec: gym.envs.registration.EnvSpec | None = None

    @property
    def spec(self) -> gym.envs.registration.EnvSpec | None:
        """The spec ``gym.make`` made this env from, with ``max_episode_steps`` the env's own step budget."""
        return getattr(self, "_spec", None)  # None until gym.make sets it, also during __init__

    @spec.setter
    def spec(self, spec: gym.envs.registration.EnvSpec | None) -> None:
        if spec is not None and spec.max_episode_steps is None:
            given = _max_episode_steps_of_make()
            if given is not None:
                self._set_max_steps(given)
            spec = dataclasses.replace(spec, max_episode_steps=self._max_steps)
        self._spec = spec

    def _set_max_steps(self, steps: int) -> None:
        """The episode's step budget, which the step kernel compares its step count with."""
        self._max_steps = steps
        self._constants[C_MAX_STEPS] = steps

    @property
    def params(self) -> QuadParams:
        """The model's nominal parameters."""
        return self.settings.params

    @property
    def episode_params(self) -> QuadParams:
        """The parameters of the current episode: the nominal ones, or those ``randomize`` drew."""
        return params_from_row(self._vehicle[0], self.params)

    @property
    def state(self) -> np.ndarray:
        """A copy of the true 13-value state ``p_N, v_N, q_NC, w_C`` (float64)."""
        return self._x[0].copy()

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        draw = options is None  # else: the start state with the options applied, drawn the same way
        if not draw:
            self._x[0] = self.settings.start_state(self.np_random, options)
        self._bind_rng()
        obs, state, omega = _empty(self._obs_size, _F32), _empty(13), _empty(4)
        if self._reset_kernel is None:
            reset = self._kernels.single_reset
            self._reset_kernel = compiled_entry(reset, draw, *self._kernel_state(), obs, state, omega)
        self._reset_kernel(draw, *self._kernel_state(), obs, state, omega)
        self._was_reset = True
        info = self._reset_info.copy()  # the keys of a step's info, in order
        info["state"], info["motor_speeds_rad_s"] = state, omega  # this call's own arrays, as a step's
        if self._extra_info:
            self._add_realism_info(info)
        if self._window is not None:
            self._window.show(self._frame())
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        given, kernel = action, None
        if type(action) is np.ndarray and action.ndim == 1:
            # Compiled for the dtype (any strides; it checks the length) once the env is reset and bound.
            kernel = self._step_kernels.get(action.dtype)
        if kernel is None:
            action, kernel = self._step_kernel_for(action)
        # New arrays each step, written by the kernel: a caller may keep every observation and info.
        obs, state, omega = _empty(self._obs_size, _F32), _empty(13), _empty(4)
        # The kernel counts the episode's steps (truncated once they reach the budget). The arguments are
        # spelled out: a fifth faster to pass than *self._kernel_state().
        result = kernel(
            action, self._x, self._vehicle, self._constants, self._work, self._next_double, self._rng_states, obs,
            state, omega,
        )  # fmt: skip
        if self._term_keys is not None:
            return self._step_result(given, result, obs, state, omega)
        code, truncated, reward, alive, position, velocity, attitude, yaw, body_rate, effort, crash = result
        if code < 0:
            self._refuse(given)
        # The hover task's info: one dict display in _INFO_KEYS order (inline: a call costs as much as a
        # third of building it; a copy of a template and 11 assignments, 60% more).
        info = {
            "reward_alive": alive,
            "reward_position": position,
            "reward_velocity": velocity,
            "reward_attitude": attitude,
            "reward_yaw": yaw,
            "reward_body_rate": body_rate,
            "reward_effort": effort,
            "reward_crash": crash,
            "state": state,
            "motor_speeds_rad_s": omega,
            "termination": TERMINATION_REASONS[code],
        }
        if self._extra_info:
            self._add_realism_info(info)
        if self._window is not None:
            self._window.show(self._frame())
        return obs, reward, code != 0, truncated, info

    def _step_result(
        self, given: Any, result: tuple[Any, ...], obs: np.ndarray, state: np.ndarray, omega: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """:meth:`step`'s result for a task other than hover, whose reward terms it names from the task."""
        code, truncated, reward = result[0], result[1], result[2]
        if code < 0:
            self._refuse(given)
        info = dict(zip(self._term_keys, result[3:], strict=True))
        info["state"], info["motor_speeds_rad_s"] = state, omega
        info["termination"] = self._reasons[code]
        if self._extra_info:
            self._add_realism_info(info)
        if self._window is not None:
            self._window.show(self._frame())
        return obs, reward, code != 0, truncated, info

    @staticmethod
    def _refuse(given: Any) -> None:
        check_action_shape(given, (4,))  # raises if the length is wrong
        raise ValueError(f"action must be finite, got {given!r}")

    def _step_kernel_for(self, action: Any) -> tuple[np.ndarray, Any]:
        """The action as the kernel takes it (a float32 or float64 ``(4,)`` array, else a new float64 one, or
        a ``ValueError`` saying why not) and the step kernel compiled for its dtype; before the first step
        after a reset or unpickling, refuse if never reset, else bind the generator."""
        if self._next_double is None:
            if not self._was_reset:
                raise RuntimeError("call reset() before step(): the env has no state yet")
            self._bind_rng()
        action = kernel_action(action, (4,))
        kernel = self._step_kernels.get(action.dtype)
        if kernel is None:
            # Typed for any strides and writeable: one entry serves views and read-only actions too (read only).
            example = any_strides_example((4,), action.dtype)
            outputs = (np.empty(self._obs_size, dtype=np.float32), np.empty(13), np.empty(4))
            kernel = compiled_entry(self._kernels.single_step, example, *self._kernel_state(), *outputs)
            self._step_kernels[action.dtype] = kernel
        return action, kernel

    def _add_realism_info(self, info: dict[str, Any]) -> None:
        """Add the keys of the realism options that report one (copies: a kept info never changes)."""
        disturbance, randomize = self._extra_info
        if disturbance:
            info["disturbance"] = self._vehicle[0, V_DIST : V_DIST + 6].copy()
        if randomize:
            info["episode_params"] = self._vehicle[0, : len(COLUMNS)].copy()

    def _kernel_state(self) -> tuple[Any, ...]:
        """The kernels' arguments between the action and the outputs (state, rows, constants, generator)."""
        return self._x, self._vehicle, self._constants, self._work, self._next_double, self._rng_states

    def _bind_rng(self) -> None:
        """Point the kernel at the generator's C interface (the realism draws come from ``np_random``)."""
        bit_generator = self.np_random.bit_generator
        if bit_generator is self._bound and self._next_double is not None:
            return  # the same generator as at the last reset (a new seed makes a new one)
        self._bound = bit_generator
        self._rng_states[0] = bit_generator.ctypes.state_address
        self._next_double = next_double_address(bit_generator)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_next_double"] = None  # C addresses are per process: bound again on the next reset or step
        state["_step_kernels"], state["_reset_kernel"] = {}, None  # machine code: resolved again when used
        state["_kernels"] = None  # the dispatchers: composed again on unpickling
        state["_window"] = None  # a window is this process's: a copy opens its own
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._kernels = compose(self.settings.task_component, self.settings.actuator_component)
        if self.render_mode == "human":
            from quadcopter_env.render import HumanWindow

            self._window = HumanWindow(self.settings.control_hz)

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"``: the current state drawn without a display, ``(H, W, 3)`` uint8.
        With ``"human"`` the window shows every reset and step by itself; this returns None."""
        if self.render_mode != "rgb_array":
            return None
        return self._frame()

    def _frame(self) -> np.ndarray:
        from quadcopter_env.render import render_frame

        return render_frame(self._x[0], self._work[W_OMEGA : W_OMEGA + 4], self.params, self.settings.task)

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
        super().close()


_INFO_KEYS = (*(f"reward_{name}" for name in REWARD_TERMS), "state", "motor_speeds_rad_s", "termination")
# Bound once (a module attribute lookup is a quarter of np.empty's time), float32 as a dtype object (30% faster
# to allocate with than np.float32; float64, the default, fastest without one): the step allocates three arrays.
_empty, _F32 = np.empty, np.dtype(np.float32)
_F64 = np.dtype(np.float64)


def observation_space(realism: RealismSettings | None = None, task: Layout | None = None) -> gym.spaces.Box:
    """The observation space of one vehicle.

    Euler angles are bounded by their branch and rotation-matrix entries by 1 (without noise, which may
    push them beyond), the position error integral by its clip bound, the action history by the action
    space; the rest is unbounded.
    """
    realism = realism or RealismSettings()
    noisy = realism.observation_noise is not None
    layout = realism.observation_layout if task is None else realism.observation_layout_with(task)
    low = observation_low(layout, noisy, realism.position_error_integral)
    return gym.spaces.Box(low, -low, dtype=np.float32)


def params_from_row(row: np.ndarray, nominal: QuadParams) -> QuadParams:
    """The :class:`QuadParams` of one packed row (``COLUMNS``), layout from ``nominal``."""
    fields = {name: float(row[j]) for j, name in enumerate(FIELDS)}
    inertia = None if row[P_IXX] == 0.0 else (float(row[P_IXX]), float(row[P_IYY]), float(row[P_IZZ]))
    return QuadParams(**fields, layout=nominal.layout, inertia=inertia, source=nominal.source)
