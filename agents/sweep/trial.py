"""One trial of ``agents.sweep``: one or more ``agents.train`` runs reporting their periodic evaluations to
Tune, and the objective they are scored by."""

from __future__ import annotations

import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.config import load_config
from agents.evaluate.report import metrics_document, write_metrics
from agents.evaluate.rollouts import evaluate_controller
from agents.sweep.plan import Plan, plain_value, trial_seeds, with_values
from quadcopter_env.tasks.criteria import EVAL_SEED

#: Objective of a trial that has not met the criterion, before its penalty: above any trial's training clock.
UNMET_S = 10_000.0


def failure_penalty(evaluation: Mapping[str, Any]) -> float:
    """How far a periodic evaluation (an entry of ``metrics.json``) is from the criterion; 0 at a perfect one.

    100 per episode that did not hover, 10 times the crash rate, and the steady error of the survivors in
    metres (1 if none survived, capped at 1): figures of the criterion itself, whatever the reward.
    """
    error = evaluation["ss_error_mean_m"]
    missing = evaluation["episodes"] - evaluation["successes"]
    return 100.0 * missing + 10.0 * evaluation["crash_rate"] + (1.0 if error is None else min(error, 1.0))


def objective_note() -> str:
    """The objective in one line: the key to Tune's table, this command's and its help."""
    example = UNMET_S + failure_penalty({"episodes": 100, "successes": 0, "crash_rate": 0.0, "ss_error_mean_m": 0.2})
    return (
        f"objective (lower is better): below {UNMET_S:,.0f}, the training seconds until a periodic evaluation first "
        f"met the hover criterion; from {UNMET_S:,.0f}, not met: {UNMET_S:,.0f} + the best evaluation's shortfall "
        f"(100 per episode that did not hover, 10 x its crash rate, its survivors' steady error in m; {example:,.1f}: "
        "none of 100 hovered, none crashed, 0.2 m)"
    )


def objective(summary: Any) -> float:
    """A run's score (lower is better): seconds to the criterion, or else ``UNMET_S`` + the best penalty."""
    if summary.criterion_met:
        return float(summary.criterion_seconds)
    return UNMET_S + min((failure_penalty(e) for e in summary.evaluations), default=UNMET_S)


