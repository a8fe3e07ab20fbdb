"""Evaluate a trained run or a baseline on its task's criterion and held-out suites, 100 episodes at once.

    python -m agents.evaluate runs/ppo_hover-seed0 lqr balanced    # table; into the run's metrics.json
    python -m agents.evaluate lqr -o lqr.json                       # a baseline writes metrics only if asked
    python -m agents.evaluate lqr --plot lqr.png                    # ... and a PNG of a few episodes
    python -m agents.evaluate lqr --set start_position_m=1.0        # env keywords, as for gym.make
    python -m agents.evaluate runs/ppo_hover_cf2x-seed0 lqr_lag --suite nominal robust   # or nominal,robust
    python -m agents.evaluate runs/ppo_hover_cf2x-seed0 lqr lqr_lag --suite all   # every suite each one can fly
    python -m agents.evaluate lqr_lag geometric --suite track track_robust --set model=cf2x   # the tracking suites
    python -m agents.evaluate runs/ppo_track_cf2x-seed0 geometric  # a tracking run: the track suite by default

**A run folder is code.** Loading one unpickles its ``vecnormalize.pkl`` and ``model.zip``, which runs whatever
its author put there, as running their script would: evaluate only run folders you made or trust.

**Criteria and suites are the tasks'.** A run is judged on its task's ``CRITERION`` (the default task's for a
task without one), 100 episodes by default, with the deterministic policy: the hover criterion and the tracking
criterion are defined, with their thresholds, in :mod:`quadcopter_env.tasks.hover` and
:mod:`quadcopter_env.tasks.track`. ``--suite`` flies any registered task's ``SUITES``: each a fixed set of env
keywords, a criterion and its own held-out first seed (:class:`quadcopter_env.tasks.criteria.Suite`).
``python -m agents.evaluate --list-suites`` prints every one, with its task, first seed and keywords.

Each tracking table also counts the episodes that meet the criterion with a stricter 0.05 m RMS
(``rms < 0.05 m``, reported beside, not judged).

In every suite but ``nominal`` a run keeps its own controller keywords
(:func:`~agents.evaluate.suites.controller_keywords`: the action,
observation mode, action history, position error integral, delay, control rate) unless the suite fixes one. A run
the suite cannot fly is refused with one line: it was trained on another task than the suite's (a hover run's
observation lacks the tracking task's velocity error; a tracking run is not judged on hover), its observation
differs from the suite's, or the suite's model has another airframe layout than the run's (a '+' policy's four
actions would drive other motors of the X-layout cf2x; it is not remapped, since its observation, yaw and body
frame are the '+' frame's). Baselines are built for the suite's env (``lqr`` and ``lqr_lag`` read either
observation mode, and of a task's observation the hover blocks: they regulate to the moving reference without its
velocity; ``geometric`` reads the tracking task's velocity error block). ``--suite`` takes several names (``nominal
robust`` or ``nominal,robust``); ``all`` flies every suite, skipping with a one-line note each suite a controller
cannot fly, and ends with a table of successes per suite. Without ``--suite`` the suites follow the first run
folder's task (its ``DEFAULT_SUITES``, :func:`task_default_suites`: ``nominal`` for hover, ``track`` for
tracking; ``nominal`` for baselines alone). A run refused for its task is told which shipped training config
trains the suite's task (``--config configs/ppo_track_cf2x.yaml``): ``--set env.task`` alone would keep the
other task's reward weights. The suites and criteria are the tasks' own (:mod:`quadcopter_env.tasks.criteria`):
a registered task's ``SUITES`` are ``--suite`` names here.

**Overridden suites.** ``--set`` goes on top of every suite's keywords. A ``--set`` that changes what defines a
suite (one of its own keywords, its task's keywords or a perturbation: :func:`suite_overrides`) makes another
suite: its line says what was flown (the reference path described from the flown keywords, and the changed
keywords) and its results are printed and stored under a name that carries the change,
``track[reference=circle]`` (:func:`suite_label`), never under the suite's own name. Other keywords
(``episode_seconds``) keep the name; ``nominal`` is the controller's own env, so it keeps its name, and its
``env`` in ``metrics.json`` says what ``--set`` made of it.

**Where results go.** Into the first run folder's ``metrics.json`` (or ``--output``), section ``suites``: one
entry per suite, under its name or its overridden name (criterion, env keywords, results by controller,
skipped controllers), the suite's latest evaluation. The other sections are kept, ``evaluation`` (the final
evaluation of ``agents.train``) among them.

Episodes are seeded ``seed, seed + 1, ...``. The suites' seed ranges (:data:`MAX_SUITE_EPISODES` each) are
never used by training: training envs are seeded from the training seed (small numbers; ``agents.train``
refuses an overlap) and its periodic evaluation from :data:`VALIDATION_SEED`. All episodes fly in one
:class:`~quadcopter_env.envs.vector_env.QuadcopterVectorEnv`, so a controller sees one batch of observations per
control step.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.cli import OneLineParser, import_task_modules
from agents.config import parse_env_overrides
from agents.evaluate.report import (
    format_suite_summary,
    format_table,
    metrics_document,
    plot_rollouts,
    write_suite_metrics,
)
from agents.evaluate.rollouts import judge, rollout
from agents.evaluate.suites import (
    SUITE_NAMES,
    SuiteMismatchError,
    all_suites,
    controller_keywords,
    criteria,
    default_suites,
    describe_suite,
    suite_env_kwargs,
    suite_label,
    task_default_suites,
)
from agents.files import read_json_document
from agents.policies import (
    TRUST_NOTICE,
    Controller,
    baseline_names,
    check_layout,
    check_source,
    env_layout,
    load_controller,
)
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.tasks.criteria import (
    EVAL_SEED,
    MAX_SUITE_EPISODES,
    Evaluation,
    Suite,
)

# ----------------------------------------------------------------------------------------------------
# Command line


def suites_table() -> str:
    """Every registered task's suites, one Markdown row each: name, task, first seed, criterion, keywords."""
    rows = ["| suite | task | first seed | criterion | env keywords |", "|---|---|---:|---|---|"]
    for suite in all_suites().values():
        keywords = ", ".join(f"{k}={v!r}" for k, v in suite.env.items()) or "the controller's own"
        rows.append(f"| {suite.name} | {suite.task} | {suite.seed} | {suite.criterion} | {keywords} |")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> dict[str, Evaluation]:
    """Run the command line; returns the evaluations by controller name (``suite/name`` for several suites)."""
    parser = OneLineParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0], epilog=TRUST_NOTICE)
    parser.add_argument(
        "sources", nargs="*", help=f"run folders (from agents.train) and/or baselines: {', '.join(baseline_names())}"
    )
    parser.add_argument(
        "--suite",
        nargs="+",
        metavar="SUITE",
        help=f"one or more of {', '.join(SUITE_NAMES)} (space- or comma-separated), or all: every suite, each "
        "controller skipped with a note where it cannot fly (default: the first run folder's task's, "
        + ", ".join(f"{task}: {' '.join(names)}" for task, names in task_default_suites().items() if names)
        + "; nominal without a run folder)",
    )
    parser.add_argument(
        "--episodes",
        "-n",
        type=int,
        default=100,
        help=f"episodes per controller and suite (default 100, at most {MAX_SUITE_EPISODES})",
    )
    parser.add_argument("--seed", type=int, help=f"first episode seed (default: the suite's; nominal {EVAL_SEED})")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="env keyword override")
    parser.add_import_option(
        "import a module that registers a task (or is one), for --set task=NAME (a run imports its own)"
    )
    parser.add_argument(
        "--output",
        "-o",
        type=Path,
        help="metrics file to write, section suites (default: the first run folder's metrics.json; none)",
    )
    parser.add_argument("--plot", type=Path, metavar="PNG", help="also plot a few episodes of each controller")
    parser.add_argument("--plot-episodes", type=int, default=4, help="episodes per controller in the plot")
    parser.add_argument("--list-suites", action="store_true", help="print every registered suite and exit")
    args = parser.parse_args(argv)
    if args.list_suites:
        try:
            import_task_modules(args.imports)
        except (ValueError, TypeError, FileNotFoundError, ImportError) as err:
            parser.fail(str(err))
        print(suites_table())
        return {}

    try:
        import_task_modules(args.imports)
        suites, strict = parse_suites(default_suites(args.sources) if args.suite is None else args.suite)
        check_episodes(args.episodes)
        if not args.sources:
            raise ValueError(f"give at least one run folder or baseline ({', '.join(baseline_names())})")
        output = _check_outputs(args)
        overrides = parse_env_overrides(args.set)
        for source in args.sources:
            check_source(source)
        # Every controller and env, checked before any episode flies.
        plan, skipped = _plan(args.sources, suites, overrides, strict=strict)
        if not plan:
            reasons = "; ".join(skipped.values())
            raise ValueError(f"no controller can fly {', '.join(s.name for s in suites)}: {reasons}")
    except (ValueError, TypeError, FileNotFoundError, ImportError) as err:
        parser.fail(str(err))
    for (suite_name, name), reason in skipped.items():
        print(f"skipped {name} in suite {suite_name}: {reason}")

    labels = {suite.name: suite_label(suite, overrides) for suite in suites}
    judges = criteria()
    results: dict[str, list[Evaluation]] = {}
    rollouts, env_used = {}, {}
    for suite, name, controller, env_kwargs in plan:
        seed = suite.seed if args.seed is None else args.seed
        run = rollout(controller, env_kwargs, args.episodes, seed)
        results.setdefault(suite.name, []).append(judge(run, name=name, seed=seed, criterion=judges[suite.criterion]))
        rollouts[name if len(suites) == 1 else f"{labels[suite.name]}/{name}"] = run
        env_used.setdefault(suite.name, env_kwargs)
    flown = [suite for suite in suites if suite.name in results]
    for suite in flown:
        if len(suites) > 1 or suite.name != "nominal":
            first = suite.seed if args.seed is None else args.seed
            description = describe_suite(suite, env_used[suite.name], overrides)
            print(f"\nsuite {labels[suite.name]}: {description}; {suite.criterion} criterion; seeds from {first}")
        print(format_table(results[suite.name]))
    if len(suites) > 1:
        print("\n" + format_suite_summary({labels[s.name]: results.get(s.name, []) for s in suites}))
    if output is not None:
        documents = {}
        for suite in flown:
            criterion = judges[suite.criterion]
            label = labels[suite.name]
            documents[label] = metrics_document(results[suite.name], env_used[suite.name], criterion)
            documents[label]["skipped"] = {n: why for (s, n), why in skipped.items() if s == suite.name}
        print(f"wrote {write_suite_metrics(output, documents)} (section suites: {', '.join(documents)})")
    if args.plot:
        print(f"wrote {plot_rollouts(rollouts, args.plot, args.plot_episodes)}")
    if len(suites) == 1:
        return {r.name: r for r in results[suites[0].name]}
    return {f"{labels[suite]}/{r.name}": r for suite, rows in results.items() for r in rows}


