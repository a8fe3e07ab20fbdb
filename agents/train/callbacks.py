"""The SB3 callbacks of ``agents.train``: periodic evaluation and checkpoints with the training clock
(:class:`TrainingMonitor`), and the progress bar counted in the env steps PPO trains."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback

from agents.evaluate.rollouts import evaluate_controller
from agents.evaluate.suites import criterion_for
from agents.train.run_folder import RunFolder, TrainingSummary
from agents.train.setup import live_controller, stop_successes
from quadcopter_env.tasks.criteria import VALIDATION_SEED, Evaluation

#: Env steps between periodic evaluations when the config does not say.
DEFAULT_EVAL_FREQ = 32_768
#: Called after each periodic evaluation with the run's summary and the evaluation; a true return value once the
#: criterion is met stops training there (as ``stop_at_criterion`` does at its threshold).
EvaluationCallback = Callable[["TrainingSummary", Evaluation], "bool | None"]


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
            criterion=criterion_for(self.env_kwargs),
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
        # Each criterion names the figure it is decided on (the tracking criterion's: the RMS distance).
        criterion = criterion_for(self.env_kwargs)
        error_key, label = criterion.HEADLINE, criterion.LABEL
        entry[error_key] = result.to_dict()[error_key]
        self.summary.evaluations.append(entry)
        for key in ("successes", "crash_rate", error_key):
            if entry[key] is not None:
                self.logger.record(f"eval/{key}", entry[key])
        error = "-" if entry[error_key] is None else f"{entry[error_key]:.4f} {criterion.HEADLINE_UNIT}"
        print(
            f"{self.num_timesteps:>10,} steps {self.summary.train_seconds:7.1f} s  {label} "
            f"{result.successes:>3}/{result.episodes}  crash {result.crash_rate:4.0%}  "
            f"{criterion.HEADLINE_TEXT} {error}",
            flush=True,
        )

    def checkpoint(self) -> None:
        self.run.save_policy(self.model, self.venv)
        self.run.write_training(self.summary)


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
