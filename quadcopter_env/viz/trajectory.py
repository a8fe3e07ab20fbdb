"""One episode of one vehicle as arrays over time: :class:`Trajectory`, filled by :class:`TrajectoryBuilder`
from the ``reset``/``step`` returns of any ``Quadcopter-v0`` env.

What the Rerun replay (:mod:`quadcopter_env.viz.replay`) writes, and what ``agents.replay`` rolls out; nothing
here needs Rerun. A trajectory records any task: its reward terms and termination reasons are the task's own
(the ``REWARD_TERMS`` and ``TERMINATION_REASONS`` of the task's module, :func:`task_component`), and a task whose
module has a ``reference_path`` (the tracking task, :mod:`quadcopter_env.tasks.track`) keeps the episode's draws (the
task state at the reset), from which :attr:`Trajectory.reference_path` gives the moving reference at every state
row in closed form.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
from collections.abc import Mapping, Sequence
from functools import cached_property
from typing import Any

import numpy as np

from quadcopter_env import registration
from quadcopter_env.layout import ACTION_SIZE, MEASUREMENT_SIZES, OBSERVATION_MODES, STATE_SIZE
from quadcopter_env.physics.dynamics import P_N
from quadcopter_env.physics.params import QuadParams

VEHICLE_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


def task_component(task: Any) -> types.ModuleType:
    """The module of a task's settings (``HoverTask``: :mod:`quadcopter_env.tasks.hover`, ``TrackTask``:
    :mod:`quadcopter_env.tasks.track`): its ``REWARD_TERMS``, ``TERMINATION_REASONS`` and ``STATE`` layout, as
    :attr:`~quadcopter_env.engine.settings.EnvSettings.task_component` finds it."""
    return registration.task_component(task)


def has_moving_reference(task: Any) -> bool:
    """Whether the task's reference moves with episode time: its module has ``reference_path(task, task_state,
    times_s)`` (the tracking task); else the reference stays where the reset put it (hover)."""
    return callable(getattr(task_component(task), "reference_path", None))


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """One episode of one vehicle, arrays over time (``T`` control steps).

    Attributes:
        state: ``(T+1, 13)`` true states ``p_N, v_N, q_NC [w x y z], w_C`` (float64); row 0 is the reset.
        observation: ``(T+1, W)`` observations as the env returned them
            (:func:`~quadcopter_env.layout.observation_layout`): the measurement of ``observation_mode`` first
            (``W = 12`` by default), then what the task and the realism keywords append.
        motor_speeds_rad_s: ``(T, 4)`` speeds applied in step ``k`` (row ``k-1``), in the airframe's motor order
            (:data:`~quadcopter_env.physics.params.MOTOR_ORDER` of ``params.layout``).
        reward_terms: ``(T, K)`` weighted reward terms, in the order of the task's own terms
            (:attr:`reward_term_names`: :data:`quadcopter_env.tasks.hover.REWARD_TERMS` for hover,
            :data:`quadcopter_env.tasks.track.REWARD_TERMS` for track).
        reward: ``(T,)`` reward of each step.
        dt_s: control period (s).
        params: the vehicle's model (scalar fields).
        task: the task's settings (``HoverTask``: target, flight volume, ground; ``TrackTask``: the reference).
        termination: one of the task's :attr:`termination_reasons`, ``""`` if it did not terminate.
        truncated: whether the episode ended by time.
        vehicle: entity name of the vehicle (letters, digits, ``_``, ``-``).
        episode: episode index of this vehicle.
        start_time_s: time of the reset on the recording's timeline (s).
        observation_mode: the env's ``observation`` keyword, which says the observation's blocks.
        task_state: ``(S,)`` the vehicle's task state after the reset (the task module's ``STATE`` layout: the
            reference at time 0, then the episode's draws: for track the time offset, loop length and
            waypoints), as ``env.unwrapped.task_state`` gives it; needed for a task with a moving reference
            (:func:`has_moving_reference`), ``None`` otherwise allowed.
    """

    state: np.ndarray
    observation: np.ndarray
    motor_speeds_rad_s: np.ndarray
    reward_terms: np.ndarray
    reward: np.ndarray
    dt_s: float
    params: QuadParams
    task: Any
    termination: str = ""
    truncated: bool = False
    vehicle: str = "vehicle_0"
    episode: int = 0
    start_time_s: float = 0.0
    observation_mode: str = "euler"
    task_state: np.ndarray | None = None

    def __post_init__(self) -> None:
        component = task_component(self.task)
        if self.observation_mode not in OBSERVATION_MODES:
            raise ValueError(
                f"Trajectory.observation_mode must be one of {OBSERVATION_MODES}, got {self.observation_mode!r}"
            )
        width = np.shape(self.observation)[-1] if np.ndim(self.observation) == 2 else -1
        # Every observation starts with its mode's measurement: report at least that width as expected.
        width = max(width, MEASUREMENT_SIZES[self.observation_mode])
        arrays = {
            "state": (self.state, STATE_SIZE, 1),
            "observation": (self.observation, width, 1),
            "motor_speeds_rad_s": (self.motor_speeds_rad_s, ACTION_SIZE, 0),
            "reward_terms": (self.reward_terms, len(component.REWARD_TERMS), 0),
        }
        steps = np.shape(self.reward)[0] if np.ndim(self.reward) == 1 else -1
        if steps < 0:
            raise ValueError(f"Trajectory.reward must be 1-D (one value per step), got shape {np.shape(self.reward)}")
        object.__setattr__(self, "reward", np.asarray(self.reward, dtype=np.float64))
        for name, (value, width, extra_row) in arrays.items():
            array = np.asarray(value, dtype=np.float64)
            if array.shape != (steps + extra_row, width):
                raise ValueError(
                    f"Trajectory.{name} must have shape ({steps + extra_row}, {width}) for {steps} steps, "
                    f"got {array.shape}"
                )
            object.__setattr__(self, name, array)
        if not (math.isfinite(self.dt_s) and self.dt_s > 0):
            raise ValueError(f"Trajectory.dt_s must be a positive number of seconds, got {self.dt_s!r}")
        if self.params.num_vehicles is not None:
            raise ValueError("Trajectory.params must describe one vehicle (scalar fields)")
        reasons = component.TERMINATION_REASONS
        if self.termination not in reasons:
            raise ValueError(f"Trajectory.termination must be one of {reasons}, got {self.termination!r}")
        if not VEHICLE_NAME.match(self.vehicle):
            raise ValueError(f"Trajectory.vehicle must be letters, digits, '_' or '-', got {self.vehicle!r}")
        if self.task_state is not None:
            task_state = np.array(self.task_state, dtype=np.float64).reshape(-1)
            size = getattr(component, "STATE_SIZE", task_state.size)
            if task_state.size != size or not np.all(np.isfinite(task_state)):
                raise ValueError(
                    f"Trajectory.task_state must be {size} finite numbers (the task state after the reset), "
                    f"got shape {np.shape(self.task_state)}"
                )
            object.__setattr__(self, "task_state", task_state)
        elif has_moving_reference(self.task):
            raise ValueError(
                f"Trajectory.task_state is needed for task {getattr(component, 'NAME', type(self.task).__name__)!r}, "
                "whose reference moves: give the task state after the reset (env.unwrapped.task_state)"
            )

    @property
    def reward_term_names(self) -> tuple[str, ...]:
        """The task's reward terms, the columns of :attr:`reward_terms` (its module's ``REWARD_TERMS``)."""
        return tuple(task_component(self.task).REWARD_TERMS)

    @property
    def termination_reasons(self) -> tuple[str, ...]:
        """The task's termination reasons (its module's ``TERMINATION_REASONS``; code 0, ``""``: none)."""
        return tuple(task_component(self.task).TERMINATION_REASONS)

    @property
    def moving_reference(self) -> bool:
        """Whether the task's reference moves with episode time (:func:`has_moving_reference`)."""
        return has_moving_reference(self.task)

    @property
    def episode_times_s(self) -> np.ndarray:
        """``(T+1,)`` episode times (s) of the state rows, ``k dt``: the time the task's reference runs on."""
        return self.dt_s * np.arange(self.num_steps + 1)

    @cached_property
    def reference_path(self) -> np.ndarray:
        """``(T+1, 9)`` the reference at each state row: position (m), velocity (m/s), acceleration (m/s^2),
        frame N. A moving reference from the episode's draws (:attr:`task_state`) at :attr:`episode_times_s`,
        by the task module's closed form (:func:`quadcopter_env.tasks.track.reference_path`); else the held
        reference at rest."""
        if self.moving_reference:
            path = task_component(self.task).reference_path(self.task, self.task_state, self.episode_times_s)
            return np.asarray(path, dtype=np.float64).reshape(self.num_steps + 1, 9)
        path = np.zeros((self.num_steps + 1, 9))
        # A reference that stays put: the task state's first columns (docs/extending.md), else the scene's centre.
        held = self.task_state[:3] if self.task_state is not None else registration.task_scene(self.task).centre_N
        path[:, 0:3] = np.asarray(held, dtype=np.float64)
        return path

    @property
    def reference_N(self) -> np.ndarray:
        """``(T+1, 3)`` the reference position ``p*`` (m, frame N) at each state row (:attr:`reference_path`)."""
        return self.reference_path[:, 0:3]

    @cached_property
    def lookahead_N(self) -> np.ndarray:
        """``(T+1, K, 3)`` the look-ahead points the policy observed at each state row (m, frame N): the task
        module's ``lookahead_path`` (the tracking task's ``reference_lookahead``); ``(T+1, 0, 3)`` without it."""
        hook = getattr(task_component(self.task), "lookahead_path", None)
        if hook is None or self.task_state is None:
            return np.zeros((self.num_steps + 1, 0, 3))
        return np.asarray(hook(self.task, self.task_state, self.episode_times_s), dtype=np.float64)

    @property
    def tracking_error_m(self) -> np.ndarray:
        """``(T+1,)`` distance ``|p_N - p*|`` (m) from the reference position at each state row."""
        return np.linalg.norm(self.state[:, P_N] - self.reference_N, axis=1)

    @property
    def num_steps(self) -> int:
        """Control steps ``T`` in the episode."""
        return int(self.reward.shape[0])

    @property
    def times_s(self) -> np.ndarray:
        """``(T+1,)`` times (s) of the state rows on the recording's timeline."""
        return self.start_time_s + self.dt_s * np.arange(self.num_steps + 1)

    @property
    def times_ns(self) -> np.ndarray:
        """:attr:`times_s` rounded to the integer nanoseconds the recording stores."""
        return np.round(self.times_s * 1e9).astype(np.int64)

    @property
    def end_time_s(self) -> float:
        """Time (s) of the last state row."""
        return self.start_time_s + self.dt_s * self.num_steps

    @property
    def episode_return(self) -> float:
        """Sum of the rewards."""
        return float(self.reward.sum())

    @property
    def outcome(self) -> str:
        """How the episode ended: ``terminated (<reason>)``, ``truncated`` or ``unfinished``."""
        if self.termination:
            return f"terminated ({self.termination})"
        return "truncated" if self.truncated else "unfinished"


