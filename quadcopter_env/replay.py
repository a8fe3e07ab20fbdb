"""Rerun replays: every episode as a scrubbable 3D recording (``.rrd``), written headless, read without a viewer.

A :class:`Trajectory` holds one episode of one vehicle as arrays over time. :class:`TrajectoryBuilder` fills
one from the ``reset``/``step`` returns of any ``Quadcopter-v0`` env; the wrappers :class:`RecordReplay`
(one env) and :class:`RecordReplayVector` (a ``gymnasium.vector.VectorEnv``, every vehicle in one scene)
do so for each episode, and :class:`ReplayWriter` logs trajectories in columns (one ``send_columns`` call
per entity and episode) together with a default blueprint: the 3D scene beside time-series panels.

Layout of a recording, on the timeline ``sim_time`` (simulated seconds). An episode of ``T`` steps starting at
``t0`` has state rows at ``t0 + k dt`` for ``k = 0..T`` (``k = 0`` is the reset); the motor speeds of step
``k`` are held over the control period that starts at ``t0 + (k-1) dt`` and are logged there; its reward is
logged at ``t0 + k dt``, with the state it rewards.

====================================  =========  ==========================================================
entity                                rows/ep    content
====================================  =========  ==========================================================
``/world``                            static     view coordinates: right-handed, z up (frame N)
``/world/ground``                     static     grid at ``ground_z_m`` under the flight volume
``/world/flight_volume``              static     wireframe box of the termination volume
``/world/targets/{vehicle}``          static     target point
``/world/{vehicle}``                  T+1        ``Transform3D``: ``p_N`` and ``q_NC`` as Rerun's ``x y z w``
``/world/{vehicle}/body``             static     the arms in the vehicle's layout (the front arms red), frame C
``/world/{vehicle}/rotors``           T          discs at the rotors (front, left, back, right), coloured by speed
``/world/{vehicle}/thrust``           T          arrow along ``c_z``, ``arm_length * T / (m g)`` long
``/world/trails/{vehicle}``           T          segment from the previous to the current position
``/plots/euler_rad/{vehicle}``        T+1        roll ``a``, pitch ``b``, yaw ``c`` (observation 0-2)
``/plots/euler_rates_rad_s/{v}``      T+1        ``a_dot, b_dot, c_dot`` (observation 3-5)
``/plots/position_error_m/{v}``       T+1        ``p_N - p*`` (observation 6-8)
``/plots/velocity_m_s/{v}``           T+1        ``v_N`` (observation 9-11)
``/plots/motor_speeds_rad_s/{v}``     T          applied speeds, front, left, back, right
``/plots/reward_terms/{v}``           T          each term of :data:`~quadcopter_env.tasks.REWARD_TERMS`
``/plots/reward/{v}``                 T          the total reward
``/events/{vehicle}``                 2          text log: episode start, and how it ended
====================================  =========  ==========================================================

The file appears under its name only once it is complete: it is written to ``NAME.rrd.partial`` and renamed
when the writer closes, so a killed writer leaves no ``.rrd`` that claims to be whole (and the partial file
has no footer, which ``rerun rrd verify`` rejects).

Rerun is imported lazily: ``pip install 'quadcopter_env[replay]'``.
"""

from __future__ import annotations

import atexit
import dataclasses
import math
import os
import re
import weakref
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

from quadcopter_env.dynamics import P_N, Q_NC
from quadcopter_env.layout import MEASUREMENTS
from quadcopter_env.params import FIELDS, QuadParams
from quadcopter_env.realism import OBSERVATION_MODES
from quadcopter_env.render import (
    ARM_RGB,
    FRONT_ARM_RGB,
    FRONT_ROTORS,
    ROTOR_NAMES,
    rotor_colors,
    rotor_positions_C,
    thrust_over_weight,
)
from quadcopter_env.rotations import euler_from_quat, euler_rates_from_body_rates, quat_to_xyzw
from quadcopter_env.tasks import OBS_SIZE, REWARD_TERMS, TERMINATION_REASONS, HoverTask

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