def median_objective(objectives: Sequence[float]) -> float:
    """The median of runs' objectives; with an even count and one middle run met, the other not: the worse."""
    ordered = sorted(objectives)
    low, high = ordered[(len(ordered) - 1) // 2], ordered[len(ordered) // 2]
    return (low + high) / 2 if (low < UNMET_S) == (high < UNMET_S) else high


def sweep_trial_metrics(summaries: Sequence[Any]) -> dict[str, Any]:
    """One Tune result of a trial of several seeds: the median objective over the runs so far, each seed's figures."""
    objectives = [objective(s) for s in summaries]
    score = median_objective(objectives)
    met = score < UNMET_S
    steps = sorted(s.criterion_timesteps for s in summaries if s.criterion_met)
    middle = (len(summaries) - 1) // 2, len(summaries) // 2
    current = summaries[-1]
    return {
        **trial_metrics(current),
        "objective": score,
        "criterion_met": met,
        "criterion_seconds": score if met else None,
        # Met by more than half the seeds: the middle ones of all seeds are among the met seeds' smallest.
        "criterion_timesteps": _half(steps[middle[0]] + steps[middle[1]]) if met else None,
        # The scheduler's clocks (time_attr) are the seed at hand's; the totals are the trial's.
        "timesteps": current.num_timesteps,
        "train_seconds": current.train_seconds,
        "total_timesteps": sum(s.num_timesteps for s in summaries),
        "total_train_seconds": sum(s.train_seconds for s in summaries),
        "evaluations": sum(len(s.evaluations) for s in summaries),
        "best_successes": min(_best_successes(s) for s in summaries),
        "seeds": [s.seed for s in summaries],
        "seed_criterion_seconds": [s.criterion_seconds for s in summaries],
        "seed_criterion_timesteps": [s.criterion_timesteps for s in summaries],
        "seed_best_successes": [_best_successes(s) for s in summaries],
        "seed_status": [s.status for s in summaries],
    }


def _half(total: int) -> int | float:
    return total // 2 if total % 2 == 0 else total / 2


def _best_successes(summary: Any) -> int:
    return min(summary.evaluations, key=failure_penalty, default={}).get("successes", 0)


def trial_metrics(summary: Any, **extra: Any) -> dict[str, Any]:
    """One Tune result: the objective and how the run stands (the last evaluation, the best one)."""
    last = summary.evaluations[-1] if summary.evaluations else {}
    best = min(summary.evaluations, key=failure_penalty, default={})
    return {  # Tune's table shows a result's first four numbers: the objective, then what explains it
        "objective": objective(summary),
        "best_successes": best.get("successes"),
        "criterion_met": summary.criterion_met,
        "criterion_seconds": summary.criterion_seconds,
        "criterion_timesteps": summary.criterion_timesteps,
        "timesteps": summary.num_timesteps,
        "train_seconds": summary.train_seconds,
        "evaluations": len(summary.evaluations),
        "successes": last.get("successes"),
        "ss_error_mean_m": last.get("ss_error_mean_m"),
        "status": summary.status,
        **extra,
    }


def report_evaluation(summary: Any, evaluation: Any) -> None:
    """The ``on_evaluation`` callback of a study's run: each periodic evaluation as one Tune result."""
    from ray import tune

    tune.report(trial_metrics(summary))


def run_trial(params: dict[str, Any], plan: dict[str, Any]) -> None:
    """The Tune trainable: train the trial's run(s) of the plan with its values (sweep) or its seed (study)."""
    from ray import tune

    from agents.policies import load_controller

    plan = Plan(**plan)
    if plan.kind == "sweep":
        trial = f"trial_{tune.get_context().get_trial_id()}"
        k = int(plan.sweep.get("seeds_per_trial", 1))
        done: list[Any] = []
        for seed in trial_seeds(plan.base, k) if k > 1 else [None]:

            def report(summary: Any, evaluation: Any, before: tuple[Any, ...] = tuple(done)) -> bool:
                tune.report(sweep_trial_metrics([*before, summary]))
                return True  # a seed's run ends when it first meets the criterion: its objective is final

            values, name = (params, trial) if seed is None else ({**params, "seed": seed}, f"{trial}_seed{seed}")
            done.append(train_run(plan, values, name, report))
        tune.report(sweep_trial_metrics(done))
        return
    summary = train_run(plan, params, f"seed{params['seed']}", report_evaluation)
    # A study: the trained policy on fresh seeds, as at the end of agents.train.
    controller, env_kwargs = load_controller(summary.run_dir)
    fresh = evaluate_controller(controller, env_kwargs, name="ppo", seed=EVAL_SEED)
    write_metrics(summary.run_dir / "metrics.json", metrics_document([fresh], env_kwargs))
    tune.report(
        trial_metrics(
            summary,
            final_successes=fresh.successes,
            final_passed=fresh.passed,
            final_ss_error_mean_m=fresh.to_dict()["ss_error_mean_m"],
        )
    )


def train_run(plan: Plan, values: Mapping[str, Any], name: str, on_evaluation: Any) -> Any:
    """One ``agents.train`` run of the plan's config with ``values`` in ``runs/<name>``, continued if a killed
    sweep left it unfinished, taken as it is if it had ended; its summary."""
    from agents.train.run import train
    from agents.train.run_folder import TrainingSummary

    config = with_values(plan.base, values)
    runs = Path(plan.folder) / "runs"
    run_dir = runs / name
    resume = None
    if (run_dir / "model.zip").is_file() and (run_dir / "metrics.json").is_file():
        training = json.loads((run_dir / "metrics.json").read_text())["training"]
        if training["status"] in ("finished", "stopped_at_criterion"):
            return TrainingSummary.from_dict(training, run_dir)  # it ended before the kill
        resume, config = run_dir, load_config(run_dir / "config.yaml")  # killed while it trained: continue it
    elif run_dir.exists():
        shutil.rmtree(run_dir)  # killed before its first checkpoint: nothing to continue
    if resume:
        argv = ["--resume", str(run_dir)]
    else:
        sets = [*plan.overrides, *(f"{k}={json.dumps(plain_value(v))}" for k, v in values.items())]
        argv = ["--config", plan.config_path, *(a for s in sets for a in ("--set", s))]
        argv += ["--output-dir", str(runs), "--run-name", name]
    if plan.stop_at_criterion:
        argv.append("--stop-at-criterion")
    return train(
        config,
        output_dir=runs,
        run_name=None if resume else name,
        config_name=Path(plan.config_path).stem,
        stop_at_criterion=plan.stop_at_criterion,
        resume=resume,
        argv=argv,
        on_evaluation=on_evaluation,
    )