def parse_suites(items: Sequence[str]) -> tuple[list[Suite], set[str]]:
    """The suites of ``--suite`` (names, space- or comma-separated, or ``all``), and those named explicitly.

    A suite named explicitly refuses a controller that cannot fly it; one that only ``all`` brings in skips it.
    """
    known = all_suites()
    names = [name.strip() for item in items for name in item.split(",") if name.strip()]
    for name in names:
        if name != "all" and name not in known:
            try:
                check_source(name)
                hint = ": give the run folders and baselines before --suite"
            except (ValueError, FileNotFoundError):
                hint = ""
            raise ValueError(f"--suite must be one of {', '.join(known)} or all, got {name!r}{hint}")
    if not names:
        raise ValueError(f"--suite needs a name: {', '.join(known)} or all")
    strict = {name for name in names if name != "all"}
    chosen = set(known) if "all" in names else strict
    return [suite for name, suite in known.items() if name in chosen], strict


def check_episodes(episodes: int) -> None:
    """``--episodes``: from 1 to :data:`MAX_SUITE_EPISODES` in every suite (each holds that many held-out seeds)."""
    if episodes < 1:
        raise ValueError(f"--episodes must be at least 1, got {episodes}")
    if episodes > MAX_SUITE_EPISODES:
        raise ValueError(
            f"--episodes: a suite holds {MAX_SUITE_EPISODES} held-out episodes, got {episodes}: "
            f"give at most {MAX_SUITE_EPISODES}"
        )


