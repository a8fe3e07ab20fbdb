"""Train a PPO hover policy for ``Quadcopter-v0`` with Stable-Baselines3, then evaluate it.

    python -m agents.train                                   # the shipped config, configs/ppo_hover.yaml
    python -m agents.train --seed 3 --set n_envs=256         # any config value: --set KEY=VALUE (dotted keys)
    python -m agents.train --stop-at-criterion               # stop as soon as an evaluation meets the criterion
    python -m agents.train --resume runs/ppo_hover-seed0-... # continue a run to its budget
    python -m agents.train --replay                          # also write the run's replay.rrd

PPO steps the native vector env through the SB3 adapter (:mod:`quadcopter_env.sb3`). Every ``eval_freq`` env
steps the deterministic policy flies the hover criterion (100 episodes, seeds from
:data:`~agents.evaluate.VALIDATION_SEED`) and the run folder is checkpointed. With ``--stop-at-criterion``
training ends at the first evaluation that meets the criterion with ``stop_successes`` hovering episodes (all
100 in the shipped config, for a margin on fresh seeds) and says when the criterion was first met; otherwise
it uses the config's whole budget (``n_timesteps``), which buys precision. At the end the saved policy, the
LQR baseline and the open-loop
``balanced`` controller fly the criterion on fresh seeds (:data:`~agents.evaluate.EVAL_SEED`) and the table is
printed. Ctrl-C saves the latest model; ``--resume`` continues from it, with the next block of env seeds (so a
resumed run is reproducible, but not bit-for-bit the run it would have been uninterrupted). The same seed and
config give the same policy bit for bit.

The run folder (``runs/<name>`` or ``--output-dir DIR``); every file is written atomically:

====================  ==========================================================================
file                  content
====================  ==========================================================================
``model.zip``         the latest policy (SB3 ``PPO.save``), also after Ctrl-C
``vecnormalize.pkl``  the ``VecNormalize`` statistics (reward scaling; observations if normalised)
``config.yaml``       the resolved config (the shipped one after ``--set`` and ``--seed``)
``command.txt``       the command lines that made and resumed the run
``metrics.json``      ``training`` (steps, training seconds, periodic evaluations, when the criterion
                      was met) and ``evaluation`` (the final table)
``progress.csv``      SB3's training log, one row per update (plus TensorBoard with ``--tensorboard``)
``replay.rrd``        with ``--replay``: a Rerun recording of a few evaluation episodes
====================  ==========================================================================

The training clock counts ``model.learn`` without the periodic evaluations and checkpoints.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import yaml
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

from agents.common import (
    DEFAULT_CONFIG,
    LearningRateSchedule,
    apply_overrides,
    atomic_write,
    atomic_write_text,
    load_config,
    policy_arguments,
    validate_config,
)
from agents.evaluate import (
    EVAL_SEED,
    VALIDATION_SEED,
    Evaluation,
    HoverCriterion,
    evaluate_controller,
    format_table,
    metrics_document,
    write_metrics,
)
from agents.policies import Controller, baseline_controller, load_controller
from quadcopter_env.env import EnvSettings
from quadcopter_env.sb3 import make_sb3_vec_env
from quadcopter_env.tasks import hover_action

#: Baselines flown beside the trained policy in the final table.
BASELINES = ("lqr", "balanced")
#: Env steps between periodic evaluations when the config does not say.
DEFAULT_EVAL_FREQ = 32_768
#: Called after each periodic evaluation (and its checkpoint) with the run's summary and the evaluation.
EvaluationCallback = Callable[["TrainingSummary", Evaluation], None]
#: PPO keyword arguments taken from the config as they are.
PPO_KEYS = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range", "ent_coef", "vf_coef")


@dataclasses.dataclass
class TrainingSummary:
    """How a run went: the ``training`` section of its ``metrics.json``."""

    run_dir: Path
    seed: int
    n_timesteps: int  #: the budget
    num_timesteps: int = 0  #: env steps trained
    train_seconds: float = 0.0  #: training clock (evaluations and checkpoints excluded)
    status: str = "running"  #: running, finished, stopped_at_criterion or interrupted
    criterion_timesteps: int | None = None  #: env steps when a periodic evaluation first met the criterion
    criterion_seconds: float | None = None  #: training clock then
    stop_timesteps: int | None = None  #: with stop_at_criterion: env steps when training stopped
    stop_seconds: float | None = None  #: training clock then
    resumes: int = 0
    evaluations: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    @property
    def criterion_met(self) -> bool:
        return self.criterion_timesteps is not None

    @property
    def steps_per_second(self) -> float:
        return self.num_timesteps / self.train_seconds if self.train_seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["run_dir"] = str(self.run_dir)
        out["criterion_met"] = self.criterion_met
        out["steps_per_second"] = round(self.steps_per_second, 1)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainingSummary:
        fields = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in fields}
        values["run_dir"] = Path(values["run_dir"])
        return cls(**values)


# ----------------------------------------------------------------------------------------------------
# Building blocks


def check_seed(seed: int, n_envs: int, eval_episodes: int) -> None:
    """Training envs are seeded ``seed .. seed + n_envs - 1``: keep them clear of the evaluation seeds."""
    ranges = {
        "EVAL_SEED": (EVAL_SEED, EVAL_SEED + 100),
        "VALIDATION_SEED": (VALIDATION_SEED, VALIDATION_SEED + max(100, eval_episodes)),
    }
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    for name, (lo, hi) in ranges.items():
        if seed < hi and lo < seed + n_envs:
            raise ValueError(
                f"training seed {seed} seeds envs {seed}..{seed + n_envs - 1}, which overlaps the {name} "
                f"episodes {lo}..{hi - 1}: choose a seed below {EVAL_SEED - n_envs}"
            )


def check_config(config: Mapping[str, Any]) -> None:
    """Fail before training on what only shows at run time: the env keywords, seeds and stop threshold."""
    EnvSettings.from_kwargs(**config["env"])
    check_seed(int(config.get("seed", 0)), config["n_envs"], config.get("eval_episodes", 100))
    stop_successes(config)


def stop_successes(config: Mapping[str, Any]) -> int:
    """Successes of a periodic evaluation at which ``--stop-at-criterion`` stops (``stop_successes``).

    At least what the criterion asks (95 of 100). A margin above it pays: the first evaluation to reach 95
    was partly lucky in its 100 start states, and the stopped policy must hover on fresh ones too.
    """
    episodes = int(config.get("eval_episodes", 100))
    required = HoverCriterion().required_successes(episodes)
    value = int(config.get("stop_successes", required))
    if not required <= value <= episodes:
        raise ValueError(
            f"stop_successes must lie between the criterion's {required} and eval_episodes ({episodes}), got {value}"
        )
    return value


def make_training_env(config: Mapping[str, Any], seed: int) -> Any:
    """The SB3 VecEnv PPO trains on: the native vector env, a monitor, and ``VecNormalize``."""
    venv = VecMonitor(make_sb3_vec_env(config["n_envs"], seed=seed, **config["env"]))
    normalize = {"norm_obs": False, "norm_reward": False, **config.get("normalize", {})}
    return VecNormalize(venv, gamma=config.get("gamma", 0.99), **normalize)


def build_model(config: Mapping[str, Any], venv: Any, seed: int) -> Any:
    """A new PPO model for ``venv`` from a validated config."""
    params = EnvSettings.from_kwargs(**config["env"]).params
    initial_action = hover_action(params.omega_hover, params.omega_min, params.omega_max)
    policy, policy_kwargs = policy_arguments(config, initial_action)
    return PPO(
        policy,
        venv,
        learning_rate=learning_rate_schedule(config),
        max_grad_norm=config.get("max_grad_norm", 0.5),
        policy_kwargs=policy_kwargs,
        seed=seed,
        device="cpu",
        verbose=0,
        **{k: config[k] for k in PPO_KEYS if k in config},
    )


def learning_rate_schedule(config: Mapping[str, Any]) -> LearningRateSchedule:
    return LearningRateSchedule(float(config["learning_rate"]), config.get("learning_rate_schedule", "constant"))


def live_controller(model: Any, venv: Any) -> Controller:
    """The model being trained as a deterministic controller (observations normalised as in training)."""

    def act(obs: np.ndarray) -> np.ndarray:
        if venv.norm_obs:
            obs = venv.normalize_obs(obs)
        actions, _ = model.predict(obs, deterministic=True)
        return np.clip(actions, -1.0, 1.0)

    return act


class RunFolder:
    """The files of one run (see the module docstring), each written atomically."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @property
    def metrics(self) -> Path:
        return self.path / "metrics.json"

    def save_policy(self, model: Any, venv: Any) -> None:
        atomic_write(self.path / "model.zip", model.save)
        atomic_write(self.path / "vecnormalize.pkl", venv.save)

    def write_config(self, config: Mapping[str, Any]) -> None:
        atomic_write_text(self.path / "config.yaml", yaml.safe_dump(dict(config), sort_keys=False))

    def add_command(self, argv: Sequence[str]) -> None:
        path = self.path / "command.txt"
        previous = path.read_text() if path.is_file() else ""
        atomic_write_text(path, previous + shlex.join(["python", "-m", "agents.train", *argv]) + "\n")

    def write_training(self, summary: TrainingSummary) -> None:
        document = _read_json(self.metrics)
        document["training"] = summary.to_dict()
        atomic_write_text(self.metrics, _dump_json(document))


