"""Roll out episodes of a trained run or a baseline controller and write them as one Rerun recording.

    python -m agents.replay runs/hover                                 # a run folder: writes runs/hover/replay.rrd
    python -m agents.replay lqr --output lqr.rrd --episodes 8          # a baseline by name (--output needed)
    python -m agents.replay balanced --output b.rrd --set episode_seconds=3
    python -m agents.replay geometric --output g.rrd --set task=track --set model=cf2x   # the tracking task
    .venv/bin/python -m rerun runs/hover/replay.rrd                    # open it in the viewer

By default the episodes fly side by side, one vehicle each (``vehicle_0``, ``vehicle_1``, ...), from the
seeds ``seed, seed+1, ...``; ``--sequential`` puts them one after another on one vehicle. ``--spawn`` opens
the viewer on the written file when a display exists; otherwise the command prints one that opens it
(:func:`viewer_command`: this interpreter's ``-m rerun``, which works without the virtual environment on the
``PATH``). Any task replays: a run folder trained on ``task=track`` (or ``--set task=track``) records the
moving reference, its path and the distance to it (:mod:`quadcopter_env.viz.replay`).

**A run folder is code.** Loading one unpickles its ``vecnormalize.pkl`` and ``model.zip``, which runs whatever
its author put there, as running their script would: replay only run folders you made or trust.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents.cli import OneLineParser
from agents.config import parse_env_overrides
from agents.policies import TRUST_NOTICE, Controller, baseline_names, check_source, load_controller
from agents.rollout import Flight
from quadcopter_env.viz.replay import Trajectory, TrajectoryBuilder, chain_episodes, write_recording


def rollout(controller: Controller, env_kwargs: dict[str, Any], episodes: int, seed: int = 0) -> list[Trajectory]:
    """Fly ``episodes`` episodes of ``Quadcopter-v0`` (episode ``i`` reset with ``seed + i``) under ``controller``.

    The episodes step in lockstep (:class:`agents.rollout.Flight`), so the controller gets one batch
    ``(n_flying, obs_size)`` per control step. Episode ``i`` is vehicle ``vehicle_{i}``, starting at time 0. Any
    task: the reward terms and termination reasons are the task's own, and each trajectory keeps its vehicle's
    task state after the reset (the episode's draws: the tracking task's reference, in closed form).
    """
    flight = Flight(controller, env_kwargs, episodes, seed)
    s = flight.settings
    terms, reasons = s.task_component.REWARD_TERMS, s.task_component.TERMINATION_REASONS
    builders = []
    for i in range(episodes):
        builder = TrajectoryBuilder(
            s.dt, s.params, s.task, vehicle=f"vehicle_{i}", observation_mode=s.realism.observation
        )
        builder.reset(flight.start_obs[i], {"state": flight.start_info["state"][i]}, flight.start_task_states[i])
        builders.append(builder)
    for step in flight:
        out = step.out
        for i in step.rows.tolist():
            info = {
                "state": out.state[i],
                "motor_speeds_rad_s": out.omega[i],
                "termination": reasons[out.termination[i]],
                **{f"reward_{name}": out.terms[i, k] for k, name in enumerate(terms)},
            }
            builders[i].step(out.obs[i], out.reward[i], out.terminated[i], out.truncated[i], info)
    return [b.build() for b in builders]


#: The recording a run folder's replay is written to (``agents.train --replay`` writes it too).
REPLAY_FILE = "replay.rrd"


def viewer_command(path: str | Path) -> list[str]:
    """The command that opens ``path`` in the Rerun viewer: this interpreter's ``-m rerun`` (no ``PATH`` needed)."""
    return [sys.executable, "-m", "rerun", str(path)]


def default_output(source: str | Path) -> Path:
    """Where the replay of ``source`` goes without ``--output``: a run folder's :data:`REPLAY_FILE`.

    A baseline has no folder of its own: ``ValueError`` asking for ``--output``.
    """
    if Path(source).is_dir():
        return Path(source) / REPLAY_FILE
    raise ValueError(f"{source} is a baseline, with no run folder to write into: give --output FILE.rrd")