TIMELINE = "sim_time"
#: Seconds of trail behind each vehicle in the default blueprint.
DEFAULT_TRAIL_SECONDS = 3.0
#: Time-series panels: entity group under ``/plots``, panel title, series names, source.
PLOT_GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("euler_rad", "Euler angles (rad)", ("a roll", "b pitch", "c yaw")),
    ("euler_rates_rad_s", "Euler rates (rad/s)", ("a_dot", "b_dot", "c_dot")),
    ("position_error_m", "Position error p - p* (m, N)", ("x", "y", "z")),
    ("velocity_m_s", "Velocity (m/s, N)", ("vx", "vy", "vz")),
    ("motor_speeds_rad_s", "Motor speeds (rad/s)", ROTOR_NAMES),
    ("reward_terms", "Reward terms", REWARD_TERMS),
    ("reward", "Reward", ("total",)),
)
_VEHICLE_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")
_EULER = MEASUREMENTS["euler"]  # the plotted observation's blocks: the first four PLOT_GROUPS


def import_rerun() -> Any:
    """The ``rerun`` module, or an ``ImportError`` that says how to install it."""
    try:
        import rerun
    except ImportError as err:
        raise ImportError(
            "Rerun replays need rerun-sdk 0.41: pip install 'quadcopter_env[replay]' (or 'rerun-sdk>=0.41,<0.42')"
        ) from err
    return rerun


def quat_to_rerun(q_NC: np.ndarray) -> np.ndarray:
    """Quaternions ``[w, x, y, z]`` ``(..., 4)`` as Rerun's ``[x, y, z, w]``, float32 (what the file stores)."""
    return quat_to_xyzw(np.asarray(q_NC, dtype=np.float64)).astype(np.float32)


# ----------------------------------------------------------------------------------------------------
# The trajectory record.