def _read_json(path: Path) -> dict[str, Any]:
    return json.loads(path.read_text()) if path.is_file() else {}


def _dump_json(document: Mapping[str, Any]) -> str:
    return json.dumps(document, indent=2) + "\n"


class TrainingMonitor(BaseCallback):
    """Periodic evaluation and checkpoints, stop at the criterion, and the training clock.

    An evaluation runs when the step count reaches a multiple of ``eval_freq``: with ``eval_freq`` a multiple
    of ``n_envs * n_steps``, at the last step of a rollout, before the update. It judges the policy that
    collected the rollout, which is also the one checkpointed (and kept, if training stops there). The time
    evaluations and checkpoints take is kept off the clock.
    """

    def __init__(
        self,
        summary: TrainingSummary,
        run: RunFolder,
        venv: Any,
        config: Mapping[str, Any],
        stop_at_criterion: bool,
        on_evaluation: EvaluationCallback | None = None,
    ) -> None:
        super().__init__()
        self.summary, self.run, self.venv = summary, run, venv
        self.on_evaluation = on_evaluation
        self.env_kwargs = dict(config["env"])
        self.eval_freq = int(config.get("eval_freq", DEFAULT_EVAL_FREQ))
        self.eval_episodes = int(config.get("eval_episodes", 100))
        self.stop_at_criterion = stop_at_criterion
        self.stop_successes = stop_successes(config)
        self._next_eval = 0
        self._started = 0.0
        self._paused = 0.0
        self._stopped = False
        self._seconds_before = summary.train_seconds

    def _on_training_start(self) -> None:
        self._next_eval = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        self._started = time.perf_counter()
        self._paused = 0.0
        self._stopped = False

    def clock(self) -> float:
        return self._seconds_before + time.perf_counter() - self._started - self._paused

    def _on_step(self) -> bool:
        if self.num_timesteps < self._next_eval:
            return True
        self._next_eval += self.eval_freq
        pause = time.perf_counter()
        self.summary.num_timesteps, self.summary.train_seconds = self.num_timesteps, self.clock()
        result = evaluate_controller(
            live_controller(self.model, self.venv),
            self.env_kwargs,
            name="ppo",
            episodes=self.eval_episodes,
            seed=VALIDATION_SEED,
        )
        self.record(result)
        if result.passed and not self.summary.criterion_met:
            self.summary.criterion_timesteps = self.num_timesteps
            self.summary.criterion_seconds = self.summary.train_seconds
        stop = self.stop_at_criterion and result.passed and result.successes >= self.stop_successes
        if stop:
            self.summary.status = "stopped_at_criterion"
            self.summary.stop_timesteps = self.num_timesteps
            self.summary.stop_seconds = self.summary.train_seconds
        self.checkpoint()
        if self.on_evaluation is not None:
            self.on_evaluation(self.summary, result)
        self._paused += time.perf_counter() - pause
        return not stop

    def _on_training_end(self) -> None:
        self.stop_clock()

    def stop_clock(self) -> None:
        """Write the steps and the clock into the summary, once per ``learn`` (Ctrl-C skips the training end)."""
        if self._started and not self._stopped:
            self._stopped = True
            self.summary.num_timesteps, self.summary.train_seconds = self.model.num_timesteps, self.clock()

    def record(self, result: Evaluation) -> None:
        entry = {
            "timesteps": self.num_timesteps,
            "train_seconds": round(self.summary.train_seconds, 3),
            "successes": result.successes,
            "episodes": result.episodes,
            "passed": result.passed,
            "crash_rate": result.crash_rate,
            "ss_error_mean_m": result.to_dict()["ss_error_mean_m"],
        }
        self.summary.evaluations.append(entry)
        for key in ("successes", "crash_rate", "ss_error_mean_m"):
            if entry[key] is not None:
                self.logger.record(f"eval/{key}", entry[key])
        error = "-" if entry["ss_error_mean_m"] is None else f"{entry['ss_error_mean_m']:.4f} m"
        print(
            f"{self.num_timesteps:>10,} steps {self.summary.train_seconds:7.1f} s  hover "
            f"{result.successes:>3}/{result.episodes}  crash {result.crash_rate:4.0%}  ss error {error}",
            flush=True,
        )

    def checkpoint(self) -> None:
        self.run.save_policy(self.model, self.venv)
        self.run.write_training(self.summary)


