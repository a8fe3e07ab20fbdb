"""Rerun replays: every episode as a scrubbable 3D recording (``.rrd``), written headless, read without a viewer.

A :class:`~quadcopter_env.viz.trajectory.Trajectory` holds one episode of one vehicle as arrays over time;
:class:`~quadcopter_env.viz.trajectory.TrajectoryBuilder` fills one from the ``reset``/``step`` returns of any
``Quadcopter-v0`` env (both in :mod:`quadcopter_env.viz.trajectory`). The wrappers :class:`RecordReplay` (one env)
and :class:`RecordReplayVector` (a ``gymnasium.vector.VectorEnv``, every vehicle in one scene) do so for each
episode (:mod:`quadcopter_env.viz.record_replay`), and :class:`ReplayWriter`, here, logs trajectories in columns
(one ``send_columns`` call per entity and episode) together with a default blueprint: the 3D scene beside
time-series panels. Every one of these names is importable from :mod:`quadcopter_env.viz.replay`.

Layout of a recording, on the timeline ``sim_time`` (simulated seconds). An episode of ``T`` steps starting at
``t0`` has state rows at ``t0 + k dt`` for ``k = 0..T`` (``k = 0`` is the reset); the motor speeds of step
``k`` are held over the control period that starts at ``t0 + (k-1) dt`` and are logged there; its reward is
logged at ``t0 + k dt``, with the state it rewards. Any task records: the reward terms are the task's own
(:attr:`~quadcopter_env.viz.trajectory.Trajectory.reward_term_names`), and a task whose reference moves with
episode time (``task="track"``, :mod:`quadcopter_env.tasks.track`) draws its reference instead of a target: the
reference path ``p*(k dt)`` of the episode, in closed form from the episode's draws (the task state at the
reset, :attr:`~quadcopter_env.viz.trajectory.Trajectory.reference_path`), logged at the episode's start so that the
next episode's path replaces it, a point moving along it, and a panel of the distance to it.

====================================  =========  ==========================================================
entity                                rows/ep    content
====================================  =========  ==========================================================
``/world``                            static     view coordinates: right-handed, z up (frame N)
``/world/ground``                     static     grid at ``ground_z_m`` under the flight volume
``/world/flight_volume``              static     wireframe box of the termination volume
``/world/targets/{vehicle}``          static     target point (hover: a task whose reference stays put)
``/world/references/{vehicle}``       1          track: the episode's reference path ``p*`` at the state
                                                 rows, one line strip logged at ``t0`` (m, frame N)
``/world/reference_points/{v}``       T+1        track: the reference position ``p*(k dt)`` (m, frame N)
``/world/lookahead/{v}``              T+1        track with ``reference_lookahead=K``: the K points ahead the
                                                 policy observed, ``p*(k dt + j dt_la)`` (m, frame N)
``/world/{vehicle}``                  T+1        ``Transform3D``: ``p_N`` and ``q_NC`` as Rerun's ``x y z w``
``/world/{vehicle}/body``             static     the arms in the vehicle's layout (the front arms red), frame C
``/world/{vehicle}/rotors``           T          discs at the rotors (its ``MOTOR_ORDER``), coloured by speed
``/world/{vehicle}/thrust``           T          arrow along ``c_z``, ``arm_length * T / (m g)`` long
``/world/trails/{vehicle}``           T          segment from the previous to the current position
``/plots/euler_rad/{vehicle}``        T+1        roll ``a``, pitch ``b``, yaw ``c`` (the measurement's block)
``/plots/euler_rates_rad_s/{v}``      T+1        ``a_dot, b_dot, c_dot`` (the measurement's block)
``/plots/position_error_m/{v}``       T+1        ``p_N - p*`` (the measurement's block)
``/plots/velocity_m_s/{v}``           T+1        ``v_N`` (the measurement's block)
``/plots/motor_speeds_rad_s/{v}``     T          applied speeds, named by the airframe's ``MOTOR_ORDER``
``/plots/reward_terms/{v}``           T          each of the task's terms (its module's ``REWARD_TERMS``)
``/plots/reward/{v}``                 T          the total reward
``/plots/tracking_error_m/{v}``       T+1        track: the distance ``|p_N - p*|`` to the reference (m)
``/events/{vehicle}``                 2          text log: episode start, and how it ended
====================================  =========  ==========================================================

The four measurement panels show the blocks of the ``"euler"`` measurement
(:data:`~quadcopter_env.layout.MEASUREMENTS`): read from the observation where the env observes in that mode
(noise and delay included), else the noise-free measurement of the recorded true state against the reference
position (:func:`~quadcopter_env.tasks.hover.observe`), since other modes observe no Euler angles. For the tracking
task ``/world/flight_volume`` is the box that holds the path and its termination ball (``max_position_error_m``
around the moving reference; :func:`quadcopter_env.tasks.track.scene`), and the default
blueprint adds the tracking-error panel (:func:`plot_groups`).

The file appears under its name only once it is complete: it is written to ``NAME.rrd.partial`` and renamed
when the writer closes, so a killed writer leaves no ``.rrd`` that claims to be whole (and the partial file
has no footer, which ``rerun rrd verify`` rejects).

Rerun is imported lazily: ``pip install 'quadcopter_env[replay]'``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from quadcopter_env.layout import MEASUREMENTS
from quadcopter_env.physics.dynamics import P_N, Q_NC
from quadcopter_env.physics.params import FRONT_MOTORS, MOTOR_ORDER
from quadcopter_env.physics.rotations import quat_to_xyzw
from quadcopter_env.registration import task_scene
from quadcopter_env.tasks.hover import REWARD_TERMS, observe
from quadcopter_env.viz.render import (
    ARM_RGB,
    FRONT_ARM_RGB,
    rotor_colors,
    rotor_positions_C,
    thrust_over_weight,
)
from quadcopter_env.viz.trajectory import (
    VEHICLE_NAME,
    Trajectory,
    TrajectoryBuilder,
    chain_episodes,
    has_moving_reference,
    task_component,
)

if TYPE_CHECKING:
    import rerun as rr
    import rerun.blueprint as rrb

__all__ = [
    "DEFAULT_TRAIL_SECONDS",
    "PLOT_GROUPS",
    "REFERENCE_PLOT_GROUPS",
    "TIMELINE",
    "ReplayWriter",
    "Trajectory",
    "TrajectoryBuilder",
    "chain_episodes",
    "default_blueprint",
    "import_rerun",
    "plot_groups",
    "plot_series_names",
    "plotted_measurement",
    "quat_to_rerun",
    "write_recording",
]

TIMELINE = "sim_time"
#: Seconds of trail behind each vehicle in the default blueprint.
DEFAULT_TRAIL_SECONDS = 3.0
#: The measurement the first panels plot, one panel per block (:func:`plotted_measurement`).
_MEASUREMENT = MEASUREMENTS["euler"]
#: Time-series panels of every task: entity group under ``/plots``, panel title, series names (the motors' are
#: each vehicle's :data:`~quadcopter_env.physics.params.MOTOR_ORDER`, the reward terms the task's own:
#: :func:`plot_series_names`; here hover's).
PLOT_GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("euler_rad", "Euler angles (rad)", ("a roll", "b pitch", "c yaw")),
    ("euler_rates_rad_s", "Euler rates (rad/s)", ("a_dot", "b_dot", "c_dot")),
    ("position_error_m", "Position error p - p* (m, N)", ("x", "y", "z")),
    ("velocity_m_s", "Velocity (m/s, N)", ("vx", "vy", "vz")),
    ("motor_speeds_rad_s", "Motor speeds (rad/s)", ()),
    ("reward_terms", "Reward terms", REWARD_TERMS),
    ("reward", "Reward", ("total",)),
)
assert [group for group, _, _ in PLOT_GROUPS[:4]] == [block for block, _ in _MEASUREMENT.blocks]
#: The panels a task with a moving reference adds (``task="track"``).
REFERENCE_PLOT_GROUPS: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("tracking_error_m", "Tracking error |p - p*| (m)", ("|p - p*|",)),
)
#: Colours of the reference path and of the point moving along it.
_REFERENCE_RGB, _REFERENCE_POINT_RGB = (20, 150, 60), (230, 60, 160)
_LOOKAHEAD_RGB = (240, 170, 40)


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
# What the panels plot.


def plot_groups(task: Any = None) -> tuple[tuple[str, str, tuple[str, ...]], ...]:
    """The time-series panels of a recording of ``task``: :data:`PLOT_GROUPS`, then
    :data:`REFERENCE_PLOT_GROUPS` if its reference moves (:func:`~quadcopter_env.viz.trajectory.has_moving_reference`).
    ``None``: the hover task's."""
    if task is not None and has_moving_reference(task):
        return PLOT_GROUPS + REFERENCE_PLOT_GROUPS
    return PLOT_GROUPS