def _plan(
    sources: Sequence[str], suites: Sequence[Suite], overrides: Mapping[str, Any], strict: set[str] | None = None
) -> tuple[list[tuple[Suite, str, Controller, dict[str, Any]]], dict[tuple[str, str], str]]:
    """``(suite, name, controller, env keywords)`` for every suite and source, each env built once to check it.

    A run flies its own controller keywords (its ``config.yaml``); a baseline flies the vehicle of the first
    run folder given (or the default env), observing what the suite observes. ``--set`` goes on top. A run a
    suite cannot fly (:class:`SuiteMismatchError`) is refused in the suites named in ``strict`` (default: every
    suite) and skipped in the others; the second result gives the reason of each skip by ``(suite, name)``.
    """
    from agents.policies import PPOController, read_run_config

    strict = {s.name for s in suites} if strict is None else strict
    runs = [s for s in sources if Path(s).is_dir()]
    run_env = {k: v for k, v in (read_run_config(runs[0]).get("env") or {}).items()} if runs else {}
    loaded: dict[str, Any] = {}
    plan, skipped = [], {}
    for suite in suites:
        for source in sources:
            is_run = Path(source).is_dir()
            name = Path(source).name if is_run else str(source)
            try:
                if is_run:
                    own = dict(read_run_config(source).get("env") or {})
                    kwargs = suite_env_kwargs(suite, own, who=str(source))
                    kwargs.update(overrides)
                    _check_run_layout(str(source), own, kwargs, suite, overrides)
                    if source not in loaded:
                        loaded[source] = PPOController(source)
                    controller = loaded[source]
                else:
                    controller_only = set(controller_keywords()) - {"control_hz"}
                    own = {k: v for k, v in run_env.items() if k not in controller_only}
                    kwargs = suite_env_kwargs(suite, own, who=name, adapts=True)
                    kwargs.update(overrides)
                    controller, _ = load_controller(source, kwargs)
            except SuiteMismatchError as err:
                if suite.name in strict:
                    raise
                skipped[(suite.name, name)] = str(err)
                continue
            env = QuadcopterVectorEnv(1, **kwargs)
            size = env.single_observation_space.shape[0]
            env.close()
            expected = getattr(controller, "observation_size", size)
            if expected != size:
                raise ValueError(
                    f"{source} takes {expected}-value observations, but the {suite.name} suite's env gives {size}: "
                    "its observation keywords differ from its training (check --set)"
                )
            plan.append((suite, name, controller, kwargs))
    return plan, skipped


