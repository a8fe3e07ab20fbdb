"""``agents.sweep`` on Ray Tune: the search space, the search algorithm and scheduler, the trainable, and the
Ray this command starts (or the cluster it joins)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

from agents.sweep.plan import Plan, SweepConfigError, plain_value
from agents.sweep.trial import run_trial

#: Object store of a Ray started by this command: trials pass only small results, so keep shared memory small.
LOCAL_OBJECT_STORE_BYTES = 256 * 1024**2


def require_ray() -> None:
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
                "values": {k: plain_value(v) for k, v in (result.config or {}).items()},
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
