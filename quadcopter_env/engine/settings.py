"""The settings of one ``Quadcopter-v0``: :class:`EnvSettings`, built from the env's keywords and validated once.

Both envs (:mod:`quadcopter_env.envs.env`, :mod:`quadcopter_env.envs.vector_env`) and the tools that rebuild an env's
model (``agents/``) build one; it packs the compiled step's constants and vehicle rows
(:mod:`quadcopter_env.layout`) and names the task and actuator the step is composed of
(:mod:`quadcopter_env.registration`).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import math
import pkgutil
import types
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from quadcopter_env import actuators as actuators_package
from quadcopter_env import tasks as tasks_package
from quadcopter_env._checks import positive_integer, real_number
from quadcopter_env.actuators import motor_speeds as actuators
from quadcopter_env.layout import C_OPTIONS, C_TASK, CONSTANTS, O_TASK_OBSERVATION_SIZE, Layout, vehicle_width
from quadcopter_env.physics.params import COLUMNS, QuadParams, resolve_params
from quadcopter_env.physics.rotations import (
    body_rates_from_euler_rates_s,
    euler_from_quat_s,
    quat_from_euler_s,
)
from quadcopter_env.registration import ACTUATORS, TASKS, task_component
from quadcopter_env.sim.realism import CTBR_KEYWORDS, V_MOTOR, V_OMEGA_HOVER, RealismSettings
from quadcopter_env.sim.realism import KEYWORDS as REALISM_KEYWORDS
from quadcopter_env.sim.sensing import tilt_s
from quadcopter_env.tasks import hover as hover_task
from quadcopter_env.tasks.hover import HoverTask, RewardWeights, termination_reason


def _import_shipped_components() -> None:
    """Import every module of the ``tasks`` and ``actuators`` subpackages: each shipped component registers
    itself at the end of its module, so a new one is a new file there."""
    for package in (tasks_package, actuators_package):
        for module in pkgutil.iter_modules(package.__path__, package.__name__ + "."):
            importlib.import_module(module.name)


_import_shipped_components()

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
    actuator: str = (
        actuators.NAME
    )  #: the ``action`` keyword: a registered actuator (:data:`~quadcopter_env.registration.ACTUATORS`)

    def __post_init__(self) -> None:
        self.params.check_can_lift()
        control_hz = real_number("control_hz", self.control_hz, unit="Hz", positive=True)
        object.__setattr__(self, "control_hz", control_hz)
        if not isinstance(self.allow_coarse_rk4, (bool, np.bool_)):
            raise ValueError(f"allow_coarse_rk4 must be True or False, got {self.allow_coarse_rk4!r}")
        if not isinstance(self.actuator, str) or self.actuator not in ACTUATORS:
            choices = sorted(ACTUATORS, key=lambda name: (name != actuators.NAME, name))  # the default first
            raise ValueError(f"action must be one of {', '.join(map(repr, choices))}, got {self.actuator!r}")
        actuator = ACTUATORS[self.actuator]
        actuator.check_model(self.params)
        if hasattr(actuator, "row"):
            actuator_row(actuator, self.params, self.realism, 1.0 / control_hz)  # refuses what it cannot hold
        if self.realism.battery_voltage_v is not None and "battery_voltage_v" not in getattr(
            actuator, "REALISM_KEYWORDS", ()
        ):
            raise ValueError(
                f"battery_voltage_v sets the battery of action='pwm' on a stand PWM curve (model='cf21'); "
                f"action={self.actuator!r} has no battery: leave battery_voltage_v out"
            )
        for name in CTBR_KEYWORDS:  # options of an actuator's inner loop, which it names in REALISM_KEYWORDS
            if getattr(self.realism, name) is not None and name not in getattr(actuator, "REALISM_KEYWORDS", ()):
                raise ValueError(
                    f"{name} sets the firmware's rate loop of action='ctbr'; action={self.actuator!r} has none: "
                    f"leave {name} out or pass action='ctbr'"
                )
        if actuator.LOOP_HZ:
            substeps = loop_substeps(self.actuator, actuator.LOOP_HZ, control_hz, self.substeps)
        else:
            substeps = check_substeps(control_hz, self.substeps, bool(self.allow_coarse_rk4))
        object.__setattr__(self, "substeps", substeps)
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
        action: str = actuators.NAME,
        **task_kwargs: Any,
    ) -> EnvSettings:
        """Build settings from the env's constructor keywords (``task`` names a registered task, its keywords
        go to its settings class, :class:`HoverTask` by default; realism keywords to
        :class:`~quadcopter_env.sim.realism.RealismSettings`)."""
        if not isinstance(task, str) or task not in TASKS:
            raise ValueError(f"task must be one of {', '.join(map(repr, TASKS))}, got {task!r}")
        component = TASKS[task]
        realism = {key: task_kwargs.pop(key) for key in REALISM_KEYWORDS if key in task_kwargs}
        fields = {f.name for f in dataclasses.fields(component.SETTINGS)}
        unknown = sorted(set(task_kwargs) - fields)
        if unknown:
            owners = [
                other
                for other, module in TASKS.items()
                if other != task and set(unknown) <= {f.name for f in dataclasses.fields(module.SETTINGS)}
            ]
            if owners:
                raise TypeError(
                    f"unknown Quadcopter-v0 keyword(s) {unknown} for task={task!r}: keywords of task "
                    f"{owners[0]!r}; pass task={owners[0]!r}"
                )
            known = ", ".join(
                [
                    "model",
                    "control_hz",
                    "substeps",
                    "episode_seconds",
                    "reward_weights",
                    "allow_coarse_rk4",
                    "task",
                    "action",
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
            realism=RealismSettings.from_kwargs(**realism, control_hz=control_hz),
            actuator=action,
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
        """The task's compiled component: the module registered with the task's settings class
        (:func:`~quadcopter_env.registration.task_component`; by default :mod:`quadcopter_env.tasks.hover`)."""
        return task_component(self.task)

    @property
    def actuator_component(self) -> types.ModuleType:
        """The actuator's compiled component: the module registered as :attr:`actuator`
        (:func:`~quadcopter_env.registration.register_actuator`; by default
        :mod:`quadcopter_env.actuators.motor_speeds`, motor speeds)."""
        return ACTUATORS[self.actuator]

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
        row[C_OPTIONS + O_TASK_OBSERVATION_SIZE] = self.task_observation.size
        actuator = self.actuator_component
        if hasattr(actuator, "row"):
            row[C_TASK + task.ROW_SIZE :] = actuator_row(actuator, self.params, self.realism, self.dt)
        return row

    @property
    def hover_action(self) -> np.ndarray:
        """The ``(4,)`` float32 action that holds the nominal vehicle's hover through the actuator: the command
        a policy starts from (the kernels write each episode's own into the vehicle rows)."""
        actuator, p = self.actuator_component, self.params
        row = self.constants(1)[C_TASK + self.task_component.ROW_SIZE :]  # the actuator's part of the row
        out = np.zeros(4)
        actuator.hover_action_s(row, p.as_array()[0], float(np.ravel(p.omega_hover)[0]), out)
        return out.astype(np.float32)

    def vehicle_rows(self, n: int) -> np.ndarray:
        """The ``(n, W)`` vehicle rows of the kernels (``V_*`` columns) for the nominal model, motors at hover (the
        hover action and the actuator's state are written when an episode begins)."""
        p, r = self.params, self.realism
        width = vehicle_width(
            r.measurement_size, r.observation_delay_steps, r.action_history, self.task_component.STATE_SIZE,
            self.actuator_component.STATE_SIZE,
        )  # fmt: skip
        rows = np.zeros((n, width))
        rows[:, : len(COLUMNS)] = p.as_array(n)
        rows[:, V_OMEGA_HOVER] = p.omega_hover
        rows[:, V_MOTOR : V_MOTOR + 4] = rows[:, V_OMEGA_HOVER, None]
        return rows

    @property
    def task_observation(self) -> Layout:
        """The task's block of the observation for these settings: its ``observation_layout(settings)`` hook
        (a block that grows with an option, e.g. the tracking look-ahead), else its ``OBSERVATION``."""
        hook = getattr(self.task_component, "observation_layout", None)
        return self.task_component.OBSERVATION if hook is None else hook(self.task)

    @property
    def observation_layout(self) -> Layout:
        """The observation's blocks (:func:`quadcopter_env.layout.observation_layout`) with the task's."""
        return self.realism.observation_layout_with(self.task_observation)

    @property
    def obs_size(self) -> int:
        """Length of one observation."""
        return self.observation_layout.size

    def start_state(
        self, rng: np.random.Generator, options: Mapping[str, Any] | None, state: np.ndarray | None = None
    ) -> np.ndarray:
        """A start state: drawn from the task's start distribution, then overridden by ``reset`` options.

        The draw always happens, so the generator advances the same way with or without options. ``state``
        (the vehicle's task state, if given) gets the episode's reference draws and its reference at time 0,
        as the compiled ``initial_s`` draws them.
        """
        task_state = np.zeros(self.task_component.STATE_SIZE) if state is None else state
        x = self.task.sample_start(rng, task_state)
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
        reason = self.start_termination(x, task_state)
        if reason:
            given = ", ".join(f"{name}={options[name]!r}" for name in RESET_OPTIONS if name in options)
            raise ValueError(
                f"reset options {given} give a start state that is already terminated ({reason}): "
                "start inside the flight volume, above the ground and within max_tilt_rad"
            )
        return x

    def start_termination(self, x: np.ndarray, state: np.ndarray) -> str:
        """The task's termination reason (``""``: none) of the start state ``x`` against its task ``state``."""
        task = self.task_component
        if task is hover_task:  # the hover task's own check, without compiling its kernel function alone
            return str(termination_reason(x, self.task))
        code = task.terminal_s(task.row(self.task, self.reward_weights), state, x, tilt_s(x))
        return task.TERMINATION_REASONS[code]


def actuator_row(actuator: types.ModuleType, params: QuadParams, realism: RealismSettings, dt: float) -> np.ndarray:
    """The actuator's ``row(params, realism)``, with ``control_dt_s=dt`` (the control period, s) if its hook takes
    that keyword (the pwm actuator's battery discharges per control step)."""
    if "control_dt_s" in inspect.signature(actuator.row).parameters:
        return actuator.row(params, realism, control_dt_s=dt)
    return actuator.row(params, realism)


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


def loop_substeps(action: str, loop_hz: float, control_hz: float, substeps: Any) -> int:
    """The substep count of an actuator whose inner loop runs at ``loop_hz`` before every RK4 step: the loop's
    period must divide the control period, and explicit ``substeps`` must be that ratio."""
    ratio = loop_hz / control_hz
    n = round(ratio)
    if n < 1 or abs(ratio - n) > 1e-9 * ratio:
        raise ValueError(
            f"action={action!r} runs the firmware's rate loop every {1e3 / loop_hz:g} ms: control_hz={control_hz:g} "
            f"must divide {loop_hz:g} Hz (such as {loop_hz / 5:g}, {loop_hz / 2:g} or {loop_hz:g})"
        )
    if substeps is not None and positive_integer("substeps", substeps) != n:
        raise ValueError(
            f"action={action!r} runs the firmware's rate loop every {1e3 / loop_hz:g} ms: substeps={substeps} at "
            f"control_hz={control_hz:g} makes RK4 steps of {1e3 / control_hz / substeps:.4g} ms; use substeps={n} "
            "or leave substeps out"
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