def _new_run_dir(output_dir: Path, name: str | None, config_name: str, seed: int) -> Path:
    output_dir.mkdir(parents=True, exist_ok=True)
    base = name or f"{config_name}-seed{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, k = output_dir / base, 2
    while path.exists():
        if name:
            raise FileExistsError(f"run folder {path} exists: pick another --run-name or --resume it")
        path, k = output_dir / f"{base}-{k}", k + 1
    path.mkdir()
    return path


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
) -> TrainingSummary:
    """Train (or, with ``resume``, continue) one run; returns its summary. Ctrl-C saves and returns.

    ``config`` is a validated training config (:func:`agents.common.load_config`); for a resumed run it is the
    run's own ``config.yaml`` with any overrides applied. ``on_evaluation(summary, evaluation)`` is called
    after each periodic evaluation, once the run folder holds it (``agents.sweep`` reports to Ray Tune there).
    """
    torch.set_num_threads(1)  # 2.5-4x faster than 2 threads for this small network on 2 cores
    config = validate_config(config)
    check_config(config)
    seed = int(config.get("seed", 0))

    if resume is None:
        run = RunFolder(_new_run_dir(Path(output_dir), run_name, config_name, seed))
        summary = TrainingSummary(run_dir=run.path, seed=seed, n_timesteps=config["n_timesteps"])
        set_random_seed(seed)
        venv = make_training_env(config, seed)
        model = build_model(config, venv, seed)
    else:
        run = RunFolder(Path(resume))
        summary = _resume_summary(run, config)
        # Fresh episodes for the continuation: the next block of seeds after the ones used so far.
        env_seed = seed + summary.resumes * config["n_envs"]
        check_seed(env_seed, config["n_envs"], config.get("eval_episodes", 100))
        set_random_seed(env_seed)
        venv, model = _load_for_resume(run, config, env_seed)
    run.write_config(config)
    run.add_command(argv)
    model.set_logger(configure(str(run.path), ["csv", "tensorboard"] if tensorboard else ["csv"]))

    remaining = config["n_timesteps"] - model.num_timesteps
    monitor = TrainingMonitor(summary, run, venv, config, stop_at_criterion, on_evaluation)
    print(f"training {run.path} for {remaining:,} env steps ({config['n_envs']} envs, seed {seed})", flush=True)
    try:
        if remaining > 0:
            model.learn(remaining, callback=monitor, reset_num_timesteps=False, progress_bar=progress_bar)
        if summary.status == "running":
            summary.status = "finished"
    except KeyboardInterrupt:
        summary.status = "interrupted"
    monitor.stop_clock()
    run.save_policy(model, venv)
    run.write_training(summary)
    venv.close()
    return summary


