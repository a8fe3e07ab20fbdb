"""A task owns its evaluation: its criterion, suites, default suites and baselines are the task module's names,
checked by ``register_task``, and ``agents.evaluate`` / ``agents.train`` read them from the registry."""

from __future__ import annotations

import dataclasses
import types

import numpy as np
import pytest

import agents.evaluate as ev
from agents.train import final_baselines
from agents.train.setup import check_seed
from quadcopter_env.registration import TASKS, register_task, task_criterion
from quadcopter_env.tasks import criteria, hover, track
from quadcopter_env.tasks.criteria import MAX_SUITE_EPISODES, Suite


def scratch_task(name: str, **names: object) -> types.ModuleType:
    """A task module with hover's compiled interface, its own settings class, and the given names."""
    module = types.ModuleType(f"{name}_module")
    module.__dict__.update({k: getattr(hover, k) for k in ("WEIGHTS", "REWARD_TERMS", "NUM_TERMS")})
    for k in ("TERMINATION_REASONS", "ROW_SIZE", "STATE_SIZE", "OBSERVATION", "OBSERVATION_SIZE", "row"):
        setattr(module, k, getattr(hover, k))
    for k in ("initial_s", "reference_s", "observation_s", "terminal_s", "reward_terms_s", "STATE", "ROW"):
        setattr(module, k, getattr(hover, k))
    settings = dataclasses.make_dataclass(f"{name}Task", [], bases=(hover.HoverTask,), frozen=True, eq=False)
    settings.__module__ = module.__name__
    module.NAME, module.SETTINGS = name, settings
    module.__dict__.update(names)
    return module


@dataclasses.dataclass(frozen=True)
class LowCriterion(criteria.Criterion):
    """Succeeds when the vehicle ends below ``max_z_m`` (a criterion only a task of its own would have)."""

    name: str = "low"
    window_s: float = 1.0
    success_fraction: float = 0.5
    LABEL = "low"

    def judge(self, run: criteria.Rollout, name: str = "", seed: int = 0) -> criteria.Evaluation:
        window = criteria.window_figures(run, self.window_s)
        success = ~run.terminated & (window["error_max_m"] < 1.0)
        return criteria.evaluation(run, name, seed, success, self.required_successes(success.size), window)

    def format_table(self, results):
        return "\n".join(f"{r.name} {r.successes}/{r.episodes}" for r in results)


def test_the_shipped_tasks_own_their_suites_criteria_and_baselines():
    assert {s.name for s in hover.SUITES} == {"nominal", "robust", "thrown"}
    assert {s.name for s in track.SUITES} == {"track", "track_robust", "track_fast", "track_waypoints"}
    shipped = [s.name for s in (*hover.SUITES, *track.SUITES)]
    assert list(ev.SUITES)[:3] == ["nominal", "robust", "thrown"] and set(shipped) <= set(ev.SUITES)  # hover's first
    defaults = ev.task_default_suites()
    assert (defaults["hover"], defaults["track"]) == (("nominal",), ("track",))
    assert ev.criterion_for({"task": "track"}) is track.CRITERION and ev.criterion_for({}) is hover.CRITERION
    assert final_baselines({"task": "track"}) == ("geometric",) and final_baselines({}) == ("lqr", "balanced")
    # The names that lived in agents.evaluate are the task modules' own objects.
    assert ev.HoverCriterion is hover.HoverCriterion and ev.TrackingEvaluation is track.TrackingEvaluation
    assert (ev.ROBUST_SEED, ev.TRACK_SEED) == (hover.ROBUST_SEED, track.TRACK_SEED)
    with pytest.raises(AttributeError):
        ev.NoSuchName  # noqa: B018


def test_a_registered_tasks_suites_are_suite_names_and_its_criterion_judges_them():
    suite = Suite("low_nominal", 12_000_000, {"task": "low_scratch"}, "low on {task}", "low")
    module = scratch_task("low_scratch", SUITES=(suite,), DEFAULT_SUITES=("low_nominal",), CRITERION=LowCriterion())
    register_task("low_scratch", module)
    try:
        assert ev.all_suites()["low_nominal"] is suite
        chosen, strict = ev.parse_suites(["low_nominal"])
        assert chosen == [suite] and strict == {"low_nominal"}
        assert ev.task_default_suites()["low_scratch"] == ("low_nominal",)
        assert task_criterion("low_scratch").name == "low" and ev.criteria()["low"] is module.CRITERION
        assert suite.line == "low on task low_scratch"  # no describe hook: the task's name
        # Training keeps its seeds clear of the new suite's range, named in the one line.
        with pytest.raises(ValueError, match=r"overlaps the low_nominal suite episodes 12000000\.\.12000999"):
            check_seed(12_000_000 - 10, 16, 100)
        # Its criterion decides and formats; evaluate's table follows it.
        run = criteria.Rollout(
            dt=0.01,
            omega_hover=1.0,
            error_m=np.full((200, 2), 0.5),
            tilt_rad=np.zeros((200, 2)),
            euler_rad=np.zeros((200, 2, 3)),
            omega_rad_s=np.ones((200, 2, 4)),
            reward=np.zeros((200, 2)),
            steps_flown=np.array([200, 200]),
            terminated=np.array([False, True]),
            termination=np.array(["", "crash"]),
        )
        result = ev.judge(run, "x", criterion=module.CRITERION)
        assert (result.successes, result.required, result.passed) == (1, 1, True)
        assert ev.format_table([result], module.CRITERION) == "x 1/2"
    finally:
        TASKS.pop("low_scratch")


@pytest.mark.parametrize(
    ("names", "message"),
    [
        ({"CRITERION": "hover"}, "CRITERION must be a quadcopter_env.tasks.criteria.Criterion"),
        ({"SUITES": ({"name": "x"},)}, "SUITES must be a tuple of quadcopter_env.tasks.criteria.Suite"),
        ({"SUITES": (Suite("s", 9_100_000, {}, "", "hover"),)}, "suite 's' flies task='hover'; give it task="),
        (
            {"SUITES": (Suite("robust", 9_100_000, {"task": "bad_scratch"}, "", "hover"),)},
            "suite name 'robust' is task 'hover''s; rename it",
        ),
        (
            {"SUITES": (Suite("mine", hover.ROBUST_SEED + MAX_SUITE_EPISODES - 1, {"task": "bad_scratch"}, "", "h"),)},
            "within 1000 of 'hover''s suite 'robust' (3000000): give it a seed range of its own",
        ),
        ({"DEFAULT_SUITES": ("nominal",)}, "DEFAULT_SUITES names nominal, not among its SUITES"),
        ({"describe": "words"}, "describe must be a function"),
    ],
)
def test_a_tasks_evaluation_of_the_wrong_kind_is_refused_in_one_line(names, message):
    with pytest.raises(ValueError) as err:
        register_task("bad_scratch", scratch_task("bad_scratch", **names))
    assert message in str(err.value) and "\n" not in str(err.value)
    assert "bad_scratch" not in TASKS