class TrajectoryBuilder:
    """Collects one episode from a ``Quadcopter-v0`` env's ``reset`` and ``step`` returns.

    Call :meth:`reset` once, :meth:`step` after every env step, then :meth:`build`. The reward terms it reads
    from each step's info (``reward_<term>``) are the task's own (:func:`task_component`).
    """

    def __init__(
        self,
        dt_s: float,
        params: QuadParams,
        task: Any,
        vehicle: str = "vehicle_0",
        episode: int = 0,
        start_time_s: float = 0.0,
        observation_mode: str = "euler",
    ) -> None:
        self._meta = {
            "dt_s": dt_s,
            "params": params,
            "task": task,
            "vehicle": vehicle,
            "episode": episode,
            "start_time_s": start_time_s,
            "observation_mode": observation_mode,
        }
        self._term_names = tuple(task_component(task).REWARD_TERMS)
        self._task_state: np.ndarray | None = None
        self._state: list[np.ndarray] = []
        self._obs: list[np.ndarray] = []
        self._omega: list[np.ndarray] = []
        self._terms: list[np.ndarray] = []
        self._reward: list[float] = []
        self._termination = ""
        self._truncated = False

    @property
    def num_steps(self) -> int:
        """Steps recorded so far."""
        return len(self._reward)

    @property
    def done(self) -> bool:
        """Whether the episode has terminated or been truncated."""
        return bool(self._termination) or self._truncated

    def reset(self, observation: np.ndarray, info: Mapping[str, Any], task_state: np.ndarray | None = None) -> None:
        """Record the reset state; ``task_state`` is the vehicle's task state after this reset
        (``env.unwrapped.task_state``), which a task with a moving reference needs (:attr:`Trajectory.task_state`)."""
        if self._state:
            raise RuntimeError("TrajectoryBuilder.reset called twice: build() this episode and start a new builder")
        if task_state is not None:
            self._task_state = np.array(task_state, dtype=np.float64).reshape(-1)
        elif has_moving_reference(self._meta["task"]):
            raise ValueError(
                "TrajectoryBuilder.reset needs task_state for a task whose reference moves: give the task state "
                "after the reset (env.unwrapped.task_state)"
            )
        self._state.append(_info_array(info, "state", STATE_SIZE))
        self._obs.append(np.asarray(observation, dtype=np.float64).reshape(-1))

    def step(
        self, observation: np.ndarray, reward: float, terminated: bool, truncated: bool, info: Mapping[str, Any]
    ) -> None:
        """Record one env step (its return values, in order)."""
        if not self._state:
            raise RuntimeError("TrajectoryBuilder.step called before reset")
        if self.done:
            raise RuntimeError("TrajectoryBuilder.step called after the episode ended")
        self._state.append(_info_array(info, "state", STATE_SIZE))
        self._obs.append(np.asarray(observation, dtype=np.float64).reshape(-1))
        self._omega.append(_info_array(info, "motor_speeds_rad_s", ACTION_SIZE))
        terms = [_info_value(info, f"reward_{name}") for name in self._term_names]
        self._terms.append(np.array(terms, dtype=np.float64))
        self._reward.append(float(reward))
        if terminated:
            self._termination = str(_info_value(info, "termination")) or "non_finite"
        self._truncated = bool(truncated) and not terminated

    def build(self) -> Trajectory:
        """The episode so far as a :class:`Trajectory`."""
        if not self._state:
            raise RuntimeError("TrajectoryBuilder.build called before reset")
        return Trajectory(
            state=np.stack(self._state),
            observation=np.stack(self._obs),
            motor_speeds_rad_s=np.stack(self._omega) if self._omega else np.zeros((0, ACTION_SIZE)),
            reward_terms=np.stack(self._terms) if self._terms else np.zeros((0, len(self._term_names))),
            reward=np.array(self._reward, dtype=np.float64),
            termination=self._termination,
            truncated=self._truncated,
            task_state=self._task_state,
            **self._meta,
        )


def _info_value(info: Mapping[str, Any], key: str) -> Any:
    try:
        return info[key]
    except KeyError:
        raise KeyError(
            f"the env's info has no {key!r}: replays record Quadcopter-v0 envs, whose info has state, "
            "motor_speeds_rad_s, termination and reward_<term>"
        ) from None


def _info_array(info: Mapping[str, Any], key: str, width: int) -> np.ndarray:
    return np.asarray(_info_value(info, key), dtype=np.float64).reshape(width)


def chain_episodes(trajectories: Sequence[Trajectory], vehicle: str = "vehicle_0") -> list[Trajectory]:
    """The trajectories one after another on one vehicle: episode ``i`` starts one control period after ``i-1``."""
    chained, start = [], 0.0
    for i, tr in enumerate(trajectories):
        chained.append(dataclasses.replace(tr, vehicle=vehicle, episode=i, start_time_s=start))
        start = chained[-1].end_time_s + tr.dt_s
    return chained
