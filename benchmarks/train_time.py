"""Time to hover: how long the shipped config trains until a periodic evaluation first meets the criterion.

For each training seed, ``agents.train`` runs with ``--stop-at-criterion`` and the shipped config; the figures
are its training clock (``model.learn`` without the periodic evaluations and checkpoints) and env steps when the
criterion was first met, and PPO's env steps per second over the run. The stopped policy then flies the
criterion again on fresh seeds (:data:`agents.evaluate.EVAL_SEED`). Prints one JSON object with the per-seed
figures and their medians.

    python benchmarks/train_time.py                  # seeds 0 1 2, about a minute
    python benchmarks/train_time.py --seeds 0 1 2 3 4
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from machine import load_average, machine  # beside this script

from agents.common import DEFAULT_CONFIG, apply_overrides, load_config
from agents.evaluate import EVAL_SEED, evaluate_controller
from agents.policies import load_controller
from agents.train import train

ROOT = Path(__file__).resolve().parents[1]


def time_to_criterion(config: dict[str, Any], seed: int) -> dict[str, Any]:
    """Train one seed until the criterion (or the budget); the figures of that run."""
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        summary = train(apply_overrides(config, [f"seed={seed}"]), output_dir=tmp, stop_at_criterion=True)
        controller, env_kwargs = load_controller(summary.run_dir)
        fresh = evaluate_controller(controller, env_kwargs, name="ppo", seed=EVAL_SEED)
    return {
        "seed": seed,
        "criterion_met": summary.criterion_met,
        "train_seconds_to_criterion": _round(summary.criterion_seconds, 2),
        "env_steps_to_criterion": summary.criterion_timesteps,
        "train_seconds_to_stop": _round(summary.stop_seconds, 2),
        "env_steps_to_stop": summary.stop_timesteps,
        "env_steps_per_s": round(summary.steps_per_second),
        "evaluations": len(summary.evaluations),
        "fresh_seed_successes": fresh.successes,
        "fresh_seed_ss_error_mean_m": _round(fresh.to_dict()["ss_error_mean_m"], 5),
    }


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default 0 1 2)")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="training config")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    args = parser.parse_args()

    load_before = load_average()
    config = apply_overrides(load_config(args.config), args.set)
    runs = [time_to_criterion(config, seed) for seed in args.seeds]
    met = [r for r in runs if r["criterion_met"]]

    def median(key: str) -> float | None:
        values = [r[key] for r in met if r[key] is not None]  # a run may meet the criterion but never stop
        return float(np.median(values)) if values else None

    result = {
        "command": " ".join(["python benchmarks/train_time.py", "--seeds", *map(str, args.seeds), *args.set]),
        "config": str(args.config.relative_to(ROOT) if args.config.is_relative_to(ROOT) else args.config),
        "machine": machine(load_before),
        "runs": runs,
        "criterion_met": f"{len(met)} of {len(runs)}",
        "median_train_seconds_to_criterion": median("train_seconds_to_criterion"),
        "median_env_steps_to_criterion": median("env_steps_to_criterion"),
        "median_train_seconds_to_stop": median("train_seconds_to_stop"),
        "median_env_steps_to_stop": median("env_steps_to_stop"),
        "fresh_seed_passes": f"{sum(r['fresh_seed_successes'] >= 95 for r in runs)} of {len(runs)}",
        "median_env_steps_per_s": median("env_steps_per_s"),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