@dataclasses.dataclass(frozen=True, eq=False)
class Trajectory:
    """One episode of one vehicle, arrays over time (``T`` control steps).

    Attributes:
        state: ``(T+1, 13)`` true states ``p_N, v_N, q_NC [w x y z], w_C`` (float64); row 0 is the reset.
        observation: ``(T+1, W)`` observations as the env returned them: ``W = 12`` (Euler angles, their rates,
            position error, velocity) by default, longer with another ``observation_mode`` or an action history.
        motor_speeds_rad_s: ``(T, 4)`` speeds applied in step ``k`` (row ``k-1``), front, left, back, right.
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
        observation_mode: the env's ``observation`` keyword; the plots of attitude, rates, position error and
            velocity read the observation in the ``"euler"`` mode and the true state otherwise.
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
        if self.observation_mode == "euler" and width < OBS_SIZE:
            width = OBS_SIZE  # the Euler observation starts with its 12 values: report the expected shape
        arrays = {
            "state": (self.state, 13, 1),
            "observation": (self.observation, max(width, 1), 1),
            "motor_speeds_rad_s": (self.motor_speeds_rad_s, 4, 0),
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
        if not _VEHICLE_NAME.match(self.vehicle):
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
        self._state.append(_info_array(info, "state", 13))
        self._obs.append(np.asarray(observation, dtype=np.float64).reshape(-1))

    def step(
        self, observation: np.ndarray, reward: float, terminated: bool, truncated: bool, info: Mapping[str, Any]
    ) -> None:
        """Record one env step (its return values, in order)."""
        if not self._state:
            raise RuntimeError("TrajectoryBuilder.step called before reset")
        if self.done:
            raise RuntimeError("TrajectoryBuilder.step called after the episode ended")
        self._state.append(_info_array(info, "state", 13))
        self._obs.append(np.asarray(observation, dtype=np.float64).reshape(-1))
        self._omega.append(_info_array(info, "motor_speeds_rad_s", 4))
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
            motor_speeds_rad_s=np.stack(self._omega) if self._omega else np.zeros((0, 4)),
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


# ----------------------------------------------------------------------------------------------------
# Writing.


def default_blueprint(
    vehicles: Sequence[str], trail_seconds: float = DEFAULT_TRAIL_SECONDS, task: HoverTask | None = None
) -> rrb.Blueprint:
    """The 3D scene (left) beside one time-series panel per quantity and the episode log (right).

    With ``task``, the 3D view's eye starts near the target (the vehicle is drawn true size, and a whole
    flight volume around a 9 cm Crazyflie would make it a speck).
    """
    import_rerun()
    import rerun.blueprint as rrb

    trail = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-float(trail_seconds)),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    eye = None
    if task is not None:
        hw = float(np.max(task.flight_half_width_m))
        eye = rrb.EyeControls3D(position=task.target_N + hw * np.array([0.45, -0.6, 0.3]), look_target=task.target_N)
    scene = rrb.Spatial3DView(
        origin="/world",
        name="Scene (frame N, z up)",
        overrides={f"/world/trails/{v}": trail for v in vehicles},
        eye_controls=eye,
    )
    panels = [rrb.TimeSeriesView(origin=f"/plots/{group}", name=title) for group, title, _ in PLOT_GROUPS]
    panels.append(rrb.TextLogView(origin="/events", name="Episodes"))
    return rrb.Blueprint(
        rrb.Horizontal(scene, rrb.Grid(*panels, grid_columns=2), column_shares=[3, 2]),
        collapse_panels=True,
    )


class ReplayWriter:
    """Writes trajectories into one ``.rrd`` file with the default blueprint; use as a context manager.

    The data goes to ``path + ".partial"``; :meth:`close` finishes the file (footer included) and renames it
    to ``path``. Leaving the ``with`` block by an exception closes the stream but keeps the partial name.

    Args:
        path: the ``.rrd`` file to write (parent folders are created).
        vehicles: every vehicle name the trajectories will use (the blueprint names their trails).
        application_id: Rerun application id (the viewer groups recordings by it).
        recording_name: name shown in the viewer; default the file name.
        trail_seconds: how much trail the 3D view shows behind each vehicle (s).
        task: the task flown, to aim the 3D view at its target (see :func:`default_blueprint`).
    """

    def __init__(
        self,
        path: str | Path,
        vehicles: Sequence[str],
        *,
        application_id: str = "quadcopter_env",
        recording_name: str | None = None,
        trail_seconds: float = DEFAULT_TRAIL_SECONDS,
        task: HoverTask | None = None,
    ) -> None:
        rr = import_rerun()
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise ValueError(f"replay file must end in .rrd, got {str(path)!r}")
        if not vehicles:
            raise ValueError("ReplayWriter needs at least one vehicle name")
        bad = [v for v in vehicles if not _VEHICLE_NAME.match(v)]
        if bad:
            raise ValueError(f"vehicle names must be letters, digits, '_' or '-', got {bad}")
        if not (math.isfinite(trail_seconds) and trail_seconds > 0):
            raise ValueError(f"trail_seconds must be a positive number of seconds, got {trail_seconds!r}")
        self.partial_path = self.path.with_name(self.path.name + ".partial")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._rr = rr
        self._vehicles = tuple(vehicles)
        self._static_done: set[str] = set()
        self._closed = False
        self._rec = rr.RecordingStream(application_id)
        self._rec.save(self.partial_path, default_blueprint=default_blueprint(self._vehicles, trail_seconds, task))
        self._rec.send_recording_name(recording_name or self.path.stem)
        self._rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, strict=True)
        self._scene_task: HoverTask | None = None

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` (or an exception in the ``with`` block) has ended the stream."""
        return self._closed

    @property
    def recording(self) -> rr.RecordingStream:
        """The underlying Rerun recording stream (to log more data into the same file)."""
        return self._rec

    def log(self, trajectory: Trajectory) -> None:
        """Log one trajectory, each entity in one columnar call."""
        if self._closed:
            raise RuntimeError(f"ReplayWriter for {self.path} is closed")
        if trajectory.vehicle not in self._vehicles:
            raise ValueError(
                f"trajectory vehicle {trajectory.vehicle!r} was not declared; this writer has {list(self._vehicles)}"
            )
        if self._scene_task is None:
            self._log_scene(trajectory.task)
        if trajectory.vehicle not in self._static_done:
            self._log_vehicle_static(trajectory)
            self._static_done.add(trajectory.vehicle)
        _log_trajectory_columns(self._rr, self._rec, trajectory)

    def log_all(self, trajectories: Iterable[Trajectory]) -> None:
        """Log each trajectory in turn."""
        for trajectory in trajectories:
            self.log(trajectory)

    def close(self) -> Path:
        """Finish the file and give it its final name; returns the path. Closing twice does nothing."""
        if not self._closed:
            self._finish()
            os.replace(self.partial_path, self.path)
        return self.path

    def _finish(self) -> None:
        self._closed = True
        self._rec.flush()
        self._rec.disconnect()

    def __enter__(self) -> ReplayWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        elif not self._closed:
            self._finish()

    def _log_scene(self, task: HoverTask) -> None:
        rr, rec = self._rr, self._rec
        self._scene_task = task
        hw = np.broadcast_to(task.flight_half_width_m, (3,))
        t, z = task.target_N, task.ground_z_m
        ks = np.linspace(-1.0, 1.0, 9)
        strips = [[[t[0] + k * hw[0], t[1] - hw[1], z], [t[0] + k * hw[0], t[1] + hw[1], z]] for k in ks]
        strips += [[[t[0] - hw[0], t[1] + k * hw[1], z], [t[0] + hw[0], t[1] + k * hw[1], z]] for k in ks]
        rec.log("world/ground", rr.LineStrips3D(strips, colors=[150, 160, 170], radii=0.003), static=True, strict=True)
        rec.log(
            "world/flight_volume",
            rr.Boxes3D(centers=[t], half_sizes=[hw], colors=[120, 120, 200, 90], radii=0.002),
            static=True,
            strict=True,
        )

    def _log_vehicle_static(self, tr: Trajectory) -> None:
        rr, rec, v = self._rr, self._rec, tr.vehicle
        L = float(tr.params.arm_length)
        layout = tr.params.layout
        tips = rotor_positions_C(L, layout)
        arms = [[[0.0, 0.0, 0.0], tip] for tip in tips]
        colors = [FRONT_ARM_RGB if j in FRONT_ROTORS[layout] else ARM_RGB for j in range(4)]
        rec.log(
            f"world/{v}/body",
            rr.LineStrips3D(arms, colors=colors, radii=0.08 * L),
            static=True,
            strict=True,
        )
        rec.log(
            f"world/{v}/rotors",
            rr.Ellipsoids3D(centers=tips, half_sizes=[[0.45 * L, 0.45 * L, 0.04 * L]] * 4, fill_mode="solid"),
            static=True,
            strict=True,
        )
        hw = float(np.max(tr.task.flight_half_width_m))
        target = rr.Points3D([tr.task.target_N], colors=[20, 150, 60], radii=0.01 * hw)
        rec.log(f"world/targets/{v}", target, static=True, strict=True)
        trail = rr.LineStrips3D.from_fields(colors=[90, 90, 200], radii=0.002 * hw)
        rec.log(f"world/trails/{v}", trail, static=True, strict=True)
        thrust = rr.Arrows3D.from_fields(colors=[230, 140, 20], radii=0.05 * L)
        rec.log(f"world/{v}/thrust", thrust, static=True, strict=True)
        for group, _, names in PLOT_GROUPS:
            rec.log(f"plots/{group}/{v}", rr.SeriesLines(names=list(names)), static=True, strict=True)


