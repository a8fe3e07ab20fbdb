"""Rerun replays: every episode as a scrubbable 3D recording (``.rrd``), written headless, read without a viewer.

The one import for replays: the writer and its recording layout (:mod:`quadcopter_env.viz.rerun_writer`, whose
docstring tables every entity), one episode as arrays (:mod:`quadcopter_env.viz.trajectory`) and the wrappers
that record envs (:mod:`quadcopter_env.viz.record_replay`). Rerun is imported lazily:
``pip install 'quadcopter_env[replay]'``.
"""

from quadcopter_env.viz.record_replay import RecordReplay, RecordReplayVector
from quadcopter_env.viz.rerun_writer import (
    DEFAULT_TRAIL_SECONDS,
    PLOT_GROUPS,
    REFERENCE_PLOT_GROUPS,
    TIMELINE,
    ReplayWriter,
    Trajectory,
    TrajectoryBuilder,
    chain_episodes,
    default_blueprint,
    import_rerun,
    plot_groups,
    plot_series_names,
    plotted_measurement,
    quat_to_rerun,
    write_recording,
)

__all__ = [
    "DEFAULT_TRAIL_SECONDS",
    "PLOT_GROUPS",
    "REFERENCE_PLOT_GROUPS",
    "TIMELINE",
    "RecordReplay",
    "RecordReplayVector",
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
