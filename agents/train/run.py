"""Train a PPO hover policy for ``Quadcopter-v0`` with Stable-Baselines3, then evaluate it.

    python -m agents.train                                   # the shipped config, configs/ppo_hover.yaml
    python -m agents.train --seed 3 --set n_envs=256         # any config value: --set KEY=VALUE (dotted keys)
    python -m agents.train --stop-at-criterion               # stop as soon as an evaluation meets the criterion
    python -m agents.train --resume runs/ppo_hover-seed0-... # continue a run to its budget
    python -m agents.train --resume RUN --set n_timesteps=4000000   # ... or to a larger one
    python -m agents.train --replay                          # also write the run's replay.rrd

PPO steps the native vector env through the SB3 adapter (:mod:`quadcopter_env.envs.sb3`). Every ``eval_freq`` env
steps the deterministic policy flies the hover criterion (100 episodes, seeds from
:data:`~agents.evaluate.VALIDATION_SEED`) and the run folder is checkpointed. With ``--stop-at-criterion``
training ends at the first evaluation that meets the criterion with ``stop_successes`` hovering episodes (all
100 in the shipped config, for a margin on fresh seeds) and says when the criterion was first met; otherwise
it uses the config's whole budget (``n_timesteps``), which buys precision. At the end the saved policy, the
LQR baseline and the open-loop
``balanced`` controller fly the criterion on fresh seeds (:data:`~agents.evaluate.EVAL_SEED`) and the table is
printed. PPO collects whole rollouts of ``n_envs x n_steps`` env steps before each update, so it trains the
budget rounded up to a whole number of rollouts (the start line and the progress bar count those steps).

Two config options change what PPO trains on and reads: ``mixed_starts`` moves a share of the training
vehicles to other env keywords, such as the ``thrown`` suite's starts, while the run's own env (its evaluations,
its ``nominal`` suite) stays ``env`` (:mod:`agents.train.mixed_starts`); ``policy_kwargs.heading_frame`` has the policy
read its observation turned to the vehicle's heading, one problem for every yaw (:mod:`agents.heading_frame`).

Ctrl-C and SIGTERM save the latest model and mark the run ``interrupted`` (a second signal waits for the
save); ``--resume`` continues from it, with the next block of env seeds (so a resumed run is reproducible,
but not bit-for-bit the run it would have been uninterrupted). A signal before the run folder is made (while
the libraries load, the envs compile or the model is built; resuming: before the folder changes) ends the
command with nothing written; one while the folder is made stops it before training, marked ``interrupted``.
Each exits with 128 + the signal's number (130 for Ctrl-C). A resumed run keeps its own ``config.yaml``
(only the budget ``n_timesteps`` may change; it must lie above the steps trained), writes only into its
folder and continues its ``progress.csv``. The learning-rate schedule spans the budget, as SB3's does when
``learn`` continues a model (``reset_num_timesteps=False``): a new budget re-times an annealed rate, and the
resume says in one line how the rate changes. The folder stores no paths, so it can be moved or copied.
Every config value, output path, optional package and, on resume, the saved model and statistics are checked
before any work starts. The same seed and config give the same policy bit for bit.

The run folder (``runs/<name>`` or ``--output-dir DIR``); every file is written atomically:

====================  ==========================================================================
file                  content
====================  ==========================================================================
``model.zip``         the latest policy (SB3 ``PPO.save``), also after Ctrl-C or SIGTERM
``vecnormalize.pkl``  the ``VecNormalize`` statistics (reward scaling; observations if normalised)
``config.yaml``       the resolved config (the shipped one after ``--set`` and ``--seed``)
``command.txt``       the command lines that made and resumed the run
``metrics.json``      ``training`` (steps, training seconds, periodic evaluations, when the criterion
                      was met) and ``evaluation`` (the final table)
``progress.csv``      SB3's training log, one row per update, continued on resume (plus TensorBoard with
                      ``--tensorboard``)
``replay.rrd``        with ``--replay``: a Rerun recording of a few evaluation episodes
====================  ==========================================================================

The training clock counts ``model.learn`` without the periodic evaluations and checkpoints; ``metrics.json``
splits it into ``rollout_seconds`` (stepping the envs and the policy, and the advantages) and the rest, the PPO
updates.

The parts, one module each: :mod:`agents.train.setup` (the config's checks, the VecEnv, the PPO model),
:mod:`agents.train.run_folder` (the summary, the files, the checks of a new or resumed folder),
:mod:`agents.train.callbacks` (periodic evaluation, checkpoints and the clock; the progress bar),
:mod:`agents.signals` (:class:`~agents.signals.SignalGuard`); this module trains a run and is the command.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import shlex
import signal
import sys
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecNormalize

from agents.cli import OneLineParser
from agents.config import DEFAULT_CONFIG, apply_overrides, load_config, validate_config
from agents.evaluate.report import format_table, metrics_document, write_metrics
from agents.evaluate.rollouts import evaluate_controller
from agents.evaluate.suites import criterion_for
from agents.policies import load_controller
from agents.signals import SignalGuard
from agents.train.callbacks import DEFAULT_EVAL_FREQ, EvaluationCallback, RolloutProgressBar, TrainingMonitor
from agents.train.run_folder import RunFolder, TrainingSummary, check_resume, check_run_files, plan_run_dir
from agents.train.setup import (
    PPO_KEYS,
    build_model,
    check_config,
    check_seed,
    learning_rate_schedule,
    live_controller,
    make_training_env,
    stop_successes,
)
from quadcopter_env.tasks.criteria import EVAL_SEED, Evaluation

__all__ = [
    "BASELINES",
    "DEFAULT_EVAL_FREQ",
    "PPO_KEYS",
    "EvaluationCallback",
    "RolloutProgressBar",
    "RunFolder",
    "SignalGuard",
    "TrainingMonitor",
    "TrainingSummary",
    "build_model",
    "check_config",
    "check_options",
    "check_resume",
    "check_run_files",
    "check_seed",
    "final_baselines",
    "final_evaluation",
    "learning_rate_schedule",
    "live_controller",
    "main",
    "make_training_env",
    "plan_run_dir",
    "steps_to_train",
    "stop_successes",
    "train",
]

#: Baselines flown beside the trained policy in the final table for a task that names none (its ``BASELINES``).
BASELINES = ("lqr", "balanced")


def check_options(*, tensorboard: bool = False, replay: bool = False) -> None:
    """Optional packages the options need, checked before a run starts."""
    if tensorboard and not _installed("tensorboard"):
        raise ImportError("--tensorboard needs TensorBoard: pip install tensorboard (or leave out --tensorboard)")
    if replay and not _installed("rerun"):
        raise ImportError("--replay needs the Rerun SDK: pip install 'quadcopter_env[replay]' (or leave out --replay)")


def _installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


# ----------------------------------------------------------------------------------------------------
# Training


def train(
    config: Mapping[str, Any],
    *,
    output_dir: str | Path = "runs",
    run_name: str | None = None,
    config_name: str = "ppo_hover",
    stop_at_criterion: bool = False,
    resume: str | Path | None = None,
    progress_bar: bool = False,
    tensorboard: bool = False,
    argv: Sequence[str] = (),
    on_evaluation: EvaluationCallback | None = None,
    guard: SignalGuard | None = None,
) -> TrainingSummary:
    """Train (or, with ``resume``, continue) one run; returns its summary. Ctrl-C or SIGTERM saves and returns.

    ``config`` is a validated training config (:func:`agents.config.load_config`); for a resumed run it is the
    run's own ``config.yaml``, with at most ``n_timesteps`` changed (:func:`check_resume`). Everything is
    checked before the run folder is made; a resumed run writes only into its own folder.
    ``on_evaluation(summary, evaluation)`` is called after each periodic evaluation, once the run folder holds
    it (``agents.sweep`` reports to Ray Tune there); once the criterion is met, a true return value stops
    training at that evaluation.

    A signal (SIGINT, SIGTERM) while the envs and the model are built, before the run folder is made (resuming:
    before anything in it changes), raises ``KeyboardInterrupt`` with nothing written. From then on it stops
    training at once, saves the run and marks it ``interrupted`` (``--resume`` continues it), and train returns.
    ``guard``: the caller's active :class:`SignalGuard`, which notes the signals that come after the save
    (default: one of its own for the call).
    """
    torch.set_num_threads(1)  # 2.5-4x faster than 2 threads for this small network on 2 cores
    config = validate_config(config)
    check_config(config)
    check_options(tensorboard=tensorboard)
    seed = int(config.get("seed", 0))

    with SignalGuard() if guard is None else contextlib.nullcontext(guard) as guard, guard.holding():
        with guard.raising():  # nothing is written yet: a signal stops here without a trace
            if resume is None:
                summary = TrainingSummary(
                    run_dir=plan_run_dir(output_dir, run_name, config_name, seed),
                    seed=seed,
                    n_timesteps=config["n_timesteps"],
                )
                set_random_seed(seed)
                venv = make_training_env(config, seed)
                model = build_model(config, venv, seed)
            else:
                summary = check_resume(resume, config)
                print_schedule_change(summary, config)
                summary.resumes += 1
                summary.status, summary.stop_signal = "running", None
                summary.n_timesteps = config["n_timesteps"]
                # Fresh episodes for the continuation: the next block of seeds after the ones used so far.
                env_seed = seed + summary.resumes * config["n_envs"]
                check_seed(env_seed, config["n_envs"], config.get("eval_episodes", 100))
                set_random_seed(env_seed)
                venv, model = _load_for_resume(RunFolder(summary.run_dir), config, env_seed)
        # Held: the folder is made whole (its config and command) before a signal can stop the run.
        run = RunFolder(summary.run_dir)
        run.path.mkdir(parents=True, exist_ok=resume is not None)
        run.write_config(config)
        run.add_command(argv)
        model.set_logger(run.logger(tensorboard))
        monitor = TrainingMonitor(summary, run, venv, config, stop_at_criterion, on_evaluation)
        steps = steps_to_train(config, model.num_timesteps)
        callback = [monitor, RolloutProgressBar(steps)] if progress_bar else monitor
        try:
            with guard.raising():  # a signal noted while the folder was made stops the run here, before training
                print(training_line(run.path, config, model.num_timesteps), flush=True)
                if steps > 0:
                    budget = config["n_timesteps"] - model.num_timesteps
                    model.learn(budget, callback=callback, reset_num_timesteps=False)
            if summary.status == "running":
                summary.status = "finished"
        except KeyboardInterrupt:
            summary.status = "interrupted"
        monitor.stop_clock()
        if guard.received is not None:
            summary.stop_signal = signal.Signals(guard.received).name
        run.save_policy(model, venv)
        run.write_training(summary)
        model.logger.close()
        venv.close()
    return summary


def steps_to_train(config: Mapping[str, Any], trained: int) -> int:
    """The env steps PPO trains from ``trained`` to the budget: whole rollouts of ``n_envs x n_steps``, so a
    budget that is not a multiple of a rollout is passed by less than one."""
    rollout = config["n_envs"] * config["n_steps"]
    remaining = config["n_timesteps"] - trained
    return -(-remaining // rollout) * rollout if remaining > 0 else 0


def training_line(path: Path, config: Mapping[str, Any], trained: int) -> str:
    """What is about to be trained, and why it passes the budget when it does."""
    steps, budget = steps_to_train(config, trained), config["n_timesteps"] - trained
    line = f"training {path} for {steps:,} env steps ({config['n_envs']} envs, seed {config.get('seed', 0)})"
    if steps > budget:
        line += (
            f": the budget's {budget:,} rounded up to whole rollouts of {config['n_envs']} envs x "
            f"{config['n_steps']} steps, which PPO collects before each update"
        )
    return line


def print_schedule_change(summary: TrainingSummary, config: Mapping[str, Any]) -> None:
    """Say how a new budget re-times an annealed learning rate (the schedule spans the budget, as in SB3)."""
    schedule = learning_rate_schedule(config)
    old, new, trained = summary.n_timesteps, config["n_timesteps"], summary.num_timesteps
    if schedule.kind == "constant" or new == old:
        return
    print(
        f"the {schedule.kind} learning-rate schedule spans the new budget of {new:,} env steps (it spanned "
        f"{old:,}): at the {trained:,} trained, the rate goes from {schedule(1 - trained / old):.3g} to "
        f"{schedule(1 - trained / new):.3g}",
        flush=True,
    )


def _load_for_resume(run: RunFolder, config: Mapping[str, Any], env_seed: int) -> tuple[Any, Any]:
    fresh = make_training_env(config, env_seed)
    stats = run.path / "vecnormalize.pkl"
    venv = VecNormalize.load(str(stats), fresh.venv) if stats.is_file() else fresh
    model = PPO.load(
        run.path / "model.zip",
        env=venv,
        device="cpu",
        custom_objects={"learning_rate": learning_rate_schedule(config)},
    )
    model.set_random_seed(env_seed)
    return venv, model


def final_baselines(env_kwargs: Mapping[str, Any]) -> tuple[str, ...]:
    """The baselines of the final table for the run's task (its ``BASELINES``; :data:`BASELINES` without)."""
    from quadcopter_env.registration import DEFAULT_TASK, TASKS

    return tuple(getattr(TASKS.get(str(env_kwargs.get("task", DEFAULT_TASK))), "BASELINES", BASELINES))


