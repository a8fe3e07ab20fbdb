"""Hyperparameter sweeps and multi-seed studies of ``agents.train`` on Ray Tune (the ``sweep`` extra).

    python -m agents.sweep --config configs/sweep_ppo_hover.yaml          # a sweep: the search space is in the YAML
    python -m agents.sweep --seeds 0-9 --config configs/ppo_hover.yaml    # one training config over 10 seeds
    python -m agents.sweep --resume sweeps/<name>                         # continue a killed sweep or study
    python -m agents.sweep --config ... --address HEAD:6379               # on a Ray cluster instead of locally

Ray starts inside the command on the local cores (``--cpus`` to use fewer) unless ``--address`` joins a running
cluster. Every trial is one :func:`agents.train.train` run (the same config handling, ``--set`` overrides,
run folder and ``torch.set_num_threads(1)``) on one CPU, and each of its periodic evaluations is reported to
Tune, so a scheduler (ASHA or median stopping) can end hopeless trials early.

**Objective** (minimised): the training clock until a periodic evaluation first meets the hover criterion. A
trial that has not met it scores :data:`UNMET_S` (more seconds than any trial trains) plus the smallest
:func:`failure_penalty` of its evaluations (100 per episode that did not hover, then crashes and steady
error): failures rank after every success, by their best evaluation. A sweep trial ends when the criterion is
first met (its objective is then final), when the scheduler stops it, or at its budget. Tune's progress table
and this command's show it as ``objective``: below 10,000 it is seconds; 10,000 and above is a trial that has
not met the criterion, e.g. 20,000.2: no episode of its best evaluation hovered, none crashed, and their steady
error was 0.2 m (the command prints this key before Tune starts and under its table).

With ``seeds_per_trial: k`` a trial trains k runs, the config's ``seed`` and the k - 1 after it, one after the
other (each ends as a one-seed trial does), and scores the median of their objectives. With k even, the mean
of the two middle ones when both met the criterion or neither did, else the worse: a trial meets the criterion
only when more than half its seeds do, so one lucky seed does not win. The scheduler sees each seed's own
clock and judges a trial once per rung, by the trial's median so far when the seed at hand reaches the rung:
the first seed's rungs on that seed, and a rung the first seed did not reach (it met the criterion sooner) on
a later seed, where the median is a failure until more than half the seeds have met the criterion. ``max_t``
bounds every seed. The table gives each seed's figures.

**Sweep config** (``configs/sweep_ppo_hover.yaml``):

========================  ============================================================================
key                       meaning
========================  ============================================================================
``config``                the training config every trial starts from (relative to the sweep file)
``set``                   ``KEY=VALUE`` overrides for every trial, as ``agents.train --set`` (a list)
``search``                the search space: dotted config keys, each ``{uniform: [lo, hi]}``,
                          ``{loguniform: [lo, hi]}``, ``{int: [lo, hi]}`` (both ends included),
                          ``{choice: [a, b, ...]}`` or ``{grid: [a, b, ...]}`` (every value, random only)
``search_algorithm``      ``optuna`` (Optuna's TPE through Tune, the default) or ``random``
``num_samples``           trials to run (with ``grid`` entries: repeats of the grid)
``max_concurrent_trials`` trials at once (default: one per CPU of the Ray cluster)
``scheduler``             ``{type: asha, time_attr, max_t, grace_period, reduction_factor}``,
                          ``{type: median, time_attr, grace_period, min_samples_required}`` or
                          ``{type: none}``; ``time_attr`` is ``train_seconds`` or ``timesteps``
``seed``                  the search algorithm's seed (trials train with the config's own ``seed``)
``seeds_per_trial``       training seeds per trial (default 1), scored by their median
``evaluate_base_first``   ``true``: the first trial takes the training config's own values (a baseline,
                          and a known point for the search)
========================  ============================================================================

**Study** (``--seeds``): the training config is trained once per seed (its whole budget, or until the stop
threshold with ``--stop-at-criterion``), then the policy flies the criterion on fresh seeds as at the end of
``agents.train``; the table gives each seed and the median, quartiles and extremes over the seeds.

The sweep folder (``sweeps/<name>`` or ``--output-dir DIR --name NAME``):

===================  ===============================================================================
file                 content
===================  ===============================================================================
``plan.json``        what every trial needs (the training config after ``set``, the sweep or study)
``sweep.yaml``       the sweep config as given (sweeps only)
``tune/``            Ray Tune's experiment (``--resume`` restores it)
``runs/<trial>/``    each trial's ``agents.train`` run folder, kept (``trial_<id>``, ``trial_<id>_seed<s>``
                     with ``seeds_per_trial`` above 1, or ``seed<s>`` in a study)
``trials.csv/json``  a sweep's table: every trial, best first
``best.yaml``        the best trial's config, which ``python -m agents.train --config`` takes as it is
``study.csv/json``   a study's table: every seed, and the distribution
===================  ===============================================================================

A killed sweep continues with ``--resume``: finished trials are kept, unfinished ones continue from their run
folder (``agents.train``'s resume: the saved model, the next block of env seeds), and the search goes on.
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from agents.common import (
    DEFAULT_CONFIG,
    apply_overrides,
    atomic_write_text,
    check_parent_folder,
    load_config,
    read_json_document,
    validate_config,
)
from agents.evaluate import EVAL_SEED, HoverCriterion, evaluate_controller, metrics_document, write_metrics
from quadcopter_env.params import CONFIG_DIR, read_yaml_mapping

#: The shipped sweep config.
DEFAULT_SWEEP = CONFIG_DIR / "sweep_ppo_hover.yaml"
#: Objective of a trial that has not met the criterion, before its penalty: above any trial's training clock.
UNMET_S = 10_000.0
#: The keys of a sweep config, with their defaults (``None``: required).
SWEEP_KEYS: dict[str, Any] = {
    "config": None,
    "set": [],
    "search": None,
    "search_algorithm": "optuna",
    "num_samples": 10,
    "max_concurrent_trials": None,
    "scheduler": {"type": "none"},
    "seed": 0,
    "seeds_per_trial": 1,
    "evaluate_base_first": False,
}
DISTRIBUTIONS = ("uniform", "loguniform", "int", "choice", "grid")
SEARCH_ALGORITHMS = ("optuna", "random")
TIME_ATTRS = ("train_seconds", "timesteps")
SCHEDULER_KEYS = {
    "asha": {"time_attr": "train_seconds", "max_t": None, "grace_period": None, "reduction_factor": 3},
    "median": {"time_attr": "train_seconds", "grace_period": None, "min_samples_required": 3},
    "none": {},
}
#: A sweep table's per-seed columns (with ``seeds_per_trial`` above 1).
SEED_COLUMNS = ("seeds", "seed_criterion_seconds", "seed_criterion_timesteps", "seed_best_successes", "seed_status")
#: Object store of a Ray started by this command: trials pass only small results, so keep shared memory small.
LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2


class SweepConfigError(ValueError):
    """A sweep config, seed list or option that cannot run; the message names the thing and the fix."""


# ----------------------------------------------------------------------------------------------------
# The plan: what every trial needs, checked before Ray starts


@dataclasses.dataclass
class Plan:
    """A sweep or a study, as the trials and ``--resume`` read it from ``plan.json``."""

    kind: str  #: "sweep" or "study"
    folder: str  #: the sweep folder (absolute)
    base: dict[str, Any]  #: the training config every trial starts from, after the overrides
    config_path: str  #: the training config file (for each run's command.txt)
    overrides: list[str]  #: the overrides applied to it
    stop_at_criterion: bool = False  #: studies: train until the stop threshold instead of the whole budget
    search: dict[str, Any] = dataclasses.field(default_factory=dict)  #: sweeps: the checked search space
    sweep: dict[str, Any] = dataclasses.field(default_factory=dict)  #: sweeps: the other sweep settings
    seeds: list[int] = dataclasses.field(default_factory=list)  #: studies: the training seeds

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2) + "\n"

    @classmethod
    def read(cls, folder: Path) -> Plan:
        path = folder / "plan.json"
        if not path.is_file():
            raise SweepConfigError(f"--resume {folder}: not a sweep folder of agents.sweep (it has no plan.json)")
        return cls(**json.loads(path.read_text()))


def with_values(config: Mapping[str, Any], values: Mapping[str, Any], source: str = "the trial") -> dict[str, Any]:
    """``config`` with each dotted key of ``values`` set (``policy_kwargs.log_std_init``), validated."""
    config = copy.deepcopy(dict(config))
    for key, value in values.items():
        *parents, leaf = key.split(".")
        node = config
        for part in parents:
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise SweepConfigError(f"{source}: {part!r} is not a mapping, so it has no key {leaf!r}")
            node = child
        node[leaf] = _plain(value)
    return validate_config(config, source=source)


def _plain(value: Any) -> Any:
    """Tune's samples as plain Python values (NumPy scalars would not pass the config's type checks)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def check_training_config(config: Mapping[str, Any], source: str) -> None:
    """What ``agents.train`` checks before training (env keywords, seeds, stop threshold), as a one-line error."""
    from agents.train import check_config

    try:
        check_config(config)
    except (ValueError, TypeError) as err:
        raise SweepConfigError(f"{source}: {err}") from err


