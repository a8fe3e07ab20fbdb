"""Write time and file size of Rerun replays: one 10 s episode (1000 steps), and 64 vehicles at once.

    PYTHONPATH=. python benchmarks/replay_write.py [--repeats 7] [--vehicles 64]

The episodes are real LQR flights of ``Quadcopter-v0`` from the default start distribution (seeds 0, 1, ...).
Write times are medians over ``--repeats`` writes after one warm-up write (the first import of rerun is
reported separately). The recording wrapper's cost is the median per-step time of a 1000-step episode with
:class:`~quadcopter_env.viz.replay.RecordReplay` minus the same episode without it. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import quadcopter_env  # noqa: F401  (registers Quadcopter-v0)
from agents.replay import rollout
from quadcopter_env.control.lqr import LQRController
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.viz.replay import RecordReplay, import_rerun, write_recording


def write_figures(trajectories: list, folder: Path, repeats: int) -> dict:
    path = folder / f"bench_{len(trajectories)}.rrd"
    write_recording(path, trajectories)  # warm-up
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        write_recording(path, trajectories)
        seconds.append(time.perf_counter() - start)
    return {
        "vehicles": len(trajectories),
        "steps_total": sum(t.num_steps for t in trajectories),
        "write_seconds_median": round(statistics.median(seconds), 4),
        "write_seconds_min": round(min(seconds), 4),
        "file_bytes": path.stat().st_size,
        "file_mib": round(path.stat().st_size / 2**20, 2),
    }


def episode_seconds_per_step(env: gym.Env, controller, seed: int) -> float:
    obs, _ = env.reset(seed=seed)
    start, steps = time.perf_counter(), 0
    while True:
        obs, _, terminated, truncated, _ = env.step(controller(obs[None])[0])
        steps += 1
        if terminated or truncated:
            return (time.perf_counter() - start) / steps


def wrapper_cost(folder: Path, repeats: int) -> dict:
    lqr = LQRController(PRESETS["crazyflie"])
    plain = gym.make("Quadcopter-v0")
    episode_seconds_per_step(plain, lqr, 0)  # warm-up
    bare = statistics.median(episode_seconds_per_step(plain, lqr, 0) for _ in range(repeats))
    recorded = []
    for k in range(repeats + 1):
        env = RecordReplay(gym.make("Quadcopter-v0"), folder / f"wrapped_{k}.rrd")
        per_step = episode_seconds_per_step(env, lqr, 0)
        start = time.perf_counter()
        env.close()
        if k:  # the first is a warm-up
            recorded.append((per_step, time.perf_counter() - start))
    return {
        "env_step_us_median": round(1e6 * bare, 1),
        "env_step_with_recorder_us_median": round(1e6 * statistics.median(r[0] for r in recorded), 1),
        "recorder_close_seconds_median": round(statistics.median(r[1] for r in recorded), 4),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--vehicles", type=int, default=64)
    args = parser.parse_args()

    start = time.perf_counter()
    rr = import_rerun()
    import_seconds = time.perf_counter() - start
    lqr = LQRController(PRESETS["crazyflie"])
    one = rollout(lqr, {}, episodes=1, seed=0)
    many = rollout(lqr, {}, episodes=args.vehicles, seed=0)
    assert all(t.num_steps == 1000 for t in one), "the benchmark episode should fly the full 10 s"
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        figures = {
            "rerun_sdk": rr.__version__,
            "rerun_import_seconds_cold": round(import_seconds, 3),
            "one_episode_10s": write_figures(one, folder, args.repeats),
            f"{args.vehicles}_vehicles_10s": write_figures(many, folder, args.repeats),
            "record_replay_wrapper": wrapper_cost(folder, args.repeats),
            "outcomes": {o: sum(t.outcome == o for t in many) for o in sorted({t.outcome for t in many})},
            "numpy": np.__version__,
        }
    print(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
