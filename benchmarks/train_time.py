"""Time to hover: how long the shipped config trains until a periodic evaluation first meets the criterion.

For each training seed, ``agents.train`` runs with ``--stop-at-criterion`` and the shipped config; the figures
are its training clock (``model.learn`` without the periodic evaluations and checkpoints) and env steps when the
criterion was first met, and PPO's env steps per second over the run. The stopped policy then flies the
criterion again on fresh seeds (:data:`agents.evaluate.EVAL_SEED`). Prints one JSON object with the per-seed
figures and their medians.

    python benchmarks/train_time.py                  # seeds 0 1 2, about a minute
    python benchmarks/train_time.py --seeds 0 1 2 3 4
    python benchmarks/train_time.py --config configs/ppo_hover_cf2x.yaml configs/ppo_hover_cf2x_fast.yaml

With several configs they train back to back in one run (each seed of the first, then of the next), and the
output adds each later config's ratios to the first: its median training seconds and env steps to the
criterion, the first's over its own. ``--suite nominal robust`` also flies each stopped policy on those suites
(:data:`agents.evaluate.SUITES`; a pass is 95 of 100).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import load_average, machine  # beside this script

from agents.config import DEFAULT_CONFIG, apply_overrides, load_config
from agents.evaluate import EVAL_SEED, SUITE_NAMES, SUITES, evaluate_controller, suite_env_kwargs
from agents.policies import load_controller
from agents.train import train

ROOT = Path(__file__).resolve().parents[1]


def time_to_criterion(config: dict[str, Any], seed: int, suites: Sequence[str] = ()) -> dict[str, Any]:
    """Train one seed until the criterion (or the budget); the figures of that run, and the stopped policy's
    successes in each of ``suites`` (:data:`agents.evaluate.SUITES`, 100 episodes from the suite's seed)."""
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        summary = train(apply_overrides(config, [f"seed={seed}"]), output_dir=tmp, stop_at_criterion=True)
        controller, env_kwargs = load_controller(summary.run_dir)
        fresh = evaluate_controller(controller, env_kwargs, name="ppo", seed=EVAL_SEED)
        flown = {
            name: evaluate_controller(
                controller, suite_env_kwargs(SUITES[name], env_kwargs), name="ppo", seed=SUITES[name].seed
            ).successes
            for name in suites
        }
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
        "suite_successes": flown,
    }


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="training seeds (default 0 1 2)")
    parser.add_argument(
        "--config", type=Path, nargs="+", default=[DEFAULT_CONFIG], help="training configs, trained back to back"
    )
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    parser.add_argument(
        "--suite", nargs="+", default=[], choices=SUITE_NAMES, help="suites the stopped policies also fly"
    )
    args = parser.parse_args()
    configs = [apply_overrides(load_config(path), args.set) for path in args.config]  # every config checked first

    load_before = load_average()
    names = [_shown(path) for path in args.config]
    results = [recipe_result(name, config, args.seeds, args.suite) for name, config in zip(names, configs, strict=True)]
    command = ["python benchmarks/train_time.py", "--seeds", *map(str, args.seeds)]
    if args.config != [DEFAULT_CONFIG]:
        command += ["--config", *names]
    command += [f"--set {item}" for item in args.set]
    if args.suite:
        command += ["--suite", *args.suite]
    output: dict[str, Any] = {"command": " ".join(command), "machine": machine(load_before)}
    if len(results) == 1:
        output |= results[0]
    else:
        output["recipes"] = results
        output["ratios_to_first"] = [ratios(results[0], result) for result in results[1:]]
    print(json.dumps(output, indent=2))


def recipe_result(name: str, config: dict[str, Any], seeds: list[int], suites: Sequence[str]) -> dict[str, Any]:
    """Every seed of one config, and the medians over the runs that met the criterion."""
    runs = [time_to_criterion(config, seed, suites) for seed in seeds]
    met = [r for r in runs if r["criterion_met"]]

    def median(key: str) -> float | None:
        values = [r[key] for r in met if r[key] is not None]  # a run may meet the criterion but never stop
        return float(np.median(values)) if values else None

    return {
        "config": name,
        "runs": runs,
        "criterion_met": f"{len(met)} of {len(runs)}",
        "median_train_seconds_to_criterion": median("train_seconds_to_criterion"),
        "median_env_steps_to_criterion": median("env_steps_to_criterion"),
        "median_train_seconds_to_stop": median("train_seconds_to_stop"),
        "median_env_steps_to_stop": median("env_steps_to_stop"),
        "fresh_seed_passes": f"{sum(r['fresh_seed_successes'] >= 95 for r in runs)} of {len(runs)}",
        "median_env_steps_per_s": median("env_steps_per_s"),
        "suite_passes": {
            name: f"{sum(r['suite_successes'][name] >= 95 for r in runs)} of {len(runs)}" for name in suites
        },
    }


def ratios(first: dict[str, Any], other: dict[str, Any]) -> dict[str, Any]:
    """How many times fewer seconds and env steps ``other`` takes to the criterion than ``first`` (medians)."""

    def ratio(key: str) -> float | None:
        a, b = first[key], other[key]
        return None if a is None or b is None else round(a / b, 2)

    return {
        "config": other["config"],
        "against": first["config"],
        "seconds_to_criterion_first_over_this": ratio("median_train_seconds_to_criterion"),
        "env_steps_to_criterion_first_over_this": ratio("median_env_steps_to_criterion"),
    }


def _shown(path: Path) -> str:
    """``path`` from the repository's root when it lies inside it (given relative or absolute), else as given."""
    full = path.resolve()
    return str(full.relative_to(ROOT) if full.is_relative_to(ROOT) else path)


if __name__ == "__main__":
    main()