def plot_series_names(group: str, layout: str, task: Any = None) -> tuple[str, ...]:
    """The series names of the panel ``group`` for a vehicle of airframe ``layout`` flying ``task`` (its reward
    terms; ``None``: hover's)."""
    if group == "motor_speeds_rad_s":
        return MOTOR_ORDER[layout]
    if group == "reward_terms":
        return REWARD_TERMS if task is None else tuple(task_component(task).REWARD_TERMS)
    for g, _, names in PLOT_GROUPS + REFERENCE_PLOT_GROUPS:
        if g == group:
            return names
    known = ", ".join(g for g, _, _ in PLOT_GROUPS + REFERENCE_PLOT_GROUPS)
    raise ValueError(f"no plot group {group!r}; known: {known}")


def plotted_measurement(tr: Trajectory) -> np.ndarray:
    """``(T+1, 12)`` the ``"euler"`` measurement the first panels plot, one block a panel.

    The observation's own measurement (its first blocks, :func:`~quadcopter_env.layout.observation_layout`)
    where the env observes in the ``"euler"`` mode; in the other modes, which observe no Euler angles, the
    noise-free measurement of the recorded true states against the reference position of each row (the
    target for hover, the moving reference for track: :attr:`~quadcopter_env.viz.trajectory.Trajectory.reference_N`).
    """
    if tr.observation_mode == "euler":
        return tr.observation[:, : _MEASUREMENT.size]
    return observe(tr.state, tr.reference_N)