def parse_seeds(text: str) -> list[int]:
    """``0-9``, ``0,3,5`` or ``0-4,7``: the training seeds of a study."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            lo, sep, hi = part.strip().partition("-")
            first, last = int(lo), int(hi) if sep else int(lo)
            if last < first:
                raise ValueError
            seeds.extend(range(first, last + 1))
    except ValueError:
        raise SweepConfigError(f"--seeds takes a range or list such as 0-9 or 0,3,5; got {text!r}") from None
    if len(set(seeds)) != len(seeds):
        raise SweepConfigError(f"--seeds {text}: a seed is listed twice")
    return seeds


def check_search_space(search: Any, base: Mapping[str, Any], algorithm: str, source: str) -> dict[str, Any]:
    """The search space, each entry checked: known kind, sound range, and every value a valid config."""
    if not isinstance(search, Mapping) or not search:
        raise SweepConfigError(
            f"{source}: search must map config keys to distributions, e.g. learning_rate: {{loguniform: [1.0e-3, "
            f"1.0e-2]}}; got {search!r}"
        )
    checked = {}
    for key, spec in search.items():
        where = f"{source}: search.{key}"
        if not (isinstance(spec, Mapping) and len(spec) == 1 and next(iter(spec)) in DISTRIBUTIONS):
            raise SweepConfigError(f"{where} must be one of {{{': ..., '.join(DISTRIBUTIONS)}: ...}}, got {spec!r}")
        kind, args = next(iter(spec.items()))
        if kind in ("choice", "grid"):
            if not isinstance(args, list) or not args:
                raise SweepConfigError(f"{where}: {kind} takes a non-empty list of values, got {args!r}")
            if kind == "grid" and algorithm != "random":
                raise SweepConfigError(f"{where}: grid entries need search_algorithm: random (use choice with optuna)")
            candidates = list(args)
        else:
            numbers = (int,) if kind == "int" else (int, float)
            if not (
                isinstance(args, list)
                and len(args) == 2
                and all(isinstance(a, numbers) and not isinstance(a, bool) for a in args)
            ):
                what = "two integers" if kind == "int" else "two numbers (write exponents with a dot: 1.0e-3)"
                raise SweepConfigError(f"{where}: {kind} takes [low, high], {what}; got {args!r}")
            low, high = args
            if not low < high:
                raise SweepConfigError(f"{where}: {kind} needs low < high, got [{low}, {high}]")
            if kind == "loguniform" and low <= 0:
                raise SweepConfigError(f"{where}: loguniform needs 0 < low, got [{low}, {high}]")
            candidates = [low, high] if kind == "int" else [float(low), float(high)]
        for value in candidates:
            try:
                config = with_values(base, {key: value}, source=f"{where} = {value!r}")
            except ValueError as err:
                raise SweepConfigError(str(err)) from None
            check_training_config(config, f"{where} = {value!r}")
        checked[key] = {kind: args}
    return checked


def check_scheduler(spec: Any, source: str) -> dict[str, Any]:
    if not isinstance(spec, Mapping) or spec.get("type") not in SCHEDULER_KEYS:
        raise SweepConfigError(
            f"{source}: scheduler must be a mapping with type {' | '.join(SCHEDULER_KEYS)}, got {spec!r}"
        )
    kind = spec["type"]
    known = SCHEDULER_KEYS[kind]
    unknown = sorted(set(spec) - {"type", *known})
    if unknown:
        raise SweepConfigError(f"{source}: unknown key(s) {unknown} in scheduler; {kind} takes {', '.join(known)}")
    out = {"type": kind, **known, **{k: v for k, v in spec.items() if k != "type"}}
    missing = [k for k, v in out.items() if v is None]
    if missing:
        raise SweepConfigError(f"{source}: scheduler {kind} needs {', '.join(missing)}")
    if kind != "none" and out["time_attr"] not in TIME_ATTRS:
        raise SweepConfigError(f"{source}: scheduler.time_attr must be one of {', '.join(TIME_ATTRS)}")
    for key in ("max_t", "grace_period", "reduction_factor", "min_samples_required"):
        value = out.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float)) or value <= 0):
            raise SweepConfigError(f"{source}: scheduler.{key} must be a positive number, got {value!r}")
    if kind == "asha" and not (out["grace_period"] <= out["max_t"] and out["reduction_factor"] > 1):
        raise SweepConfigError(f"{source}: scheduler asha needs grace_period <= max_t and reduction_factor > 1")
    return out


def plan_sweep(path: Path, extra_overrides: Sequence[str], folder: Path, **options: Any) -> Plan:
    """Read and check a sweep config (and the training config it names) without starting Ray."""
    if not path.is_file():
        raise SweepConfigError(f"sweep config {path} does not exist (the shipped one is {DEFAULT_SWEEP})")
    try:
        raw = dict(read_yaml_mapping(path, "sweep settings"))
    except ValueError as err:
        raise SweepConfigError(str(err)) from None
    source = str(path)
    unknown = sorted(set(raw) - set(SWEEP_KEYS))
    if unknown:
        hint = " (a training config? give --seeds for a study)" if "n_timesteps" in raw else ""
        raise SweepConfigError(f"unknown key(s) {unknown} in {source}{hint}; known keys: {', '.join(SWEEP_KEYS)}")
    sweep = {**copy.deepcopy(SWEEP_KEYS), **raw, **{k: v for k, v in options.items() if v is not None}}
    missing = [k for k, v in sweep.items() if v is None and k not in ("max_concurrent_trials",)]
    if missing:
        raise SweepConfigError(f"{source} is missing the key(s) {', '.join(missing)}")
    if sweep["search_algorithm"] not in SEARCH_ALGORITHMS:
        raise SweepConfigError(f"{source}: search_algorithm must be one of {', '.join(SEARCH_ALGORITHMS)}")
    for key in ("num_samples", "max_concurrent_trials", "seed", "seeds_per_trial"):
        value = sweep[key]
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < (key != "seed")):
            raise SweepConfigError(
                f"{source}: {key} must be a {'non-negative' if key == 'seed' else 'positive'} integer, got {value!r}"
            )
    if not (isinstance(sweep["set"], list) and all(isinstance(s, str) for s in sweep["set"])):
        raise SweepConfigError(f"{source}: set must be a list of KEY=VALUE strings, got {sweep['set']!r}")
    sweep["scheduler"] = check_scheduler(sweep["scheduler"], source)
    config_path = (path.parent / str(sweep["config"])).resolve()
    overrides = [*sweep["set"], *extra_overrides]
    base = _base_config(config_path, overrides, source)
    search = check_search_space(sweep.pop("search"), base, sweep["search_algorithm"], source)
    k = sweep["seeds_per_trial"]
    if k > 1:
        if "seed" in search:
            raise SweepConfigError(f"{source}: seeds_per_trial {k} trains seeds seed..seed+{k - 1}: do not search seed")
        for seed in trial_seeds(base, k):
            check_training_config(with_values(base, {"seed": seed}), f"{source}: seeds_per_trial {k}: seed {seed}")
    if not isinstance(sweep["evaluate_base_first"], bool):
        raise SweepConfigError(f"{source}: evaluate_base_first must be true or false")
    sweep["points_to_evaluate"] = [base_values(base, search, source)] if sweep["evaluate_base_first"] else []
    return Plan("sweep", str(folder), base, str(config_path), overrides, search=search, sweep=sweep)


def base_values(base: Mapping[str, Any], search: Mapping[str, Any], source: str) -> dict[str, Any]:
    """The training config's own value of every search key, each checked to lie in its distribution."""
    values = {}
    for key, spec in search.items():
        node: Any = base
        for part in key.split("."):
            if not (isinstance(node, Mapping) and part in node):
                raise SweepConfigError(f"{source}: evaluate_base_first: the training config sets no {key}")
            node = node[part]
        kind, args = next(iter(spec.items()))
        inside = node in args if kind in ("choice", "grid") else args[0] <= node <= args[1]
        if not inside:
            raise SweepConfigError(
                f"{source}: evaluate_base_first: the training config's {key} = {node!r} lies outside {spec}"
            )
        values[key] = node
    return values


