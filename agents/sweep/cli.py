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

The parts, one module each: :mod:`agents.sweep.plan` (the plan, checked before Ray starts),
:mod:`agents.sweep.trial` (one trial and its objective), :mod:`agents.sweep.tune` (running on Ray Tune),
:mod:`agents.sweep.tables` (the tables and ``best.yaml``); this module is the command.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agents.cli import OneLineParser
from agents.config import DEFAULT_CONFIG
from agents.files import atomic_write_text, check_parent_folder
from agents.sweep.plan import DEFAULT_SWEEP, Plan, SweepConfigError, parse_seeds, plan_study, plan_sweep
from agents.sweep.tables import distribution, report_study, report_sweep
from agents.sweep.trial import UNMET_S, failure_penalty, median_objective, objective, objective_note
from agents.sweep.tune import LOCAL_OBJECT_STORE_BYTES, require_ray, run_tune, start_ray

__all__ = [
    "DEFAULT_SWEEP",
    "LOCAL_OBJECT_STORE_BYTES",
    "UNMET_S",
    "Plan",
    "SweepConfigError",
    "distribution",
    "failure_penalty",
    "main",
    "median_objective",
    "objective",
    "objective_note",
    "parse_seeds",
    "plan_study",
    "plan_sweep",
    "run_tune",
    "start_ray",
]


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
    parser = OneLineParser(prog="python -m agents.sweep", description=__doc__.split("\n\n")[0], epilog=objective_note())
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
        require_ray()
        if args.resume is not None:
            from ray import tune

            if not tune.Tuner.can_restore(str(args.resume / "tune")):
                raise SweepConfigError(f"--resume {args.resume}: Tune saved no experiment in it to restore")
    except SweepConfigError as err:
        parser.fail(str(err))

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
