"""Train a PPO hover policy for ``Quadcopter-v0`` with Stable-Baselines3, then evaluate it.

    python -m agents.train                                   # the shipped config, configs/ppo_hover.yaml
    python -m agents.train --seed 3 --set n_envs=256         # any config value: --set KEY=VALUE (dotted keys)
    python -m agents.train --stop-at-criterion               # stop as soon as an evaluation meets the criterion
    python -m agents.train --resume runs/ppo_hover-seed0-... # continue a run to its budget
    python -m agents.train --resume RUN --set n_timesteps=4000000   # ... or to a larger one
    python -m agents.train --replay                          # also write the run's replay.rrd

PPO steps the native vector env through the SB3 adapter (:mod:`quadcopter_env.sb3`). Every ``eval_freq`` env
steps the deterministic policy flies the hover criterion (100 episodes, seeds from
:data:`~agents.evaluate.VALIDATION_SEED`) and the run folder is checkpointed. With ``--stop-at-criterion``
training ends at the first evaluation that meets the criterion with ``stop_successes`` hovering episodes (all
100 in the shipped config, for a margin on fresh seeds) and says when the criterion was first met; otherwise
it uses the config's whole budget (``n_timesteps``), which buys precision. At the end the saved policy, the
LQR baseline and the open-loop
``balanced`` controller fly the criterion on fresh seeds (:data:`~agents.evaluate.EVAL_SEED`) and the table is
printed. PPO collects whole rollouts of ``n_envs x n_steps`` env steps before each update, so it trains the
budget rounded up to a whole number of rollouts (the start line and the progress bar count those steps).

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
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import importlib.util
import json
import pickle
import shlex
import signal
import sys
import threading
import time
import warnings
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

try:  # the libraries load for seconds: a Ctrl-C meanwhile ends the command in one line, not a traceback
    import numpy as np
    import torch
    import yaml
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback
    from stable_baselines3.common.logger import CSVOutputFormat, Logger, make_output_format
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from agents.common import (
        DEFAULT_CONFIG,
        LearningRateSchedule,
        apply_overrides,
        atomic_write,
        atomic_write_text,
        check_parent_folder,
        load_config,
        policy_arguments,
        read_json_document,
        validate_config,
    )
    from agents.evaluate import (
        EVAL_SEED,
        MAX_SUITE_EPISODES,
        ROBUST_SEED,
        THROWN_SEED,
        VALIDATION_SEED,
        Evaluation,
        HoverCriterion,
        evaluate_controller,
        format_table,
        metrics_document,
        write_metrics,
    )
    from agents.policies import Controller, load_controller
    from quadcopter_env.env import EnvSettings
    from quadcopter_env.sb3 import make_sb3_vec_env
    from quadcopter_env.tasks import hover_action
except KeyboardInterrupt:
    if __name__ != "__main__":
        raise
    print("stopped by SIGINT while the libraries loaded: nothing was written", file=sys.stderr)
    raise SystemExit(128 + signal.SIGINT) from None

#: Baselines flown beside the trained policy in the final table.
BASELINES = ("lqr", "balanced")
#: Env steps between periodic evaluations when the config does not say.
DEFAULT_EVAL_FREQ = 32_768
#: Called after each periodic evaluation with the run's summary and the evaluation; a true return value once the
#: criterion is met stops training there (as ``stop_at_criterion`` does at its threshold).
EvaluationCallback = Callable[["TrainingSummary", Evaluation], "bool | None"]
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
    rollout_seconds: float = 0.0  #: the part of the clock spent collecting rollouts (the rest: PPO updates)
    status: str = "running"  #: running, finished, stopped_at_criterion, interrupted (early_stopped: by a sweep)
    criterion_timesteps: int | None = None  #: env steps when a periodic evaluation first met the criterion
    criterion_seconds: float | None = None  #: training clock then
    stop_timesteps: int | None = None  #: with stop_at_criterion: env steps when training stopped
    stop_seconds: float | None = None  #: training clock then
    resumes: int = 0
    stop_signal: str | None = None  #: the signal (SIGINT, SIGTERM) that stopped the last session, if any
    evaluations: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    @property
    def criterion_met(self) -> bool:
        return self.criterion_timesteps is not None

    @property
    def steps_per_second(self) -> float:
        return self.num_timesteps / self.train_seconds if self.train_seconds > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        """The ``training`` section of ``metrics.json``. The folder's path is left out: the section describes the
        folder it is in, wherever that folder is moved or copied."""
        out = dataclasses.asdict(self)
        del out["run_dir"]
        out["criterion_met"] = self.criterion_met
        out["steps_per_second"] = round(self.steps_per_second, 1)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], run_dir: str | Path | None = None) -> TrainingSummary:
        """The summary of the run in ``run_dir`` from its ``training`` section.

        A path stored by older versions is used only when ``run_dir`` is not given.
        """
        fields = {f.name for f in dataclasses.fields(cls)} - {"run_dir"}
        folder = Path(run_dir if run_dir is not None else data.get("run_dir", "."))
        return cls(run_dir=folder, **{k: v for k, v in data.items() if k in fields})

    @property
    def finished_budget(self) -> bool:
        """Whether the run has trained its whole budget."""
        return self.num_timesteps >= self.n_timesteps


# ----------------------------------------------------------------------------------------------------
# Building blocks


def check_seed(seed: int, n_envs: int, eval_episodes: int) -> None:
    """Training envs are seeded ``seed .. seed + n_envs - 1``: keep them clear of the evaluation seeds."""
    ranges = {
        "EVAL_SEED": (EVAL_SEED, EVAL_SEED + MAX_SUITE_EPISODES),
        "VALIDATION_SEED": (VALIDATION_SEED, VALIDATION_SEED + max(100, eval_episodes)),
        "ROBUST_SEED": (ROBUST_SEED, ROBUST_SEED + MAX_SUITE_EPISODES),
        "THROWN_SEED": (THROWN_SEED, THROWN_SEED + MAX_SUITE_EPISODES),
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
        document = read_json_document(self.metrics)
        document["training"] = summary.to_dict()
        atomic_write_text(self.metrics, _dump_json(document))

    def logger(self, tensorboard: bool) -> Logger:
        """SB3's logger for this folder: ``progress.csv`` continued (not truncated) on resume, and TensorBoard."""
        formats = [ContinuedCSV(self.path / "progress.csv")]
        if tensorboard:
            formats.append(make_output_format("tensorboard", str(self.path)))
        return Logger(str(self.path), formats)