def has_display() -> bool:
    """Whether a viewer window can open here (macOS and Windows always; Linux with X11 or Wayland)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def write_replay(
    source: str | Path,
    output: str | Path,
    *,
    episodes: int = 4,
    seed: int = 0,
    sequential: bool = False,
    env_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Roll out a run folder or a baseline (via :func:`agents.policies.load_controller`) and write one ``.rrd``.

    Returns a summary: the file, its size, the write time, and each episode's steps, outcome and return.
    ``agents.train`` can call this on its run folder after training.
    """
    controller, kwargs = load_controller(source, env_kwargs)
    trajectories = rollout(controller, kwargs, episodes, seed)
    if sequential:
        trajectories = chain_episodes(trajectories)
    start = time.perf_counter()
    path = write_recording(output, trajectories, recording_name=f"{Path(source).name} replay")
    write_s = time.perf_counter() - start
    return {
        "source": str(source),
        "output": str(path),
        "file_bytes": path.stat().st_size,
        "write_seconds": round(write_s, 4),
        "episodes": [
            {"vehicle": t.vehicle, "steps": t.num_steps, "outcome": t.outcome, "return": round(t.episode_return, 3)}
            for t in trajectories
        ],
    }


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the command line; returns the summary it prints (JSON)."""
    parser = OneLineParser(prog="python -m agents.replay", description=__doc__.split("\n\n")[0], epilog=TRUST_NOTICE)
    parser.add_argument("source", help=f"a run folder (from agents.train) or a baseline: {', '.join(baseline_names())}")
    parser.add_argument(
        "--output",
        "-o",
        type=Path,
        help=f"the .rrd file to write (default for a run folder: its {REPLAY_FILE}, replaced; a baseline needs one)",
    )
    parser.add_argument("--episodes", "-n", type=int, default=4, help="episodes to roll out (default 4)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    parser.add_argument("--sequential", action="store_true", help="episodes one after another on one vehicle")
    parser.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="env keyword, e.g. episode_seconds=5"
    )
    parser.add_argument("--spawn", action="store_true", help="open the Rerun viewer on the file (needs a display)")
    args = parser.parse_args(argv)
    try:
        check_source(args.source)
        if args.output is None:
            args.output = default_output(args.source)
        if args.output.suffix != ".rrd":
            raise ValueError(f"--output must end in .rrd, got {str(args.output)!r}")
        if not args.output.parent.is_dir():
            raise FileNotFoundError(f"--output {args.output}: the folder {args.output.parent} does not exist")
        if args.episodes < 1:
            raise ValueError(f"--episodes must be at least 1, got {args.episodes}")
        env_kwargs = parse_env_overrides(args.set) or None
        _, checked_kwargs = load_controller(args.source, env_kwargs)  # a damaged run folder, before any work
        from quadcopter_env.envs.env import EnvSettings
        from quadcopter_env.viz.replay import import_rerun

        EnvSettings.from_kwargs(**checked_kwargs)

        import_rerun()
    except (ValueError, TypeError, FileNotFoundError, ImportError) as err:
        parser.fail(str(err))

    summary = write_replay(
        args.source,
        args.output,
        episodes=args.episodes,
        seed=args.seed,
        sequential=args.sequential,
        env_kwargs=env_kwargs,
    )
    print(json.dumps(summary, indent=2))
    path = summary["output"]
    if args.spawn and has_display():
        subprocess.Popen(viewer_command(path))
    elif args.spawn:
        print(
            f"no display here: copy {path} to a machine with one and open it with `rerun {Path(path).name}` "
            "(the viewer of rerun-sdk, pip install 'quadcopter_env[replay]')",
            file=sys.stderr,
        )
    else:
        print(f"open it with: {shlex.join(viewer_command(path))}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    main()