def _resume_summary(run: RunFolder, config: Mapping[str, Any]) -> TrainingSummary:
    data = _read_json(run.metrics).get("training")
    if not (run.path / "model.zip").is_file() or data is None:
        raise FileNotFoundError(f"{run.path} has no model.zip and metrics.json to resume from: is it a run folder?")
    summary = TrainingSummary.from_dict(data)
    summary.resumes += 1
    summary.status = "running"
    summary.n_timesteps = config["n_timesteps"]
    return summary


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


def final_evaluation(run_dir: Path, env_kwargs: Mapping[str, Any], seed: int = EVAL_SEED) -> list[Evaluation]:
    """The saved policy, LQR and the open-loop ``balanced`` controller on the hover criterion, fresh seeds."""
    controller, kwargs = load_controller(run_dir)
    results = [evaluate_controller(controller, kwargs, name="ppo", seed=seed)]
    params = EnvSettings.from_kwargs(**env_kwargs).params
    for name in BASELINES:
        results.append(evaluate_controller(baseline_controller(name, params), env_kwargs, name=name, seed=seed))
    return results


# ----------------------------------------------------------------------------------------------------
# Command line


def main(argv: Sequence[str] | None = None) -> TrainingSummary:
    """Run the command line; returns the summary (exits with status 130 after Ctrl-C)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="training config (YAML)")
    parser.add_argument("--seed", type=int, help="training seed (overrides the config's)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    parser.add_argument("--output-dir", type=Path, default=Path("runs"), help="parent of the run folder (runs/)")
    parser.add_argument("--run-name", help="name of the run folder (default: config-seed-time)")
    parser.add_argument(
        "--stop-at-criterion", action="store_true", help="stop at the first evaluation with stop_successes hovering"
    )
    parser.add_argument("--resume", type=Path, metavar="RUN", help="continue the run in this folder")
    parser.add_argument("--no-eval", action="store_true", help="skip the final evaluation table")
    parser.add_argument("--replay", action="store_true", help="write replay.rrd of a few evaluation episodes")
    parser.add_argument("--tensorboard", action="store_true", help="also log for TensorBoard (needs tensorboard)")
    parser.add_argument(
        "--progress-bar",
        action=argparse.BooleanOptionalAction,
        default=sys.stdout.isatty(),
        help="show a progress bar (default: on a terminal)",
    )
    args = parser.parse_args(argv)

    if args.resume is not None and not (args.resume / "config.yaml").is_file():
        parser.error(f"--resume {args.resume}: not a run folder of agents.train (it has no config.yaml)")
    try:
        base = load_config(args.resume / "config.yaml" if args.resume else args.config)
        overrides = [*args.set, *([f"seed={args.seed}"] if args.seed is not None else [])]
        config = apply_overrides(base, overrides)
        check_config(config)
    except (ValueError, TypeError, FileNotFoundError) as err:
        parser.error(str(err))
    summary = train(
        config,
        output_dir=args.output_dir,
        run_name=args.run_name,
        config_name=args.config.stem,
        stop_at_criterion=args.stop_at_criterion,
        resume=args.resume,
        progress_bar=args.progress_bar,
        tensorboard=args.tensorboard,
        argv=argv,
    )
    if summary.status == "interrupted":
        print(
            f"interrupted after {summary.num_timesteps:,} steps: saved {summary.run_dir / 'model.zip'}; "
            f"continue with: python -m agents.train --resume {summary.run_dir}",
            file=sys.stderr,
        )
        raise SystemExit(130)
    print(_summary_line(summary))
    if not args.no_eval:
        results = final_evaluation(summary.run_dir, config["env"])
        print(format_table(results))
        write_metrics(summary.run_dir / "metrics.json", metrics_document(results, config["env"]))
    if args.replay:
        from agents.replay import write_replay

        replay = write_replay(summary.run_dir, summary.run_dir / "replay.rrd", episodes=4, seed=EVAL_SEED)
        print(f"wrote {replay['output']}: open it with rerun {replay['output']}")
    print(f"run folder: {summary.run_dir}")
    return summary


def _summary_line(summary: TrainingSummary) -> str:
    lines = [
        f"trained {summary.num_timesteps:,} env steps in {summary.train_seconds:.1f} s of training "
        f"({summary.steps_per_second:,.0f} env steps/s)"
    ]
    if not summary.criterion_met:
        lines.append("the hover criterion was not met")
    else:
        lines.append(
            f"hover criterion first met after {summary.criterion_timesteps:,} env steps and "
            f"{summary.criterion_seconds:.1f} s of training"
        )
    if summary.stop_timesteps is not None:
        last = summary.evaluations[-1]
        lines.append(
            f"stopped at the first evaluation with {last['successes']} of {last['episodes']} hovering: "
            f"{summary.stop_timesteps:,} env steps, {summary.stop_seconds:.1f} s of training"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    main()
