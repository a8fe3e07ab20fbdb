"""The plan of an ``agents.sweep`` sweep or study: what every trial needs (``plan.json``), read from a sweep
config or a seed list and checked before Ray starts."""

from __future__ import annotations

import copy
import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.config import apply_overrides, load_config, set_dotted_key, validate_config
from quadcopter_env.physics.params import CONFIG_DIR, read_yaml_mapping

#: The shipped sweep config.
DEFAULT_SWEEP = CONFIG_DIR / "sweep_ppo_hover.yaml"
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


class SweepConfigError(ValueError):
    """A sweep config, seed list or option that cannot run; the message names the thing and the fix."""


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
        try:
            set_dotted_key(config, key, plain_value(value))
        except ValueError as err:
            raise SweepConfigError(f"{source}: {err}") from None
    return validate_config(config, source=source)


def trial_seeds(base: Mapping[str, Any], k: int) -> list[int]:
    """The training seeds of every sweep trial: the config's seed and the k - 1 after it."""
    first = int(base.get("seed", 0))
    return list(range(first, first + k))


def plain_value(value: Any) -> Any:
    """Tune's samples as plain Python values (NumPy scalars would not pass the config's type checks)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [plain_value(v) for v in value]
    return value


def check_training_config(config: Mapping[str, Any], source: str) -> None:
    """What ``agents.train`` checks before training (env keywords, seeds, stop threshold), as a one-line error."""
    from agents.train.setup import check_config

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