def plan_study(path: Path, seeds: Sequence[int], overrides: Sequence[str], folder: Path, stop: bool) -> Plan:
    """Check a training config and every seed of a study without starting Ray."""
    base = _base_config(path.resolve(), overrides, "--config")
    for seed in seeds:
        check_training_config(with_values(base, {"seed": seed}), f"--seeds: seed {seed}")
    return Plan(
        "study", str(folder), base, str(path.resolve()), list(overrides), stop_at_criterion=stop, seeds=list(seeds)
    )


def _base_config(path: Path, overrides: Sequence[str], source: str) -> dict[str, Any]:
    try:
        base = apply_overrides(load_config(path), overrides)
    except (ValueError, FileNotFoundError) as err:
        raise SweepConfigError(f"{source}: {err}") from None
    check_training_config(base, source)
    return base


# ----------------------------------------------------------------------------------------------------
# One trial: one agents.train run reporting to Tune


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


def trial_seeds(base: Mapping[str, Any], k: int) -> list[int]:
    """The training seeds of every sweep trial: the config's seed and the k - 1 after it."""
    first = int(base.get("seed", 0))
    return list(range(first, first + k))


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
    from agents.train import TrainingSummary, train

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
        sets = [*plan.overrides, *(f"{k}={json.dumps(_plain(v))}" for k, v in values.items())]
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