def _euler_layout_of_states(tr: Trajectory) -> np.ndarray:
    """The default observation's 12 values of the true states ``(T+1, 12)``, for the plots of other modes."""
    euler = euler_from_quat(tr.state[:, Q_NC])
    rates = euler_rates_from_body_rates(euler, tr.state[:, 10:13])
    return np.concatenate([euler, rates, tr.state[:, P_N] - tr.task.target_N, tr.state[:, 3:6]], axis=1)


def _log_trajectory_columns(rr: Any, rec: Any, tr: Trajectory) -> None:
    """One ``send_columns`` call per entity: states at ``t0 + k dt``, controls at the start of their period."""
    v, n = tr.vehicle, tr.num_steps
    t_state = tr.times_ns.astype("timedelta64[ns]")
    states = [rr.TimeColumn(TIMELINE, duration=t_state)]
    controls = [rr.TimeColumn(TIMELINE, duration=t_state[:-1])]
    rewards = [rr.TimeColumn(TIMELINE, duration=t_state[1:])]

    def send(path: str, indexes: list, columns: Any) -> None:
        rec.send_columns(path, indexes=indexes, columns=columns, strict=True)

    pose = rr.Transform3D.columns(translation=tr.state[:, P_N], quaternion=quat_to_rerun(tr.state[:, Q_NC]))
    send(f"world/{v}", states, pose)
    obs = tr.observation if tr.observation_mode == "euler" else _euler_layout_of_states(tr)
    for group, _ in _EULER.blocks:
        send(f"plots/{group}/{v}", states, rr.Scalars.columns(scalars=obs[:, _EULER[group]]))
    if n > 0:
        colors = rotor_colors(tr.motor_speeds_rad_s, tr.params).reshape(4 * n, 3)
        send(f"world/{v}/rotors", controls, rr.Ellipsoids3D.columns(colors=colors).partition([4] * n))
        length = float(tr.params.arm_length) * thrust_over_weight(tr.motor_speeds_rad_s, tr.params)
        arrows = np.zeros((n, 3))
        arrows[:, 2] = length
        send(f"world/{v}/thrust", controls, rr.Arrows3D.columns(vectors=arrows))
        segments = np.stack([tr.state[:-1, P_N], tr.state[1:, P_N]], axis=1)
        send(f"world/trails/{v}", rewards, rr.LineStrips3D.columns(strips=segments))
        send(f"plots/motor_speeds_rad_s/{v}", controls, rr.Scalars.columns(scalars=tr.motor_speeds_rad_s))
        send(f"plots/reward_terms/{v}", rewards, rr.Scalars.columns(scalars=tr.reward_terms))
        send(f"plots/reward/{v}", rewards, rr.Scalars.columns(scalars=tr.reward))
    start = f"{v} episode {tr.episode}: start at p_N = {np.array2string(tr.state[0, P_N], precision=3)} m"
    end = (
        f"{v} episode {tr.episode}: {tr.outcome} after {n} steps ({n * tr.dt_s:.2f} s), return {tr.episode_return:.3f}"
    )
    send(
        f"events/{v}",
        [rr.TimeColumn(TIMELINE, duration=t_state[[0, -1]])],
        rr.TextLog.columns(text=[start, end], level=["INFO", "WARN" if tr.termination else "INFO"]),
    )