def final_evaluation(run_dir: Path, env_kwargs: Mapping[str, Any], seed: int = EVAL_SEED) -> list[Evaluation]:
    """The saved policy and the task's baselines (:func:`final_baselines`) on the task's criterion, fresh
    seeds. The baselines command motor speeds: with another ``action`` they fly the same env through those."""
    criterion = criterion_for(env_kwargs)
    controller, kwargs = load_controller(run_dir)
    results = [evaluate_controller(controller, kwargs, name="ppo", seed=seed, criterion=criterion)]
    baseline_env = {**env_kwargs, "action": "motor_speeds"}
    for name in final_baselines(env_kwargs):  # built for the env's model and observation mode
        baseline, _ = load_controller(name, dict(baseline_env))
        results.append(evaluate_controller(baseline, baseline_env, name=name, seed=seed, criterion=criterion))
    return results


# ----------------------------------------------------------------------------------------------------
# Command line


def build_parser() -> OneLineParser:
    """The command line's parser (its errors are one line: :class:`~agents.cli.OneLineParser`)."""
    parser = OneLineParser(prog="python -m agents.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, help=f"training config (YAML; default {DEFAULT_CONFIG.name})")
    parser.add_argument("--seed", type=int, help="training seed (overrides the config's)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    parser.add_import_option(
        "import a module that registers a task (or is one) before the env is built, for --set env.task=NAME; "
        "kept in config.yaml's imports (docs/extending.md)"
    )
    parser.add_argument("--output-dir", type=Path, help="parent of the run folder (default runs/)")
    parser.add_argument("--run-name", help="name of the run folder (default: config-seed-time)")
    parser.add_argument(
        "--stop-at-criterion", action="store_true", help="stop at the first evaluation with stop_successes hovering"
    )
    parser.add_argument(
        "--resume", type=Path, metavar="RUN", help="continue the run in this folder (--set n_timesteps=N: a new budget)"
    )
    parser.add_argument("--no-eval", action="store_true", help="skip the final evaluation table")
    parser.add_argument("--replay", action="store_true", help="write replay.rrd of a few evaluation episodes")
    parser.add_argument("--tensorboard", action="store_true", help="also log for TensorBoard (needs tensorboard)")
    parser.add_argument(
        "--progress-bar",
        action=argparse.BooleanOptionalAction,
        default=sys.stdout.isatty(),
        help="show a progress bar (default: on a terminal)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> TrainingSummary:
    """Run the command line; returns the summary (exits with status 130 after Ctrl-C)."""
    program = argv is None  # the process is this command (not a caller of main): it may ignore late signals
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    args = parser.parse_args(argv)

    guard = SignalGuard()
    summary: TrainingSummary | None = None
    with guard, guard.holding():  # signals are noted, not lost; the phases a signal may stop raise them
        try:
            with guard.raising():  # before train() makes the run folder, a signal leaves nothing behind
                config, config_name = _checked_config(parser, args)
            summary = train(
                config,
                output_dir=args.output_dir or "runs",
                run_name=args.run_name,
                config_name=config_name,
                stop_at_criterion=args.stop_at_criterion,
                resume=args.resume,
                progress_bar=args.progress_bar,
                tensorboard=args.tensorboard,
                argv=argv,
                guard=guard,
            )
        except KeyboardInterrupt:
            pass  # before the run folder was made, or a resumed one changed
        stopped = summary is None or summary.status == "interrupted" or guard.received is not None
        if not stopped:
            print(_summary_line(summary, criterion_for(config["env"]).name))
            try:
                with guard.raising():
                    _final_outputs(args, summary, config["env"])
            except KeyboardInterrupt:
                stopped = True
    if summary is None:
        _exit_before_start(args.resume, argv, guard.received, program)
    if stopped:
        summary.stop_signal = summary.stop_signal or signal.Signals(guard.received or signal.SIGINT).name
        _exit_interrupted(summary, program)
    print(f"run folder: {summary.run_dir}")
    return summary


def _checked_config(parser: OneLineParser, args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The run's config and name, everything checked before any work: or the one-line usage error."""
    try:
        config, config_name = _config_from_args(args)
        check_config(config)
        check_options(tensorboard=args.tensorboard, replay=args.replay)
        if args.resume is not None:
            check_resume(args.resume, config)
        else:
            plan_run_dir(args.output_dir or "runs", args.run_name, config_name, int(config.get("seed", 0)))
    except (ValueError, TypeError, FileNotFoundError, FileExistsError, ImportError) as err:
        parser.fail(str(err))
    return config, config_name


def _final_outputs(args: argparse.Namespace, summary: TrainingSummary, env_kwargs: Mapping[str, Any]) -> None:
    """The final evaluation (unless ``--no-eval``) and, with ``--replay``, the replay."""
    if not args.no_eval:
        results = final_evaluation(summary.run_dir, env_kwargs)
        print(format_table(results))
        document = metrics_document(results, env_kwargs, criterion_for(env_kwargs))
        write_metrics(summary.run_dir / "metrics.json", document)
    if args.replay:
        from agents.replay import viewer_command, write_replay

        replay = write_replay(summary.run_dir, summary.run_dir / "replay.rrd", episodes=4, seed=EVAL_SEED)
        print(f"wrote {replay['output']}: open it with {shlex.join(viewer_command(replay['output']))}")


def _config_from_args(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The run's config and name from the command line; a resumed run keeps its own config (budget aside)."""
    overrides = [*args.set, *([f"seed={args.seed}"] if args.seed is not None else [])]
    if args.resume is None:
        path = args.config or DEFAULT_CONFIG
        return with_imports(apply_overrides(load_config(path), overrides), args.imports), path.stem
    given = [name for name, value in (("--config", args.config), ("--output-dir", args.output_dir),
                                      ("--run-name", args.run_name)) if value is not None]  # fmt: skip
    if given:
        raise ValueError(
            f"--resume {args.resume} continues that run in its own folder with its own config.yaml: "
            f"leave out {', '.join(given)} (or start a new run without --resume)"
        )
    if not (args.resume / "config.yaml").is_file():
        raise FileNotFoundError(f"--resume {args.resume}: not a run folder of agents.train (it has no config.yaml)")
    config = apply_overrides(load_config(args.resume / "config.yaml"), overrides)
    return with_imports(config, args.imports), args.resume.name


def with_imports(config: dict[str, Any], modules: Sequence[str]) -> dict[str, Any]:
    """``config`` with ``--import`` modules added to its ``imports`` (once each, in order); config.yaml keeps them,
    so evaluating or exporting the run imports them again."""
    if not modules:
        return config
    imports = list(dict.fromkeys([*config.get("imports", []), *modules]))
    return validate_config({**config, "imports": imports}, source="the config after --import")


def _exit_before_start(resume: Path | None, argv: Sequence[str], signum: int | None, program: bool) -> None:
    """A signal before the run folder was made (resuming: before it changed): say so and exit with 128 + its
    number."""
    signame = signal.Signals(signum or signal.SIGINT).name
    if resume is None:
        where = "nothing was written"
    else:
        where = f"{resume} is unchanged; continue it with: {shlex.join(['python', '-m', 'agents.train', *argv])}"
    _exit(signame, f"stopped by {signame} before training started: {where}", program)


def _exit_interrupted(summary: TrainingSummary, program: bool) -> None:
    """Say how to go on with the saved run and exit with 128 + the signal's number."""
    signame = summary.stop_signal or "SIGINT"
    if summary.status == "interrupted":
        done, then = "", f"continue with: python -m agents.train --resume {summary.run_dir}"
    else:  # the signal came after training: the final evaluation is what is missing
        done = " (training is complete; the final evaluation was not written)"
        baselines = " ".join(final_baselines(load_config(summary.run_dir / "config.yaml")["env"]))
        then = f"evaluate it with: python -m agents.evaluate {summary.run_dir} {baselines}"
    line = f"stopped by {signame} after {summary.num_timesteps:,} env steps{done}"
    _exit(signame, f"{line}: saved {summary.run_dir / 'model.zip'}; {then}", program)


def _exit(signame: str, line: str, program: bool) -> None:
    """Print ``line`` and exit with 128 + the signal's number (a program: ignoring later signals, as it ends)."""
    if program and threading.current_thread() is threading.main_thread():
        for s in SignalGuard.SIGNALS:
            signal.signal(s, signal.SIG_IGN)
    print(line, file=sys.stderr)
    raise SystemExit(128 + signal.Signals[signame].value)


def _summary_line(summary: TrainingSummary, criterion: str = "hover") -> str:
    lines = [
        f"trained {summary.num_timesteps:,} env steps in {summary.train_seconds:.1f} s of training "
        f"({summary.steps_per_second:,.0f} env steps/s): {summary.rollout_seconds:.1f} s collecting rollouts, "
        f"{summary.train_seconds - summary.rollout_seconds:.1f} s in PPO updates"
    ]
    if not summary.criterion_met:
        lines.append(f"the {criterion} criterion was not met")
    else:
        lines.append(
            f"{criterion} criterion first met after {summary.criterion_timesteps:,} env steps and "
            f"{summary.criterion_seconds:.1f} s of training"
        )
    if summary.stop_timesteps is not None:
        last = summary.evaluations[-1]
        lines.append(
            f"stopped at the first evaluation with {last['successes']} of {last['episodes']} passing: "
            f"{summary.stop_timesteps:,} env steps, {summary.stop_seconds:.1f} s of training"
        )
    return "\n".join(lines)
