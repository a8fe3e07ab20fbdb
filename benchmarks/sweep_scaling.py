"""Trials per hour of ``agents.sweep`` with 1 and with 2 trials at once, on one local Ray, in one run.

The same trials run twice: a study of the shipped config over ``--trials`` seeds with a fixed budget
(``--timesteps`` env steps, so every trial does the same work whatever it learns), first one trial at a
time, then two at once. Each figure is the study's wall clock (trial start-up, training, periodic and final
evaluations), as trials per hour; the speed-up is the median trials per hour at each concurrency over that at
the lowest. Prints one JSON object.

    python benchmarks/sweep_scaling.py                  # 4 trials of 196,608 env steps each, a few minutes
    python benchmarks/sweep_scaling.py --concurrency 1 2 2 1     # each twice, in an order that evens out drift
    python benchmarks/sweep_scaling.py --trials 6 --concurrency 1 2 3
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import platform
import tempfile

import numpy as np
import ray

from agents.config import DEFAULT_CONFIG
from agents.sweep import LOCAL_OBJECT_STORE_BYTES
from agents.sweep import main as sweep_main


def run(concurrency: int, trials: int, timesteps: int, output_dir: str) -> dict[str, float]:
    argv = [
        "--seeds",
        f"0-{trials - 1}",
        "--config",
        str(DEFAULT_CONFIG),
        "--set",
        f"n_timesteps={timesteps}",
        "--max-concurrent",
        str(concurrency),
        "--output-dir",
        output_dir,
        "--name",
        f"run{len(os.listdir(output_dir))}-concurrent{concurrency}",
    ]
    load_before = os.getloadavg()[0]
    with contextlib.redirect_stdout(io.StringIO()):
        out = sweep_main(argv)
    wall = out["wall_seconds"]
    return {
        "concurrent_trials": concurrency,
        "wall_seconds": wall,
        "trials_per_hour": round(trials / wall * 3600, 1),
        "median_train_seconds": out["summary"]["train_seconds"]["median"],
        "load_average_1min_before": round(load_before, 2),
        "load_average_1min_after": round(os.getloadavg()[0], 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=4, help="trials per measurement (default 4)")
    parser.add_argument("--timesteps", type=int, default=196_608, help="env steps per trial (default 196,608)")
    parser.add_argument("--concurrency", type=int, nargs="+", default=[1, 2], help="trials at once (default 1 2)")
    args = parser.parse_args()

    ray.init(
        address="local", include_dashboard=False, object_store_memory=LOCAL_OBJECT_STORE_BYTES, log_to_driver=False
    )
    try:
        with tempfile.TemporaryDirectory() as tmp:
            runs = [run(c, args.trials, args.timesteps, tmp) for c in args.concurrency]
    finally:
        ray.shutdown()
    per_concurrency = {
        c: float(np.median([r["trials_per_hour"] for r in runs if r["concurrent_trials"] == c]))
        for c in sorted(set(args.concurrency))
    }
    base = per_concurrency[min(per_concurrency)]
    result = {
        "command": " ".join(
            [
                "python benchmarks/sweep_scaling.py",
                "--trials",
                str(args.trials),
                "--timesteps",
                str(args.timesteps),
                "--concurrency",
                *map(str, args.concurrency),
            ]
        ),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "runs": runs,
        "median_trials_per_hour": {str(c): round(v, 1) for c, v in per_concurrency.items()},
        "speed_up": {str(c): round(v / base, 2) for c, v in per_concurrency.items()},
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