# ----------------------------------------------------------------------------------------------------
# Writing.


def default_blueprint(
    vehicles: Sequence[str], trail_seconds: float = DEFAULT_TRAIL_SECONDS, task: Any = None
) -> rrb.Blueprint:
    """The 3D scene (left) beside one time-series panel per quantity and the episode log (right).

    With ``task``, the 3D view's eye starts near the target (the path's centre for track: the vehicle is drawn
    true size, and a whole flight volume around a 9 cm Crazyflie would make it a speck), and the panels are
    those of the task (:func:`plot_groups`: a task with a moving reference adds the tracking error).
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
        frame = task_scene(task)
        eye = rrb.EyeControls3D(
            position=frame.centre_N + frame.size_m * np.array([0.45, -0.6, 0.3]), look_target=frame.centre_N
        )
    scene = rrb.Spatial3DView(
        origin="/world",
        name="Scene (frame N, z up)",
        overrides={f"/world/trails/{v}": trail for v in vehicles},
        eye_controls=eye,
    )
    panels = [rrb.TimeSeriesView(origin=f"/plots/{group}", name=title) for group, title, _ in plot_groups(task)]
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
        task: the task flown, to aim the 3D view at its target and lay out its panels (see
            :func:`default_blueprint`; ``None``: hover's panels).
    """

    def __init__(
        self,
        path: str | Path,
        vehicles: Sequence[str],
        *,
        application_id: str = "quadcopter_env",
        recording_name: str | None = None,
        trail_seconds: float = DEFAULT_TRAIL_SECONDS,
        task: Any = None,
    ) -> None:
        rr = import_rerun()
        self.path = Path(path)
        if self.path.suffix != ".rrd":
            raise ValueError(f"replay file must end in .rrd, got {str(path)!r}")
        if not vehicles:
            raise ValueError("ReplayWriter needs at least one vehicle name")
        bad = [v for v in vehicles if not VEHICLE_NAME.match(v)]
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
        self._scene_task: Any = None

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

    def _log_scene(self, task: Any) -> None:
        rr, rec = self._rr, self._rec
        self._scene_task = task
        frame = task_scene(task)
        hw, t, z = frame.half_width_m, frame.centre_N, frame.ground_z_m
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
        colors = [FRONT_ARM_RGB if j in FRONT_MOTORS[layout] else ARM_RGB for j in range(4)]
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
        hw = task_scene(tr.task).size_m
        if tr.moving_reference:  # the path and its point, per episode (their styles here)
            path = rr.LineStrips3D.from_fields(colors=[_REFERENCE_RGB], radii=0.002 * hw)
            rec.log(f"world/references/{v}", path, static=True, strict=True)
            point = rr.Points3D.from_fields(colors=[_REFERENCE_POINT_RGB], radii=0.006 * hw)
            rec.log(f"world/reference_points/{v}", point, static=True, strict=True)
            if tr.lookahead_N.shape[1]:
                ahead = rr.Points3D.from_fields(colors=[_LOOKAHEAD_RGB], radii=0.003 * hw)
                rec.log(f"world/lookahead/{v}", ahead, static=True, strict=True)
        else:
            target = rr.Points3D([tr.reference_N[0]], colors=[_REFERENCE_RGB], radii=0.01 * hw)
            rec.log(f"world/targets/{v}", target, static=True, strict=True)
        trail = rr.LineStrips3D.from_fields(colors=[90, 90, 200], radii=0.002 * hw)
        rec.log(f"world/trails/{v}", trail, static=True, strict=True)
        thrust = rr.Arrows3D.from_fields(colors=[230, 140, 20], radii=0.05 * L)
        rec.log(f"world/{v}/thrust", thrust, static=True, strict=True)
        for group, _, _ in plot_groups(tr.task):
            names = list(plot_series_names(group, layout, tr.task))
            rec.log(f"plots/{group}/{v}", rr.SeriesLines(names=names), static=True, strict=True)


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
    measurement = plotted_measurement(tr)
    for group, _ in _MEASUREMENT.blocks:
        send(f"plots/{group}/{v}", states, rr.Scalars.columns(scalars=measurement[:, _MEASUREMENT[group]]))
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
    if tr.moving_reference:
        reference_N = tr.reference_N
        start_only = [rr.TimeColumn(TIMELINE, duration=t_state[:1])]
        send(f"world/references/{v}", start_only, rr.LineStrips3D.columns(strips=reference_N[None]))
        send(f"world/reference_points/{v}", states, rr.Points3D.columns(positions=reference_N))
        ahead_N = tr.lookahead_N
        if ahead_N.shape[1]:
            points = rr.Points3D.columns(positions=ahead_N.reshape(-1, 3)).partition([ahead_N.shape[1]] * len(ahead_N))
            send(f"world/lookahead/{v}", states, points)
        send(f"plots/tracking_error_m/{v}", states, rr.Scalars.columns(scalars=tr.tracking_error_m))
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