def write_recording(
    path: str | Path,
    trajectories: Sequence[Trajectory],
    *,
    trail_seconds: float = DEFAULT_TRAIL_SECONDS,
    recording_name: str | None = None,
) -> Path:
    """Write ``trajectories`` into one complete ``.rrd`` file at ``path``; returns the path."""
    if not trajectories:
        raise ValueError("write_recording needs at least one trajectory")
    vehicles = list(dict.fromkeys(tr.vehicle for tr in trajectories))
    task = trajectories[0].task
    with ReplayWriter(path, vehicles, trail_seconds=trail_seconds, recording_name=recording_name, task=task) as writer:
        writer.log_all(trajectories)
    return writer.path


def chain_episodes(trajectories: Sequence[Trajectory], vehicle: str = "vehicle_0") -> list[Trajectory]:
    """The trajectories one after another on one vehicle: episode ``i`` starts one control period after ``i-1``."""
    chained, start = [], 0.0
    for i, tr in enumerate(trajectories):
        chained.append(dataclasses.replace(tr, vehicle=vehicle, episode=i, start_time_s=start))
        start = chained[-1].end_time_s + tr.dt_s
    return chained


# ----------------------------------------------------------------------------------------------------
# Recording from environments.


def _vehicle_params(params: QuadParams, i: int) -> QuadParams:
    """The scalar parameters of vehicle ``i`` of possibly per-vehicle ``params``."""
    if params.num_vehicles is None:
        return params
    return dataclasses.replace(params, **{name: float(np.asarray(getattr(params, name))[i]) for name in FIELDS})