# ----------------------------------------------------------------------------------------------------
# Running on Ray Tune


def _require_ray() -> None:
    try:
        import ray  # noqa: F401
        from ray import tune  # noqa: F401
    except ImportError:
        raise SweepConfigError("agents.sweep needs the sweep extra: pip install -e '.[sweep]'") from None


def _search_space(plan: Plan) -> dict[str, Any]:
    from ray import tune

    if plan.kind == "study":
        return {"seed": tune.grid_search(plan.seeds)}
    space = {}
    for key, spec in plan.search.items():
        kind, args = next(iter(spec.items()))
        space[key] = {
            "uniform": lambda a: tune.uniform(*a),
            "loguniform": lambda a: tune.loguniform(*a),
            "int": lambda a: tune.randint(a[0], a[1] + 1),
            "choice": tune.choice,
            "grid": tune.grid_search,
        }[kind](args)
    return space


def _tune_config(plan: Plan, concurrency: int | None) -> Any:
    from ray import tune

    if plan.kind == "study":
        return tune.TuneConfig(
            metric="objective",
            mode="min",
            num_samples=1,
            max_concurrent_trials=concurrency,
            trial_dirname_creator=_trial_dirname,
        )
    sweep = plan.sweep
    search_alg = None
    if sweep["search_algorithm"] == "optuna":
        try:
            from ray.tune.search.optuna import OptunaSearch

            search_alg = OptunaSearch(seed=sweep["seed"], points_to_evaluate=sweep["points_to_evaluate"] or None)
        except (ImportError, AssertionError):
            raise SweepConfigError("search_algorithm: optuna needs optuna: pip install -e '.[sweep]'") from None
    else:
        from ray.tune.search.basic_variant import BasicVariantGenerator

        # Given as an instance, it limits the trials at once itself (Tune's max_concurrent_trials would not).
        search_alg = BasicVariantGenerator(
            random_state=sweep["seed"],
            max_concurrent=concurrency or sweep["max_concurrent_trials"] or 0,
            points_to_evaluate=sweep["points_to_evaluate"] or None,
        )
    spec = dict(sweep["scheduler"])
    kind = spec.pop("type")
    scheduler = None
    if kind == "asha":
        from ray.tune.schedulers import ASHAScheduler

        scheduler = ASHAScheduler(**spec)
    elif kind == "median":
        from ray.tune.schedulers import MedianStoppingRule

        scheduler = MedianStoppingRule(**spec)
    return tune.TuneConfig(
        metric="objective",
        mode="min",
        search_alg=search_alg,
        scheduler=scheduler,
        num_samples=sweep["num_samples"],
        max_concurrent_trials=concurrency or sweep["max_concurrent_trials"],
        trial_dirname_creator=_trial_dirname,
    )