def _check_run_layout(
    source: str, own: Mapping[str, Any], kwargs: Mapping[str, Any], suite: Suite, overrides: Mapping[str, Any]
) -> None:
    """Refuse a run whose airframe layout differs from the one it would fly in ``suite``.

    Through ``--set model=...``: a ``ValueError``, never skipped; through the suite's model:
    :class:`SuiteMismatchError`.
    """
    trained, flown = env_layout(own), env_layout(kwargs)
    where = f"the {suite.name} suite"
    if "model" in overrides:
        check_layout(source, trained, flown, f"{where} with model={overrides['model']!r}", "leave model out of --set")
    fix = f"train it on that airframe (--set env.model={kwargs.get('model')}) or leave the {suite.name} suite out"
    try:
        check_layout(source, trained, flown, where, fix)
    except ValueError as err:
        raise SuiteMismatchError(str(err)) from None


def _check_outputs(args: argparse.Namespace) -> Path | None:
    """The metrics file to write (None: none), after checking every output path, before any work."""
    if args.plot_episodes < 1:
        raise ValueError(f"--plot-episodes must be at least 1, got {args.plot_episodes}")
    run_dirs = [Path(s) for s in args.sources if Path(s).is_dir()]
    output = args.output or (run_dirs[0] / "metrics.json" if run_dirs else None)
    for option, path in (("--output", output), ("--plot", args.plot)):
        if path is not None and not path.parent.is_dir():
            raise FileNotFoundError(f"{option} {path}: the folder {path.parent} does not exist")
        if path is not None and path.is_dir():
            raise ValueError(f"{option} {path} is a folder: give a file name")
    if args.plot is not None and args.plot.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise ValueError(f"--plot {args.plot}: give a .png (or .pdf, .svg) file")
    if output is not None:
        read_json_document(output)  # a damaged metrics file is reported now, not after the episodes
    return output