class RecordReplay(gym.Wrapper):
    """Record episodes of a ``Quadcopter-v0`` env into one ``.rrd`` file, finished when the env closes.

    Recorded episodes follow one another on the timeline, one control period apart. Each finished episode is
    flushed to the file; if the env is never closed, the file is finished at interpreter exit, so a recording
    of whole episodes is a valid ``.rrd`` under its own name, not a ``.partial``, also without ``close()``.

    Args:
        env: a ``Quadcopter-v0`` env (any wrappers around it).
        path: the ``.rrd`` file to write.
        episode_trigger: ``episode_index -> bool``, which episodes to record; default every one.
        vehicle: the vehicle's entity name.
        trail_seconds: trail shown behind the vehicle in the default blueprint (s).
    """

    def __init__(
        self,
        env: gym.Env,
        path: str | Path,
        *,
        episode_trigger: Callable[[int], bool] | None = None,
        vehicle: str = "vehicle_0",
        trail_seconds: float = DEFAULT_TRAIL_SECONDS,
    ) -> None:
        super().__init__(env)
        settings = _settings_of(env.unwrapped)
        self._dt_s, self._params, self._task = settings.dt, _vehicle_params(settings.params, 0), settings.task
        self._mode_name = _observation_mode(settings)
        self._trigger = episode_trigger or (lambda _: True)
        self._vehicle = vehicle
        self._writer = ReplayWriter(path, [vehicle], trail_seconds=trail_seconds, task=self._task)
        _finish_at_exit(self._writer, self)
        self._builder: TrajectoryBuilder | None = None
        self._episode_index = -1
        self._clock_s = 0.0

    @property
    def path(self) -> Path:
        """The ``.rrd`` file this wrapper writes (complete once the env is closed)."""
        return self._writer.path

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        self._flush_episode()
        self._episode_index += 1
        if self._trigger(self._episode_index):
            self._builder = TrajectoryBuilder(
                self._dt_s,
                self._params,
                self._task,
                self._vehicle,
                self._episode_index,
                self._clock_s,
                observation_mode=self._mode_name,
            )
            self._builder.reset(obs, info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        if self._builder is not None:
            self._builder.step(obs, reward, terminated, truncated, info)
            if terminated or truncated:
                self._flush_episode()
        return obs, reward, terminated, truncated, info

    def _flush_episode(self) -> None:
        if self._builder is None:
            return
        trajectory = self._builder.build()
        self._builder = None
        self._writer.log(trajectory)
        self._writer.recording.flush()
        self._clock_s = trajectory.end_time_s + self._dt_s

    def close(self) -> None:
        """Log an unfinished episode, finish the file, close the env."""
        if not self._writer.closed:
            self._flush_episode()
            self._writer.close()
        super().close()


class RecordReplayVector(gym.vector.VectorWrapper):
    """Record every episode of every vehicle of a vector ``Quadcopter-v0`` env into one ``.rrd`` scene.

    Works with any ``gymnasium.vector.VectorEnv`` over ``Quadcopter-v0`` (``gym.make_vec(...,
    vectorization_mode="sync")`` or the native vector env) in each autoreset mode: next-step (the step after
    an episode ends is its reset), same-step (``final_obs``/``final_info`` hold the last step) and disabled
    (``reset(options={"reset_mask": ...})``). Vehicle ``i`` is ``vehicle_{i}``; its episodes follow one
    another on its timeline, one control period apart, so all vehicles start at time 0.
    """

    def __init__(self, env: gym.vector.VectorEnv, path: str | Path, *, trail_seconds: float = DEFAULT_TRAIL_SECONDS):
        super().__init__(env)
        n = env.num_envs
        self._meta = [(s.dt, s.params, s.task, _observation_mode(s)) for s in _vector_settings(env.unwrapped, n)]
        self._vehicles = [f"vehicle_{i}" for i in range(n)]
        self._writer = ReplayWriter(path, self._vehicles, trail_seconds=trail_seconds, task=self._meta[0][2])
        _finish_at_exit(self._writer, self)
        mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self._mode = mode if isinstance(mode, gym.vector.AutoresetMode) else gym.vector.AutoresetMode(mode)
        self._builders: list[TrajectoryBuilder | None] = [None] * n
        self._episodes = [0] * n
        self._clock_s = [0.0] * n
        self._resetting = np.zeros(n, dtype=bool)

    @property
    def path(self) -> Path:
        """The ``.rrd`` file this wrapper writes (complete once the env is closed)."""
        return self._writer.path

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, infos = self.env.reset(seed=seed, options=options)
        mask = (options or {}).get("reset_mask")
        reset_ids = range(self.num_envs) if mask is None else np.flatnonzero(mask)
        for i in reset_ids:
            self._flush(i)
            self._start(i, obs[i], _env_info(infos, i))
        self._resetting[:] = False
        return obs, infos

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        same_step = self._mode == gym.vector.AutoresetMode.SAME_STEP
        for i in range(self.num_envs):
            if self._resetting[i]:  # next-step autoreset: this step was vehicle i's reset
                self._start(i, obs[i], _env_info(infos, i))
                continue
            builder = self._builders[i]
            if builder is None:
                continue
            done = bool(terminations[i] or truncations[i])
            if done and same_step:
                last_obs, last_info = infos["final_obs"][i], _env_info(infos["final_info"], i)
            else:
                last_obs, last_info = obs[i], _env_info(infos, i)
            builder.step(last_obs, float(rewards[i]), bool(terminations[i]), bool(truncations[i]), last_info)
            if done:
                self._flush(i)
                if same_step:
                    self._start(i, obs[i], _env_info(infos, i))
        if self._mode == gym.vector.AutoresetMode.NEXT_STEP:
            self._resetting = np.logical_or(terminations, truncations)
        return obs, rewards, terminations, truncations, infos

    def _start(self, i: int, obs: np.ndarray, info: Mapping[str, Any]) -> None:
        dt_s, params, task, mode = self._meta[i]
        builder = TrajectoryBuilder(
            dt_s, params, task, self._vehicles[i], self._episodes[i], self._clock_s[i], observation_mode=mode
        )
        builder.reset(obs, info)
        self._builders[i] = builder

    def _flush(self, i: int) -> None:
        builder = self._builders[i]
        if builder is None:
            return
        trajectory = builder.build()
        self._builders[i] = None
        self._writer.log(trajectory)
        self._episodes[i] += 1
        self._clock_s[i] = trajectory.end_time_s + trajectory.dt_s

    def close(self, **kwargs: Any) -> None:
        """Log unfinished episodes, finish the file, close the env."""
        if not self._writer.closed:
            for i in range(self.num_envs):
                self._flush(i)
            self._writer.close()
        super().close(**kwargs)


def _finish_at_exit(writer: ReplayWriter, owner: Any) -> None:
    """Finish ``writer``'s file when ``owner`` (its wrapper) is collected, or at interpreter exit, if nothing
    closed it before.

    The exit hook is registered after ``import rerun`` registered its own, so it runs first (``atexit`` is
    last in, first out), while the recording stream can still write the file's end.
    """
    weakref.finalize(owner, writer.close)
    ref = weakref.ref(writer)

    def finish() -> None:
        live = ref()
        if live is not None and not live.closed:
            live.close()

    atexit.register(finish)


def _settings_of(env: Any) -> Any:
    settings = getattr(env, "settings", None)
    if settings is None or not hasattr(settings, "task"):
        raise TypeError(f"replays record Quadcopter-v0 envs (with .settings); got {type(env).__name__}")
    return settings


def _observation_mode(settings: Any) -> str:
    """The env's observation mode (``"euler"`` for settings without realism options)."""
    realism = getattr(settings, "realism", None)
    return str(getattr(realism, "observation", "euler"))


def _vector_settings(env: Any, n: int) -> list[Any]:
    """Per-vehicle ``(dt, params, task)`` holders of a native vector env or of one built from single envs."""
    if hasattr(env, "settings"):
        s = _settings_of(env)
        return [dataclasses.replace(s, params=_vehicle_params(s.params, i)) for i in range(n)]
    if hasattr(env, "get_attr"):
        settings = env.get_attr("settings")
        return [dataclasses.replace(s, params=_vehicle_params(s.params, 0)) for s in settings]
    raise TypeError(f"cannot read the Quadcopter-v0 settings of the vector env {type(env).__name__}")


def _env_info(infos: Mapping[str, Any], i: int) -> dict[str, Any]:
    """Vehicle ``i``'s entries of a vector env's info dict (arrays with ``_key`` masks)."""
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or isinstance(value, Mapping):
            continue
        mask = infos.get(f"_{key}")
        if mask is None or mask[i]:
            out[key] = value[i]
    return out