def _trial_dirname(trial: Any) -> str:
    return f"trial_{trial.trial_id}"


def _trainable(plan: Plan) -> Any:
    from ray import tune

    return tune.with_resources(tune.with_parameters(run_trial, plan=dataclasses.asdict(plan)), {"cpu": 1})


def run_tune(plan: Plan, *, resume: bool, concurrency: int | None = None, verbose: int = 1) -> list[dict[str, Any]]:
    """Run (or continue) the plan's Tune experiment; every trial's last result, its values and its state."""
    from ray import tune

    experiment = Path(plan.folder) / "tune"
    if resume:
        tuner = tune.Tuner.restore(str(experiment), _trainable(plan), resume_unfinished=True, resume_errored=True)
    else:
        # A sweep trial's runs end themselves at the criterion (so their metrics.json say so), not by Tune's stop.
        tuner = tune.Tuner(
            _trainable(plan),
            param_space=_search_space(plan),
            tune_config=_tune_config(plan, concurrency),
            run_config=tune.RunConfig(name="tune", storage_path=str(Path(plan.folder)), verbose=verbose),
        )
    grid = tuner.fit()
    trials = []
    for result in grid:
        trials.append(
            {
                "trial": Path(result.path).name,
                "values": {k: _plain(v) for k, v in (result.config or {}).items()},
                "metrics": dict(result.metrics or {}),
                "error": None if result.error is None else str(result.error).strip().splitlines()[-1],
            }
        )
    return trials


def start_ray(address: str | None, cpus: int | None) -> bool:
    """Join the cluster at ``address``, or start Ray on this machine; whether this call started it."""
    import ray

    if ray.is_initialized():
        return False
    if address:
        ray.init(address=address)
    else:
        ray.init(address="local", num_cpus=cpus, include_dashboard=False, object_store_memory=LOCAL_OBJECT_STORE_BYTES)
    return True


# ----------------------------------------------------------------------------------------------------
# Tables


def trial_status(trial: Mapping[str, Any], seeds_per_trial: int = 1) -> str:
    """How a trial ended: criterion_met, finished (its budget), early_stopped (by the scheduler), error, ..."""
    if trial["error"]:
        return "error"
    metrics = trial["metrics"]
    status = metrics.get("status", "not_started")
    complete = len(metrics.get("seeds", [None])) >= seeds_per_trial
    if complete and metrics.get("criterion_met"):
        return "criterion_met"
    if status == "running" or not complete:
        return "early_stopped"
    return "finished" if status == "stopped_at_criterion" else status  # k seeds, too few of them met


