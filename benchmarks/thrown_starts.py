"""Which starts of the ``thrown`` suite can be recovered: each controller's episodes, and the starts none recovers.

A start is shown recoverable when some controller recovers it (the hover criterion); the script flies every
controller given on the suite's 100 held-out episodes and prints, per controller, its successes and the
union so far, then the true start state (height, vertical speed, tilt, body rate) of each start that no
controller recovered, and of each one the first controller failed, with how it ended.

    python benchmarks/thrown_starts.py runs/<seed0> runs/<seed1> runs/<seed2> geometric lqr_lag
    python benchmarks/thrown_starts.py runs/<run> --episodes 1000

Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from agents.evaluate import SUITES, judge, rollout, suite_env_kwargs
from agents.policies import baseline_names, load_controller
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.rotations import tilt_angle


def start_states(env_kwargs: dict, episodes: int, seed: int) -> np.ndarray:
    """The true start states ``(episodes, 13)`` of the suite's episodes (episode ``i`` seeded ``seed + i``, as
    :class:`agents.rollout.Flight` resets them)."""
    env = QuadcopterVectorEnv(episodes, **env_kwargs)
    env.reset(seed=seed)
    states = env.states
    env.close()
    return states


def describe(x: np.ndarray) -> dict:
    return {
        "height_m": round(float(x[2]), 3),
        "vertical_speed_m_s": round(float(x[5]), 3),
        "tilt_deg": round(float(np.degrees(tilt_angle(x[6:10]))), 1),
        "body_rate_rad_s": round(float(np.linalg.norm(x[10:13])), 2),
    }


def main(argv: Sequence[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("controllers", nargs="+", help=f"run folders or baselines ({', '.join(baseline_names())})")
    parser.add_argument("--episodes", type=int, default=100, help="episodes of the thrown suite (default 100)")
    args = parser.parse_args(argv)
    suite = SUITES["thrown"]
    union = np.zeros(args.episodes, dtype=bool)
    rows, first = [], None
    for source in args.controllers:
        _, own = load_controller(source)
        kwargs = suite_env_kwargs(suite, own, who=source, adapts=not Path(source).is_dir())
        controller, _ = load_controller(source, kwargs)
        flown = rollout(controller, kwargs, args.episodes, suite.seed)
        result = judge(flown, seed=suite.seed)
        union |= result.success
        first = first or (kwargs, flown, result)
        rows.append({"controller": source, "successes": result.successes, "recovered_by_some_so_far": int(union.sum())})
    kwargs, flown, result = first
    states = start_states(kwargs, args.episodes, suite.seed)
    report = {
        "suite": suite.name,
        "episodes": args.episodes,
        "controllers": rows,
        "recovered_by_none": [{"episode": int(i), **describe(states[i])} for i in np.flatnonzero(~union)],
        "failed_by_first": [
            {"episode": int(i), "ended": flown.termination[i] or "flew on", **describe(states[i])}
            for i in np.flatnonzero(~result.success)
        ],
    }
    print(json.dumps(report, indent=1))
    return report


if __name__ == "__main__":
    main()