def _dump_json(document: Mapping[str, Any]) -> str:
    return json.dumps(document, indent=2) + "\n"


class ContinuedCSV(CSVOutputFormat):
    """SB3's CSV log, continuing an existing ``progress.csv``: its rows are kept, and ``time/iterations`` counts
    on from its last row (SB3 restarts the count at every ``learn``)."""

    def __init__(self, path: Path) -> None:
        keys, last = _csv_header_and_last_row(path)
        self.file = path.open("r+" if keys else "w+")
        self.file.seek(0, 2)
        self.keys = keys
        self.separator, self.quotechar = ",", '"'
        iterations = last.get("time/iterations") or "0"
        self.iterations_before = int(float(iterations))

    def write(self, key_values: dict[str, Any], key_excluded: dict[str, tuple[str, ...]], step: int = 0) -> None:
        if "time/iterations" in key_values:
            key_values = {**key_values, "time/iterations": key_values["time/iterations"] + self.iterations_before}
        super().write(key_values, key_excluded, step)


def _csv_header_and_last_row(path: Path) -> tuple[list[str], dict[str, str]]:
    if not path.is_file() or path.stat().st_size == 0:
        return [], {}
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        last: dict[str, str] = {}
        for row in reader:
            last = row
        return list(reader.fieldnames or []), last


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
        self._rollout_started: float | None = None
        self._rollout_paused = 0.0

    def _on_training_start(self) -> None:
        self._next_eval = (self.num_timesteps // self.eval_freq + 1) * self.eval_freq
        self._started = time.perf_counter()
        self._paused = 0.0
        self._stopped = False

    def _on_rollout_start(self) -> None:
        self._rollout_started, self._rollout_paused = time.perf_counter(), self._paused

    def _on_rollout_end(self) -> None:
        if self._rollout_started is not None:
            pauses = self._paused - self._rollout_paused  # evaluations during the rollout are off the clock
            self.summary.rollout_seconds += time.perf_counter() - self._rollout_started - pauses
            self._rollout_started = None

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
            self.stop_here()
        self.checkpoint()
        # After the checkpoint: the caller (a Tune trial) may never return if it is ended at this report.
        asked = self.on_evaluation is not None and self.on_evaluation(self.summary, result)
        if asked and self.summary.criterion_met and not stop:
            stop = True
            self.stop_here()
            self.run.write_training(self.summary)
        self._paused += time.perf_counter() - pause
        return not stop

    def stop_here(self) -> None:
        """Training ends at this evaluation, at the criterion."""
        self.summary.status = "stopped_at_criterion"
        self.summary.stop_timesteps = self.num_timesteps
        self.summary.stop_seconds = self.summary.train_seconds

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


def plan_run_dir(output_dir: str | Path, name: str | None, config_name: str, seed: int) -> Path:
    """The folder a new run will use (nothing is created); ``FileExistsError`` if ``name`` is taken."""
    output_dir = check_parent_folder(output_dir, "--output-dir")
    base = name or f"{config_name}-seed{seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    path, k = output_dir / base, 2
    while path.exists():
        if name:
            raise FileExistsError(f"run folder {path} exists: pick another --run-name, or continue it: --resume {path}")
        path, k = output_dir / f"{base}-{k}", k + 1
    return path


def check_resume(run_dir: str | Path, config: Mapping[str, Any]) -> TrainingSummary:
    """The summary of the run to continue in ``run_dir`` with ``config``; ``ValueError`` if it cannot continue.

    A run continues with its own ``config.yaml``, only the budget ``n_timesteps`` may change; a run that has
    trained its budget continues only with a larger one.
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"--resume {run_dir}: not a run folder of agents.train (it has no config.yaml)")
    data = read_json_document(run_dir / "metrics.json").get("training")
    if not (run_dir / "model.zip").is_file() or data is None:
        raise FileNotFoundError(f"--resume {run_dir}: it has no model.zip and metrics.json training section to resume")
    saved = load_config(run_dir / "config.yaml")
    changed = sorted(k for k in set(saved) | set(config) if k != "n_timesteps" and saved.get(k) != config.get(k))
    if changed:
        raise ValueError(
            f"--resume {run_dir} continues the run as its config.yaml says; the given options change "
            f"{', '.join(changed)}: only n_timesteps (the budget) may change, or start a new run"
        )
    summary = TrainingSummary.from_dict(data, run_dir)
    trained, budget = summary.num_timesteps, config["n_timesteps"]
    if trained >= budget:
        reason = (
            f"the run has trained {trained:,} env steps of its budget of {budget:,} ({summary.status})"
            if budget == summary.n_timesteps
            else f"the budget n_timesteps={budget} is not above the {trained:,} env steps the run has trained"
        )
        larger = summary.n_timesteps if summary.n_timesteps > trained else 2 * trained
        raise ValueError(
            f"--resume {run_dir}: {reason}; to train on, raise the budget, e.g. --set n_timesteps={larger}"
        )
    check_run_files(run_dir)
    return summary


def check_run_files(run_dir: Path) -> None:
    """``ValueError`` naming ``model.zip`` or ``vecnormalize.pkl`` of ``run_dir`` if it cannot be read back."""
    for path, what, problem in (
        (run_dir / "model.zip", "a readable SB3 model", _model_problem),
        (run_dir / "vecnormalize.pkl", "readable VecNormalize statistics", _statistics_problem),
    ):
        found = problem(path) if path.is_file() else None
        if found:
            raise ValueError(
                f"--resume {run_dir}: {path} is not {what} ({found}): restore it from a copy of the run, "
                "or start a new run"
            )


def _model_problem(path: Path) -> str | None:
    """What makes ``path`` no SB3 archive: the checksums catch a torn or damaged file, the entries a foreign one."""
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
            missing = sorted({"data", "policy.pth"} - set(archive.namelist()))
    except Exception as err:  # a torn or foreign file fails in zipfile in several ways
        return f"{type(err).__name__}: {err}"
    if damaged:
        return f"its entry {damaged} is damaged"
    return f"it has no {' or '.join(missing)}" if missing else None


def _statistics_problem(path: Path) -> str | None:
    try:
        with path.open("rb") as f:
            statistics = pickle.load(f)
    except Exception as err:  # unpickling a damaged file can raise almost anything
        return f"{type(err).__name__}: {err}"
    return None if isinstance(statistics, VecNormalize) else f"it holds a {type(statistics).__name__}"


def check_options(*, tensorboard: bool = False, replay: bool = False) -> None:
    """Optional packages the options need, checked before a run starts."""
    if tensorboard and not _installed("tensorboard"):
        raise ImportError("--tensorboard needs TensorBoard: pip install tensorboard (or leave out --tensorboard)")
    if replay and not _installed("rerun"):
        raise ImportError("--replay needs the Rerun SDK: pip install 'quadcopter_env[replay]' (or leave out --replay)")


def _installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


class SignalGuard:
    """While active (``with guard:``), SIGINT and SIGTERM stop the work as ``KeyboardInterrupt``, once.

    SIGTERM (``timeout``, ``kill``, a job scheduler) thus stops a run as Ctrl-C does. Only the first signal
    raises; any later one, and any signal inside ``with guard.holding():``, is noted and waits, so a second
    Ctrl-C cannot tear the save that follows the first. Inside ``with guard.raising():`` (within a holding block)
    the first signal raises again, at once on entry if one was noted before: the phases a signal may stop are
    the raising blocks. ``received`` is the first signal (None: none came). Outside the main thread (where
    Python cannot set handlers) it does nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.received: int | None = None
        self._holding = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> SignalGuard:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, old in self._previous.items():
            signal.signal(s, old)
        self._previous = {}

    @contextlib.contextmanager
    def holding(self) -> Iterator[None]:
        """Within the block, signals are noted, not raised."""
        with self._hold(True):
            yield

    @contextlib.contextmanager
    def raising(self) -> Iterator[None]:
        """Within the block the first signal raises ``KeyboardInterrupt`` (on entry, if it came before)."""
        with self._hold(False):
            if self.received is not None:
                raise KeyboardInterrupt
            yield

    @contextlib.contextmanager
    def _hold(self, holding: bool) -> Iterator[None]:
        before, self._holding = self._holding, holding
        try:
            yield
        finally:
            self._holding = before

    def _handle(self, signum: int, frame: Any) -> None:
        first = self.received is None
        if first:
            self.received = signum
        if self._holding or not first:  # the first signal interrupts; later ones wait for the save
            print("saving the run: it stops once its files are complete", file=sys.stderr, flush=True)
            return
        raise KeyboardInterrupt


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

    ``config`` is a validated training config (:func:`agents.common.load_config`); for a resumed run it is the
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


class RolloutProgressBar(ProgressBarCallback):
    """SB3's progress bar, its total the env steps PPO trains (:func:`steps_to_train`; SB3's own bar counts to
    the budget and ends past it when the budget is not a multiple of a rollout)."""

    def __init__(self, total_steps: int) -> None:
        super().__init__()
        self.total_steps = total_steps

    def _on_training_start(self) -> None:
        from tqdm import TqdmExperimentalWarning
        from tqdm.rich import tqdm  # SB3's bar (the train extra installs it)

        with warnings.catch_warnings():  # tqdm calls its rich bar experimental; SB3 silences that too
            warnings.simplefilter("ignore", TqdmExperimentalWarning)
            self.pbar = tqdm(total=self.total_steps)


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


def final_evaluation(run_dir: Path, env_kwargs: Mapping[str, Any], seed: int = EVAL_SEED) -> list[Evaluation]:
    """The saved policy, LQR and the open-loop ``balanced`` controller on the hover criterion, fresh seeds."""
    controller, kwargs = load_controller(run_dir)
    results = [evaluate_controller(controller, kwargs, name="ppo", seed=seed)]
    for name in BASELINES:  # built for the env's model and observation mode
        baseline, _ = load_controller(name, dict(env_kwargs))
        results.append(evaluate_controller(baseline, env_kwargs, name=name, seed=seed))
    return results


# ----------------------------------------------------------------------------------------------------
# Command line


def main(argv: Sequence[str] | None = None) -> TrainingSummary:
    """Run the command line; returns the summary (exits with status 130 after Ctrl-C)."""
    program = argv is None  # the process is this command (not a caller of main): it may ignore late signals
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="python -m agents.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, help=f"training config (YAML; default {DEFAULT_CONFIG.name})")
    parser.add_argument("--seed", type=int, help="training seed (overrides the config's)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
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
            print(_summary_line(summary))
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


def _checked_config(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[dict[str, Any], str]:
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
        parser.error(str(err))
    return config, config_name


def _final_outputs(args: argparse.Namespace, summary: TrainingSummary, env_kwargs: Mapping[str, Any]) -> None:
    """The final evaluation (unless ``--no-eval``) and, with ``--replay``, the replay."""
    if not args.no_eval:
        results = final_evaluation(summary.run_dir, env_kwargs)
        print(format_table(results))
        write_metrics(summary.run_dir / "metrics.json", metrics_document(results, env_kwargs))
    if args.replay:
        from agents.replay import viewer_command, write_replay

        replay = write_replay(summary.run_dir, summary.run_dir / "replay.rrd", episodes=4, seed=EVAL_SEED)
        print(f"wrote {replay['output']}: open it with {shlex.join(viewer_command(replay['output']))}")


def _config_from_args(args: argparse.Namespace) -> tuple[dict[str, Any], str]:
    """The run's config and name from the command line; a resumed run keeps its own config (budget aside)."""
    overrides = [*args.set, *([f"seed={args.seed}"] if args.seed is not None else [])]
    if args.resume is None:
        path = args.config or DEFAULT_CONFIG
        return apply_overrides(load_config(path), overrides), path.stem
    given = [name for name, value in (("--config", args.config), ("--output-dir", args.output_dir),
                                      ("--run-name", args.run_name)) if value is not None]  # fmt: skip
    if given:
        raise ValueError(
            f"--resume {args.resume} continues that run in its own folder with its own config.yaml: "
            f"leave out {', '.join(given)} (or start a new run without --resume)"
        )
    if not (args.resume / "config.yaml").is_file():
        raise FileNotFoundError(f"--resume {args.resume}: not a run folder of agents.train (it has no config.yaml)")
    return apply_overrides(load_config(args.resume / "config.yaml"), overrides), args.resume.name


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
        then = f"evaluate it with: python -m agents.evaluate {summary.run_dir} {' '.join(BASELINES)}"
    line = f"stopped by {signame} after {summary.num_timesteps:,} env steps{done}"
    _exit(signame, f"{line}: saved {summary.run_dir / 'model.zip'}; {then}", program)


def _exit(signame: str, line: str, program: bool) -> None:
    """Print ``line`` and exit with 128 + the signal's number (a program: ignoring later signals, as it ends)."""
    if program and threading.current_thread() is threading.main_thread():
        for s in SignalGuard.SIGNALS:
            signal.signal(s, signal.SIG_IGN)
    print(line, file=sys.stderr)
    raise SystemExit(128 + signal.Signals[signame].value)


def _summary_line(summary: TrainingSummary) -> str:
    lines = [
        f"trained {summary.num_timesteps:,} env steps in {summary.train_seconds:.1f} s of training "
        f"({summary.steps_per_second:,.0f} env steps/s): {summary.rollout_seconds:.1f} s collecting rollouts, "
        f"{summary.train_seconds - summary.rollout_seconds:.1f} s in PPO updates"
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