def _rank_key(row: Mapping[str, Any]) -> float:
    """Rows best first; a trial stopped before its last seed ranks after every trial that met the criterion."""
    score = row["objective"]
    if score is None:
        return math.inf
    return score + UNMET_S if row["status"] == "early_stopped" and score < UNMET_S else score


def sweep_rows(plan: Plan, trials: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per trial, best first."""
    k = int(plan.sweep.get("seeds_per_trial", 1))
    rows = []
    for trial in trials:
        m = trial["metrics"]
        status = trial_status(trial, k)
        per_seed = {key: m.get(key) for key in SEED_COLUMNS} if k > 1 else {}
        if per_seed and status == "early_stopped":  # Tune ended the seed at hand inside a report made "running"
            per_seed["seed_status"] = ["early_stopped" if s == "running" else s for s in per_seed["seed_status"]]
        run_dir = Path(plan.folder) / "runs" / trial["trial"]
        rows.append(
            {
                "trial": trial["trial"],
                "status": status,
                "objective": _round(m.get("objective"), 3),
                "criterion_seconds": _round(m.get("criterion_seconds"), 2),
                "criterion_timesteps": m.get("criterion_timesteps"),
                "best_successes": m.get("best_successes"),
                "evaluations": m.get("evaluations"),
                "timesteps": m.get("total_timesteps", m.get("timesteps")),
                "train_seconds": _round(m.get("total_train_seconds", m.get("train_seconds")), 2),
                **per_seed,
                **{key: trial["values"].get(key) for key in plan.search},
                "run_dir": str(run_dir if k == 1 else f"{run_dir}_seed{trial_seeds(plan.base, k)[0]}"),
                "error": trial["error"],
            }
        )
    rows.sort(key=_rank_key)
    return [{"rank": rank, **row} for rank, row in enumerate(rows, 1)]


def study_rows(plan: Plan, trials: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """One row per seed, in seed order."""
    rows = []
    for trial in trials:
        m = trial["metrics"]
        rows.append(
            {
                "seed": trial["values"].get("seed"),
                "status": "error" if trial["error"] else m.get("status", "not_started"),
                "criterion_seconds": _round(m.get("criterion_seconds"), 2),
                "criterion_timesteps": m.get("criterion_timesteps"),
                "timesteps": m.get("timesteps"),
                "train_seconds": _round(m.get("train_seconds"), 2),
                "final_successes": m.get("final_successes"),
                "final_passed": m.get("final_passed"),
                "final_ss_error_mean_m": m.get("final_ss_error_mean_m"),
                "run_dir": str(Path(plan.folder) / "runs" / f"seed{trial['values'].get('seed')}"),
                "error": trial["error"],
            }
        )
    return sorted(rows, key=lambda r: r["seed"])


def distribution(values: Sequence[float | None]) -> dict[str, Any]:
    """Median, quartiles and extremes of the values that exist (``n``: how many do)."""
    present = [v for v in values if v is not None]
    if not present:
        return {"n": 0, "median": None, "q1": None, "q3": None, "min": None, "max": None}
    q1, median, q3 = (float(x) for x in np.percentile(present, [25, 50, 75]))
    return {
        "n": len(present),
        "median": median,
        "q1": q1,
        "q3": q3,
        "min": float(min(present)),
        "max": float(max(present)),
    }


def study_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    required = HoverCriterion().required_successes(100)
    return {
        "seeds": len(rows),
        "criterion_met": sum(r["criterion_seconds"] is not None for r in rows),
        "final_passed": sum(bool(r["final_passed"]) for r in rows),
        "criterion_seconds": distribution([r["criterion_seconds"] for r in rows]),
        "criterion_timesteps": distribution([r["criterion_timesteps"] for r in rows]),
        "train_seconds": distribution([r["train_seconds"] for r in rows]),
        "final_successes": distribution([r["final_successes"] for r in rows]),
        "final_ss_error_mean_m": distribution([r["final_ss_error_mean_m"] for r in rows]),
        "required_successes": required,
    }


def text_table(rows: Sequence[Mapping[str, Any]], columns: Sequence[str]) -> str:
    cells = [[_cell(row.get(c)) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in cells)) if cells else len(c) for i, c in enumerate(columns)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(columns, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in cells]
    return "\n".join(lines)


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, list):
        return "/".join(_cell(_round(v, 1) if isinstance(v, float) else v) for v in value)
    if isinstance(value, float):
        return f"{value:,.1f}" if abs(value) >= 1000 else f"{value:.4g}"
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10_000:
        return f"{value:,}"
    return str(value)


def _round(value: float | None, digits: int) -> float | None:
    return None if value is None else round(float(value), digits)


def write_csv(path: Path, rows: Sequence[Mapping[str, Any]]) -> None:
    columns = list(dict.fromkeys(k for row in rows for k in row))
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        writer.writerows(rows)


def write_best_config(plan: Plan, row: Mapping[str, Any]) -> Path:
    """The best trial's resolved config as ``best.yaml``, which ``agents.train --config`` takes as it is."""
    config = load_config(Path(row["run_dir"]) / "config.yaml")
    met = row["criterion_seconds"] is not None
    result = (
        f"the hover criterion first met after {row['criterion_timesteps']:,} env steps, {row['criterion_seconds']} s"
        if met
        else f"no trial met the hover criterion; best evaluation {row['best_successes']} hovering"
    )
    if "seeds" in row:  # several seeds per trial: the figures are their median
        seconds = "/".join(_cell(_round(v, 2)) for v in row["seed_criterion_seconds"])
        result += f" (median of seeds {', '.join(map(str, row['seeds']))}: {seconds} s)"
    values = ", ".join(f"{k}={row[k]!r}" for k in plan.search)
    header = (
        f"# Best trial of the sweep in {plan.folder} ({row['trial']}): {result}.\n"
        f"# Its values: {values}\n# Train it with: python -m agents.train --config <this file>\n"
    )
    path = Path(plan.folder) / "best.yaml"
    atomic_write_text(path, header + yaml.safe_dump(config, sort_keys=False))
    return path


def mark_early_stopped(plan: Plan, rows: Sequence[Mapping[str, Any]]) -> None:
    """Mark the runs the scheduler ended as ``"early_stopped"`` in their ``metrics.json``.

    Tune ends such a trial inside its report, so its run never writes how it ended and would stay
    ``"running"``; the driver records it for the run folders it can see (on a cluster, those of this machine).
    """
    runs = Path(plan.folder) / "runs"
    for row in rows:
        if row["status"] != "early_stopped":
            continue
        for run_dir in [runs / row["trial"], *runs.glob(f"{row['trial']}_seed*")]:
            path = run_dir / "metrics.json"
            if not path.is_file():
                continue
            document = read_json_document(path)
            if document.get("training", {}).get("status") == "running":
                document["training"]["status"] = "early_stopped"
                atomic_write_text(path, json.dumps(document, indent=2) + "\n")


def report_sweep(plan: Plan, trials: Sequence[Mapping[str, Any]], extra: Mapping[str, Any]) -> list[dict[str, Any]]:
    folder = Path(plan.folder)
    rows = sweep_rows(plan, trials)
    mark_early_stopped(plan, rows)
    columns = [
        "rank",
        "trial",
        "status",
        "objective",
        "criterion_seconds",
        "criterion_timesteps",
        "best_successes",
        "timesteps",
        "train_seconds",
        *(SEED_COLUMNS if plan.sweep.get("seeds_per_trial", 1) > 1 else ()),
        *plan.search,
    ]
    print(text_table(rows, columns))
    print(objective_note())
    write_csv(folder / "trials.csv", rows)
    atomic_write_text(folder / "trials.json", json.dumps({**extra, "trials": rows}, indent=2) + "\n")
    print(f"wrote {folder / 'trials.csv'} and {folder / 'trials.json'}")
    if rows and rows[0]["objective"] is not None:
        print(f"best trial {rows[0]['trial']}: wrote {write_best_config(plan, rows[0])}")
    return rows


def report_study(plan: Plan, trials: Sequence[Mapping[str, Any]], extra: Mapping[str, Any]) -> dict[str, Any]:
    folder = Path(plan.folder)
    rows = study_rows(plan, trials)
    summary = study_summary(rows)
    columns = [
        "seed",
        "status",
        "criterion_seconds",
        "criterion_timesteps",
        "timesteps",
        "train_seconds",
        "final_successes",
        "final_passed",
        "final_ss_error_mean_m",
    ]
    print(text_table(rows, columns))
    stats = [
        {"figure": key, **summary[key]}
        for key in ("criterion_seconds", "criterion_timesteps", "final_successes", "final_ss_error_mean_m")
    ]
    print(text_table(stats, ["figure", "n", "median", "q1", "q3", "min", "max"]))
    print(
        f"criterion met by {summary['criterion_met']} of {summary['seeds']} seeds; "
        f"{summary['final_passed']} of {summary['seeds']} pass on fresh seeds"
    )
    write_csv(folder / "study.csv", rows)
    document = {**extra, "summary": summary, "seeds": rows}
    atomic_write_text(folder / "study.json", json.dumps(document, indent=2) + "\n")
    print(f"wrote {folder / 'study.csv'} and {folder / 'study.json'}")
    return document


# ----------------------------------------------------------------------------------------------------
# Command line


def _new_folder(output_dir: Path, name: str | None, default: str) -> Path:
    try:
        check_parent_folder(output_dir, "--output-dir")
    except FileExistsError as err:
        raise SweepConfigError(str(err)) from None
    path = output_dir / (name or f"{default}-{time.strftime('%Y%m%d-%H%M%S')}")
    if path.exists():
        raise SweepConfigError(f"sweep folder {path} exists: pick another --name, or continue it with --resume")
    return path.resolve()


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the command line; returns the sweep's rows or the study's document (and the folder)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="python -m agents.sweep", description=__doc__.split("\n\n")[0], epilog=objective_note()
    )
    parser.add_argument(
        "--config",
        type=Path,
        help=f"sweep config, or with --seeds a training config "
        f"(default {DEFAULT_SWEEP.name}, or {DEFAULT_CONFIG.name} with --seeds)",
    )
    parser.add_argument("--seeds", help="a study: train the training config once per seed (0-9, 0,3,5)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override for every trial")
    parser.add_argument("--stop-at-criterion", action="store_true", help="study: stop each seed at the threshold")
    parser.add_argument("--num-samples", type=int, help="sweep: trials to run (overrides the config's)")
    parser.add_argument("--max-concurrent", type=int, metavar="N", help="trials at once (default: one per CPU)")
    parser.add_argument("--output-dir", type=Path, default=Path("sweeps"), help="parent of the sweep folder")
    parser.add_argument("--name", help="name of the sweep folder (default: config-time)")
    parser.add_argument("--resume", type=Path, metavar="FOLDER", help="continue the sweep or study in this folder")
    parser.add_argument("--address", help="join the Ray cluster at this address (default: start Ray here)")
    parser.add_argument("--cpus", type=int, help="local Ray: CPUs to use, one per trial at once (default: all)")
    args = parser.parse_args(argv)

    try:
        if args.max_concurrent is not None and args.max_concurrent < 1:
            raise SweepConfigError(f"--max-concurrent must be at least 1, got {args.max_concurrent}")
        if args.cpus is not None and args.cpus < 1:
            raise SweepConfigError(f"--cpus must be at least 1 (every trial trains on one CPU), got {args.cpus}")
        if args.cpus is not None and args.address:
            raise SweepConfigError(
                "--cpus sets the CPUs of the Ray this command starts; with --address the trials use the "
                "cluster's: leave out --cpus"
            )
        if args.resume is not None:
            if args.config or args.seeds or args.set:
                raise SweepConfigError("--resume continues a sweep as it was planned: give no --config/--seeds/--set")
            plan = Plan.read(args.resume)
        elif args.seeds is not None:
            config = args.config or DEFAULT_CONFIG
            seeds = parse_seeds(args.seeds)
            folder = _new_folder(args.output_dir, args.name, f"{config.stem}-seeds{args.seeds.replace(',', '_')}")
            plan = plan_study(config, seeds, args.set, folder, args.stop_at_criterion)
        else:
            if args.stop_at_criterion:
                raise SweepConfigError(
                    "--stop-at-criterion is for studies (--seeds); sweep trials end at the criterion"
                )
            config = args.config or DEFAULT_SWEEP
            folder = _new_folder(args.output_dir, args.name, config.stem)
            plan = plan_sweep(config, args.set, folder, num_samples=args.num_samples)
        _require_ray()
        if args.resume is not None:
            from ray import tune

            if not tune.Tuner.can_restore(str(args.resume / "tune")):
                raise SweepConfigError(f"--resume {args.resume}: Tune saved no experiment in it to restore")
    except SweepConfigError as err:
        parser.error(str(err))

    folder = Path(plan.folder)
    if args.resume is None:
        folder.mkdir(parents=True)
        atomic_write_text(folder / "plan.json", plan.to_json())
        if plan.kind == "sweep":
            shutil.copyfile(args.config or DEFAULT_SWEEP, folder / "sweep.yaml")
    load_before, started = os.getloadavg()[0], time.perf_counter()
    print(objective_note(), flush=True)  # the key to the objective column of Tune's table
    owns_ray = start_ray(args.address, args.cpus)
    try:
        import ray

        cpus = int(ray.cluster_resources().get("CPU", 1))
        trials = run_tune(plan, resume=args.resume is not None, concurrency=args.max_concurrent)
    finally:
        if owns_ray:
            ray.shutdown()
    extra = {
        "command": " ".join(["python -m agents.sweep", *argv]),
        "wall_seconds": round(time.perf_counter() - started, 1),
        "ray_cpus": cpus,
        "load_average_1min_before": round(load_before, 2),
        "load_average_1min_after": round(os.getloadavg()[0], 2),
    }
    print(
        f"{len(trials)} trials in {extra['wall_seconds']} s on {cpus} CPUs "
        f"(load {extra['load_average_1min_before']} before, {extra['load_average_1min_after']} after)"
    )
    out = {"rows": report_sweep(plan, trials, extra)} if plan.kind == "sweep" else report_study(plan, trials, extra)
    print(f"sweep folder: {folder}")
    return {**out, "folder": folder}


if __name__ == "__main__":
    main()
