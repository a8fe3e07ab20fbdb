"""One episode of one vehicle as arrays over time: :class:`Trajectory`, filled by :class:`TrajectoryBuilder`
from the ``reset``/``step`` returns of any ``Quadcopter-v0`` env.

What the Rerun replay (:mod:`quadcopter_env.replay`) writes, and what ``agents.replay`` rolls out; nothing
here needs Rerun.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from quadcopter_env.layout import ACTION_SIZE, MEASUREMENT_SIZES, OBSERVATION_MODES, STATE_SIZE
from quadcopter_env.params import QuadParams
from quadcopter_env.tasks import REWARD_TERMS, TERMINATION_REASONS, HoverTask

VEHICLE_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """One episode of one vehicle, arrays over time (``T`` control steps).

    Attributes:
        state: ``(T+1, 13)`` true states ``p_N, v_N, q_NC [w x y z], w_C`` (float64); row 0 is the reset.
        observation: ``(T+1, W)`` observations as the env returned them
            (:func:`~quadcopter_env.layout.observation_layout`): the measurement of ``observation_mode`` first
            (``W = 12`` by default), then what the task and the realism keywords append.
        motor_speeds_rad_s: ``(T, 4)`` speeds applied in step ``k`` (row ``k-1``), in the airframe's motor order
            (:data:`~quadcopter_env.params.MOTOR_ORDER` of ``params.layout``).
        reward_terms: ``(T, K)`` weighted reward terms, :data:`~quadcopter_env.tasks.REWARD_TERMS` order.
        reward: ``(T,)`` reward of each step.
        dt_s: control period (s).
        params: the vehicle's model (scalar fields).
        task: the task (target, flight volume, ground).
        termination: reason of :data:`~quadcopter_env.tasks.TERMINATION_REASONS`, ``""`` if it did not terminate.
        truncated: whether the episode ended by time.
        vehicle: entity name of the vehicle (letters, digits, ``_``, ``-``).
        episode: episode index of this vehicle.
        start_time_s: time of the reset on the recording's timeline (s).
        observation_mode: the env's ``observation`` keyword, which says the observation's blocks.
    """

    state: np.ndarray
    observation: np.ndarray
    motor_speeds_rad_s: np.ndarray
    reward_terms: np.ndarray
    reward: np.ndarray
    dt_s: float
    params: QuadParams
    task: HoverTask
    termination: str = ""
    truncated: bool = False
    vehicle: str = "vehicle_0"
    episode: int = 0
    start_time_s: float = 0.0
    observation_mode: str = "euler"

    def __post_init__(self) -> None:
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
            "reward_terms": (self.reward_terms, len(REWARD_TERMS), 0),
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
        if self.termination not in TERMINATION_REASONS:
            raise ValueError(f"Trajectory.termination must be one of {TERMINATION_REASONS}, got {self.termination!r}")
        if not VEHICLE_NAME.match(self.vehicle):
            raise ValueError(f"Trajectory.vehicle must be letters, digits, '_' or '-', got {self.vehicle!r}")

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

    Call :meth:`reset` once, :meth:`step` after every env step, then :meth:`build`.
    """

    def __init__(
        self,
        dt_s: float,
        params: QuadParams,
        task: HoverTask,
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

    def reset(self, observation: np.ndarray, info: Mapping[str, Any]) -> None:
        """Record the reset state."""
        if self._state:
            raise RuntimeError("TrajectoryBuilder.reset called twice: build() this episode and start a new builder")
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
        self._terms.append(np.array([_info_value(info, f"reward_{name}") for name in REWARD_TERMS], dtype=np.float64))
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
            reward_terms=np.stack(self._terms) if self._terms else np.zeros((0, len(REWARD_TERMS))),
            reward=np.array(self._reward, dtype=np.float64),
            termination=self._termination,
            truncated=self._truncated,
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
