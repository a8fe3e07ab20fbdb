"""What success is, as a task declares it: the record of a batch of episodes (:class:`Rollout`), a criterion's
result (:class:`Evaluation`), the held-out suites (:class:`Suite`) and the seed ranges they own.

A task module declares its evaluation with these optional names, which ``register_task`` checks and
``agents.evaluate`` and ``agents.train`` read (no module outside the task names a task's suites or criterion):

=================  =================================================================================================
name               what
=================  =================================================================================================
``CRITERION``      a :class:`Criterion`: when an episode succeeds (``judge``), its table (``format_table``) and the
                   figure training logs (``HEADLINE``); hover's criterion for a task without one
``SUITES``         a tuple of :class:`Suite` that fly the task (the task's keyword ``task=NAME`` among their
                   keywords, the default task's without it), each with held-out seeds of its own
``DEFAULT_SUITES`` the suite names ``agents.evaluate`` flies for a run of the task without ``--suite``
``BASELINES``      the baselines ``agents.train``'s final table flies beside a trained policy of the task
``describe``       ``describe(settings) -> str``: the task's settings in words (``{task}`` in a suite's line)
=================  =================================================================================================

Seeds: every suite owns ``[seed, seed + MAX_SUITE_EPISODES)``; the registry refuses overlapping ranges, and
training seeds stay below them (``agents.train`` refuses an overlap).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

#: First episode seed of the final evaluation (``seed, seed + 1, ...``); no training run uses this range.
EVAL_SEED = 1_000_000
#: First episode seed of the periodic evaluation during training (used to stop at the criterion).
VALIDATION_SEED = 2_000_000
#: Episodes a suite can fly (``--episodes``); each suite owns this many seeds from its first.
MAX_SUITE_EPISODES = 1000


@dataclasses.dataclass(frozen=True)
class Suite:
    """A fixed set of env keywords and held-out episode seeds that a controller is judged on.

    ===============  ===============================================================================================
    attribute        meaning
    ===============  ===============================================================================================
    ``name``         the ``--suite`` name
    ``seed``         first episode seed (``seed, seed + 1, ...``)
    ``env``          the suite's env keywords; they replace the controller's own, except the controller keywords
                     the suite does not fix (``agents.evaluate.CONTROLLER_KEYWORDS``)
    ``description``  one line for the table; ``{task}`` in it stands for the flown task's settings in words
                     (the task's ``describe``)
    ``criterion``    the name of the criterion an episode is judged on (the suite's task's ``CRITERION``)
    ===============  ===============================================================================================
    """

    name: str
    seed: int
    env: Mapping[str, Any]
    description: str
    criterion: str

    @property
    def task(self) -> str:
        """The task the suite flies (``env["task"]``, the default task without it)."""
        from quadcopter_env.registration import DEFAULT_TASK

        return str(self.env.get("task", DEFAULT_TASK))

    def describe(self, env_kwargs: Mapping[str, Any]) -> str:
        """The suite's line for the env ``env_kwargs`` flown: ``{task}`` filled with the task's settings in words
        (the task's ``describe``; ``task NAME`` for a task without one)."""
        if "{task}" not in self.description:
            return self.description
        from quadcopter_env.engine.settings import EnvSettings
        from quadcopter_env.registration import TASKS

        describe = getattr(TASKS.get(self.task), "describe", None)
        words = describe(EnvSettings.from_kwargs(**env_kwargs).task) if describe else f"task {self.task}"
        return self.description.format(task=words)

    @property
    def line(self) -> str:
        """The suite's line as the tables print it, from its own keywords."""
        return self.describe(self.env)


@dataclasses.dataclass(frozen=True)
class Rollout:
    """What ``n`` lockstep episodes of ``T`` control steps recorded (time-major arrays, SI units).

    ``error_m`` is the distance to the reference position (the task state's ``reference_N`` after each step:
    the moving reference of the tracking task, the target of hover), ``tilt_rad`` the angle of c_z from n_z,
    ``euler_rad`` the paper's roll, pitch, yaw of the true state (in every observation mode), ``omega_rad_s``
    the applied motor speeds, ``reward`` the per-step reward. Rows after an episode's end (``steps_flown``)
    belong to no episode and are zero. ``layout`` is the airframe's (:data:`~quadcopter_env.physics.params.MOTOR_ORDER`
    names the motors of ``omega_rad_s``).
    """

    dt: float
    omega_hover: float
    error_m: np.ndarray  #: (T, n)
    tilt_rad: np.ndarray  #: (T, n)
    euler_rad: np.ndarray  #: (T, n, 3)
    omega_rad_s: np.ndarray  #: (T, n, 4)
    reward: np.ndarray  #: (T, n)
    steps_flown: np.ndarray  #: (n,) int, the episode's length in control steps
    terminated: np.ndarray  #: (n,) bool
    termination: np.ndarray  #: (n,) str, the reason ("" when not terminated)
    layout: str = "plus"

    @property
    def num_steps(self) -> int:
        return self.error_m.shape[0]

    @property
    def time_s(self) -> np.ndarray:
        """Time (s) at the end of each control step."""
        return self.dt * np.arange(1, self.num_steps + 1)


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """A criterion applied to a :class:`Rollout`, per episode and in summary.

    Steady-state figures are over the criterion's final window of the episodes that were not terminated
    (NaN if none was). Motor effort is the mean over the steps flown, motors and episodes of
    ``|omega - omega_hover| / omega_hover``: 0 for a vehicle that holds the hover speed.
    """

    name: str
    episodes: int
    seed: int
    successes: int
    required: int
    passed: bool
    crash_rate: float
    ss_error_mean_m: float  #: mean over surviving episodes of their mean distance in the window
    ss_error_max_m: float  #: largest distance in the window over surviving episodes
    ss_tilt_max_deg: float  #: largest tilt in the window over surviving episodes
    motor_effort: float
    mean_return: float
    terminations: dict[str, int]
    success: np.ndarray = dataclasses.field(repr=False)  #: (n,) bool, per episode
    episode_error_mean_m: np.ndarray = dataclasses.field(repr=False)  #: (n,) mean distance in the window

    def to_dict(self) -> dict[str, Any]:
        """The summary as plain JSON-ready values (per-episode arrays left out)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.repr}
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in out.items()}


class Criterion:
    """The interface of a task's ``CRITERION`` (subclass it as a frozen dataclass; :mod:`.hover` and
    :mod:`.track` have one each).

    ====================  ==========================================================================================
    name                  what
    ====================  ==========================================================================================
    ``name``              its name (``metrics.json``, a suite's ``criterion``, the table's second column)
    ``window_s``          the final part of an episode that is judged (s)
    ``success_fraction``  the share of episodes that must succeed (95 of 100)
    ``HEADLINE``          the :class:`Evaluation` field training logs and prints beside the successes
                          (``HEADLINE_TEXT``, ``HEADLINE_UNIT``: its words and unit there)
    ``LABEL``             its word in tables and training lines (``hover 97/100``)
    ``EVALUATION_TYPE``   the :class:`Evaluation` class ``judge`` returns
    ``judge``             ``(run, name, seed) -> Evaluation`` of every episode of a :class:`Rollout`
    ``format_table``      ``(results) -> str``: a table of its evaluations, one row each, and a legend
    ====================  ==========================================================================================
    """

    name: str
    window_s: float
    success_fraction: float
    #: The :class:`Evaluation` field training logs and prints beside the successes, and its words there.
    HEADLINE: ClassVar[str] = "ss_error_mean_m"
    HEADLINE_TEXT: ClassVar[str] = "ss error"
    HEADLINE_UNIT: ClassVar[str] = "m"
    #: The criterion's word in tables and training lines (``hover 97/100``).
    LABEL: ClassVar[str] = "hover"
    #: The :class:`Evaluation` class ``judge`` returns (its table is this criterion's).
    EVALUATION_TYPE: ClassVar[type[Evaluation]] = Evaluation

    def required_successes(self, episodes: int) -> int:
        """Successes needed to pass with ``episodes`` episodes (95 of 100)."""
        return math.ceil(self.success_fraction * episodes - 1e-9)

    def judge(self, run: Rollout, name: str = "", seed: int = EVAL_SEED) -> Evaluation:
        raise NotImplementedError(f"{type(self).__name__} defines no judge(run, name, seed)")

    def format_table(self, results: Sequence[Evaluation]) -> str:
        raise NotImplementedError(f"{type(self).__name__} defines no format_table(results)")


def window_figures(run: Rollout, window_s: float) -> dict[str, np.ndarray]:
    """Per-episode figures over the last ``window_s`` of ``run``: ``error_max_m``, ``error_mean_m``,
    ``tilt_max_deg`` ``(n,)``; refuses a window longer than the episodes in one line."""
    window = round(window_s / run.dt)
    if window < 1 or window > run.num_steps:
        raise ValueError(
            f"the criterion judges the last {window_s} s, but the episodes last "
            f"{run.num_steps * run.dt:g} s: set episode_seconds to at least {window_s}"
        )
    last = slice(run.num_steps - window, run.num_steps)
    return {
        "error_max_m": run.error_m[last].max(axis=0),
        "error_mean_m": run.error_m[last].mean(axis=0),
        "tilt_max_deg": np.degrees(run.tilt_rad[last].max(axis=0)),
    }


def evaluation(
    run: Rollout, name: str, seed: int, success: np.ndarray, required: int, window: Mapping[str, np.ndarray]
) -> Evaluation:
    """The :class:`Evaluation` of ``run`` whose episodes ``success`` marks, with the window's figures
    (:func:`window_figures`) over the episodes not terminated."""
    survived = ~run.terminated
    flown = np.arange(run.num_steps)[:, None] < run.steps_flown[None, :]
    deviation = np.abs(run.omega_rad_s / run.omega_hover - 1.0).mean(axis=2)
    reasons, counts = np.unique(run.termination[run.terminated], return_counts=True)

    def over_survivors(values: np.ndarray, reduce: Any) -> float:
        return float(reduce(values[survived])) if survived.any() else math.nan

    return Evaluation(
        name=name,
        episodes=int(success.size),
        seed=seed,
        successes=int(success.sum()),
        required=required,
        passed=bool(success.sum() >= required),
        crash_rate=float(run.terminated.mean()),
        ss_error_mean_m=over_survivors(window["error_mean_m"], np.mean),
        ss_error_max_m=over_survivors(window["error_max_m"], np.max),
        ss_tilt_max_deg=over_survivors(window["tilt_max_deg"], np.max),
        motor_effort=float(deviation[flown].mean()),
        mean_return=float(run.reward.sum(axis=0).mean()),
        terminations={str(r): int(c) for r, c in zip(reasons, counts, strict=True)},
        success=success,
        episode_error_mean_m=np.where(survived, window["error_mean_m"], np.nan),
    )


def figure(value: float) -> str:
    """A table cell of a figure: three significant digits, ``-`` for NaN (no episode survived)."""
    return "-" if math.isnan(value) else f"{value:.3g}"


def format_columns(headers: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """Lines of a plain-text table: the header, a rule under each column, the rows; two spaces between columns.

    The first column is aligned left (names), the others right (figures).
    """
    widths = [max(len(h), *(len(row[k]) for row in rows)) for k, h in enumerate(headers)]

    def line(cells: Sequence[str]) -> str:
        first, *rest = cells
        return "  ".join([f"{first:<{widths[0]}}", *(f"{c:>{w}}" for c, w in zip(rest, widths[1:], strict=True))])

    return [line(headers), "  ".join("-" * w for w in widths), *(line(row) for row in rows)]


def outcome_cells(r: Evaluation) -> tuple[str, str, str]:
    """The three cells every criterion's table starts with after the name: successes, pass, crash rate."""
    return f"{r.successes}/{r.episodes}", "yes" if r.passed else "no", f"{r.crash_rate:.0%}"
