"""The tracking suites of agents.evaluate (``track``, ``track_robust``): the distance to the moving reference,
the tracking criterion, the geometric baseline on them, and the refusal of a hover run."""

from __future__ import annotations

import json
import os
import re

import gymnasium as gym
import numpy as np
import pytest
from run_helpers import untrained_run

import agents.evaluate as ev
from agents.config import apply_overrides, load_config
from agents.evaluate import SUITES, Rollout, TrackingCriterion, TrackingEvaluation, judge, rollout, suite_env_kwargs
from agents.evaluate.cli import _plan
from agents.policies import load_controller
from agents.train.setup import check_config
from quadcopter_env.physics.dynamics import P_N
from quadcopter_env.tasks import track

TRACK = SUITES["track"]
REFERENCE = track.STATE["reference_N"]


def synthetic(error_m: np.ndarray, terminated: np.ndarray) -> Rollout:
    """A rollout of 10 s at 100 Hz with the given distances ``(T, n)``, level and at the hover speed."""
    steps, n = error_m.shape
    return Rollout(
        dt=0.01,
        omega_hover=1000.0,
        error_m=error_m,
        tilt_rad=np.zeros((steps, n)),
        euler_rad=np.zeros((steps, n, 3)),
        omega_rad_s=np.full((steps, n, 4), 1000.0),
        reward=np.ones((steps, n)),
        steps_flown=np.where(terminated, steps // 2, steps),
        terminated=terminated,
        termination=np.where(terminated, "flight_volume", ""),
    )


def test_the_track_suites_fly_the_tracking_task_on_their_own_seeds():
    assert TRACK.env == {"model": "cf2x", "task": "track", "reference": "figure8"}
    assert SUITES["track_robust"].env == {**TRACK.env, **{k: SUITES["robust"].env[k] for k in ev.PERTURBATION_KEYWORDS}}
    assert (TRACK.seed, SUITES["track_robust"].seed) == (ev.TRACK_SEED, ev.TRACK_ROBUST_SEED)
    assert {s.name: s.criterion for s in SUITES.values()} == {
        "nominal": "hover", "robust": "hover", "thrown": "hover", "land": "landing", "track": "tracking",
        "track_robust": "tracking", "track_fast": "tracking", "track_waypoints": "tracking",
    }  # fmt: skip
    # The fast figure eight: 3.0 m/s peak; the waypoint loops: drawn per episode; both under track_robust's
    # perturbations.
    fast, waypoints = SUITES["track_fast"], SUITES["track_waypoints"]
    assert fast.env == {**SUITES["track_robust"].env, "period_s": track.FAST_PERIOD_S}
    assert track.TrackTask(period_s=track.FAST_PERIOD_S).peak_speed_m_s() == pytest.approx(3.0, rel=1e-12)
    assert waypoints.env == {**SUITES["track_robust"].env, "reference": "waypoints"}
    seeds = [s.seed for s in SUITES.values()]
    assert len(set(seeds)) == len(seeds)
    criterion = TrackingCriterion()
    assert (criterion.window_s, criterion.rms_m) == (track.CRITERION_WINDOW_S, track.CRITERION_RMS_M)
    assert criterion.required_successes(100) == 95


def test_the_rollouts_distance_is_to_the_moving_reference_of_the_envs_own_task_state():
    """A constant hover command on the figure eight: each step's distance against a single env's own state and
    task state (``reference_N`` after the step), which moves away from the path's centre."""
    kwargs = {**TRACK.env, "episode_seconds": 1.0}
    balanced, _ = load_controller("balanced", kwargs)
    run = rollout(balanced, kwargs, episodes=3, seed=ev.TRACK_SEED)
    moved = 0.0
    for i in range(3):
        env = gym.make("Quadcopter-v0", **kwargs)
        obs, _ = env.reset(seed=ev.TRACK_SEED + i)
        expected, terminated = [], False
        while not terminated and len(expected) < run.num_steps:
            obs, _, terminated, _, _ = env.step(balanced(obs[None])[0])
            state, task_state = env.unwrapped.state, env.unwrapped.task_state
            expected.append(np.linalg.norm(state[P_N] - task_state[REFERENCE]))
            moved = max(moved, float(np.linalg.norm(task_state[REFERENCE] - env.unwrapped.settings.task.centre_N)))
        env.close()
        assert run.steps_flown[i] == len(expected) and run.terminated[i] == terminated
        np.testing.assert_allclose(run.error_m[: len(expected), i], expected, rtol=0, atol=1e-12)
    assert moved > 0.5  # the reference left the path's centre: the distance is not to the centre


def test_the_tracking_criterion_decides_on_the_rms_over_the_last_5_s():
    steps = 1000
    error = np.full((steps, 5), 0.05)
    error[:500, 0] = 1.0  # far away in the first half only: still a success
    error[500:, 1] = 0.0999  # RMS just under 0.1 m: success
    error[500:, 2] = 0.1  # RMS at 0.1 m: fails (strictly under)
    error[500:750, 3], error[750:, 3] = 0.0, 0.14  # RMS 0.099 (max 0.14, over the hover bound): success
    terminated = np.array([False, False, False, False, True])
    run = synthetic(error, terminated)
    result = judge(run, criterion=TrackingCriterion())
    assert isinstance(result, TrackingEvaluation)
    np.testing.assert_array_equal(result.success, [True, True, False, True, False])
    for i in range(5):
        flown = error[: run.steps_flown[i], i]
        assert result.success[i] == track.meets_tracking_criterion(flown, bool(terminated[i]), 100.0)
    np.testing.assert_allclose(result.episode_error_rms_m[:4], [0.05, 0.0999, 0.1, np.sqrt(0.14**2 / 2)], rtol=1e-12)
    assert np.isnan(result.episode_error_rms_m[4]) and result.terminations == {"flight_volume": 1}
    assert result.ss_error_rms_max_m == pytest.approx(0.1) and result.ss_error_max_m == pytest.approx(0.14)
    assert not judge(synthetic(error, terminated)).success[3]  # the hover criterion fails the same episode


@pytest.fixture(scope="module")
def geometric_track(tmp_path_factory):
    """``geometric`` on the track suite through the command line: its evaluations and metrics.json."""
    out = tmp_path_factory.mktemp("track") / "m.json"
    results = ev.main(["geometric", "lqr_lag", "--suite", "track", "-o", str(out)])
    return results, json.loads(out.read_text())


def test_the_criterion_of_a_recorded_track_episode_is_track_tracking_rms_m(geometric_track):
    """The evaluation's per-episode RMS against :func:`quadcopter_env.tasks.track.tracking_rms_m` of the recorded
    distances (a rollout of the same seeds), and its successes against ``meets_tracking_criterion``."""
    results, _ = geometric_track
    controller, kwargs = load_controller("geometric", suite_env_kwargs(TRACK, {}, adapts=True))
    run = rollout(controller, kwargs, episodes=100, seed=TRACK.seed)
    hz = 1.0 / run.dt
    rms = [track.tracking_rms_m(run.error_m[: run.steps_flown[i], i], hz) for i in range(100)]
    passes = [track.meets_tracking_criterion(run.error_m[: run.steps_flown[i], i], run.terminated[i], hz)
              for i in range(100)]  # fmt: skip
    evaluation = results["geometric"]
    np.testing.assert_array_equal(evaluation.episode_error_rms_m, np.where(run.terminated, np.nan, rms))
    np.testing.assert_array_equal(evaluation.success, passes)


def test_geometric_passes_the_track_suite_and_metrics_name_the_criterion(geometric_track, capsys):
    """Measured (``python -m agents.evaluate lqr_lag geometric --suite track --set model=cf2x``, 100 episodes):
    geometric 100/100, RMS up to 10.1 mm; lqr_lag (no velocity reference: it trails) 0/100, RMS 0.60 m."""
    results, metrics = geometric_track
    geometric, lqr_lag = results["geometric"], results["lqr_lag"]
    assert geometric.passed and geometric.successes == 100 and geometric.ss_error_rms_max_m < 0.05, geometric
    assert not lqr_lag.passed, lqr_lag
    entry = metrics["suites"]["track"]
    assert entry["criterion"] == {
        "name": "tracking", "window_s": 5.0, "rms_m": 0.1, "success_fraction": 0.95, "strict_rms_m": 0.05
    }  # fmt: skip
    assert entry["env"] == TRACK.env and entry["results"]["geometric"]["successes"] == geometric.successes
    assert entry["results"]["geometric"]["seed"] == ev.TRACK_SEED
    assert entry["results"]["geometric"]["strict_successes"] == 100  # every RMS under 0.05 m (the max above)


@pytest.fixture(scope="module")
def hover_run(tmp_path_factory):
    """An untrained hover run on cf2x (the X layout the track suites fly)."""
    return untrained_run(tmp_path_factory.mktemp("hover") / "hover_run", {"model": "cf2x", "episode_seconds": 5.0})


def test_a_hover_run_is_refused_by_the_track_suites_in_one_line_and_skipped_by_all(hover_run, capsys):
    for suite in ("track", "track_robust"):
        with pytest.raises(SystemExit) as exit_info:
            ev.main([str(hover_run), "--suite", suite, "-n", "2"])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err
        assert (
            err.strip()
            .splitlines()[-1]
            .endswith(
                f"error: {hover_run} was made for task='hover' (its observation lacks the track task's "
                f"reference_acceleration_m_s2, velocity_error_m_s), but the {suite} suite flies task='track': "
                "train with --config configs/ppo_track_cf2x.yaml, a track config "
                f"(or leave the {suite} suite out)"
            )
        )
    # Brought in by all (not named), the track suites skip it (a one-line note each) and fly the baseline.
    plan, skipped = _plan([str(hover_run), "geometric"], [TRACK, SUITES["track_robust"]], {}, strict=set())
    assert [(suite.name, name) for suite, name, _, _ in plan] == [("track", "geometric"), ("track_robust", "geometric")]
    assert set(skipped) == {("track", "hover_run"), ("track_robust", "hover_run")}
    assert skipped["track", "hover_run"].startswith(f"{hover_run} was made for task='hover'")


def test_geometric_passes_track_robust_where_lqr_lag_trails():
    """Measured (``python -m agents.evaluate lqr_lag geometric --suite track track_robust --set model=cf2x``):
    geometric 100/100, RMS 39.1 mm mean and 72.7 mm max; lqr_lag 0/100, RMS 0.60 m."""
    suite = SUITES["track_robust"]
    results = {}
    for name in ("geometric", "lqr_lag"):
        controller, kwargs = load_controller(name, suite_env_kwargs(suite, {}, adapts=True))
        results[name] = ev.evaluate_controller(
            controller, kwargs, name=name, seed=suite.seed, criterion=ev.criteria()[suite.criterion]
        )
    assert results["geometric"].successes >= 97 and results["geometric"].ss_error_rms_mean_m < 0.06, results
    assert results["lqr_lag"].successes == 0 and results["lqr_lag"].ss_error_rms_mean_m > 0.3, results


# ----------------------------------------------------------------------------------------------------
# The default suites follow the run's task; the skip hint trains a run the suite flies; overridden suites


@pytest.fixture(scope="module")
def track_run(tmp_path_factory):
    """An untrained tracking run on cf2x (the track suite's airframe)."""
    env = {"model": "cf2x", "task": "track", "episode_seconds": 5.0}
    return untrained_run(tmp_path_factory.mktemp("track") / "track_run", env)


def test_without_suite_a_track_run_flies_the_track_suite(track_run, capsys):
    assert ev.default_suites([str(track_run), "geometric"]) == ["track"]
    assert ev.default_suites(["geometric"]) == ["nominal"]  # baselines alone: the nominal suite, as before
    results = ev.main([str(track_run), "geometric", "-n", "1"])
    out = capsys.readouterr().out
    assert set(results) == {"track_run", "geometric"}
    assert results["track_run"].seed == ev.TRACK_SEED and isinstance(results["track_run"], TrackingEvaluation)
    assert "suite track: cf2x nominal, tracking the figure eight" in out
    suites = json.loads((track_run / "metrics.json").read_text())["suites"]
    assert set(suites) == {"track"} and suites["track"]["criterion"]["name"] == "tracking"


@pytest.mark.parametrize(
    ("suite", "own"),
    [
        ("track", {"episode_seconds": 5.0}),  # the crazyflie hover run of the shipped config
        ("track", {"model": "cf2x", "observation": "rotation_matrix", "action_history": 16}),
        ("track_robust", {"model": "cf2x", "action": "ctbr"}),
        ("nominal", {"model": "cf2x", "task": "track"}),
        ("thrown", {"model": "cf2x", "task": "track"}),
    ],
)
def test_the_skip_hint_of_another_task_names_a_training_that_works(suite, own, monkeypatch):
    """The hint's training config trains the suite's task and passes every check agents.train makes; the old
    hint, ``--set env.task`` on the run's config, kept the other task's reward weights and failed."""
    with pytest.raises(ev.SuiteMismatchError) as err:
        suite_env_kwargs(SUITES[suite], own, who="runs/x")
    hint = re.search(r"train with --config (\S+), a (\w+) config \(or leave the (\w+) suite out\)$", str(err.value))
    assert hint is not None, str(err.value)
    monkeypatch.chdir(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # the repository: configs/
    config = apply_overrides(load_config(hint.group(1)), [])
    check_config(config)
    assert config["env"].get("task", "hover") == SUITES[suite].task == hint.group(2) and hint.group(3) == suite


def test_an_overridden_suite_says_what_it_flew_and_is_stored_under_its_override(tmp_path, capsys):
    """``--set`` of a keyword that defines the suite (its own, its task's, a perturbation): the printed line
    describes the reference from the flown keywords, and the results go under ``track[reference=circle]``,
    never under the suite's own name; a keyword the suite leaves to the run (episode_seconds) keeps the name."""
    out = tmp_path / "m.json"
    results = ev.main(["geometric", "--suite", "track", "-n", "1", "--set", "reference=circle", "-o", str(out)])
    text = capsys.readouterr().out
    circle = track.TrackTask(reference="circle")
    peak = f"peak {circle.peak_speed_m_s():.2f} m/s"
    assert "suite track[reference=circle]: cf2x nominal, tracking the circle (" in text and peak in text
    assert "figure eight" not in text
    assert set(results) == {"geometric"}
    stored = json.loads(out.read_text())["suites"]
    assert (
        set(stored) == {"track[reference=circle]"} and stored["track[reference=circle]"]["env"]["reference"] == "circle"
    )
    assert ev.suite_label(TRACK, {"reference": "figure8", "model": "cf2x", "episode_seconds": 5.0}) == "track"
    assert ev.suite_label(TRACK, {"period_s": track.TrackTask().period_s}) == "track"  # the task's default
    assert ev.suite_label(TRACK, {"period_s": 5.0, "disturbance": "l2f"}) == "track[period_s=5.0,disturbance=l2f]"
    assert ev.suite_label(SUITES["robust"], {"randomize": None}) == "robust[randomize=null]"
    assert ev.suite_label(SUITES["nominal"], {"model": "cf2x"}) == "nominal"  # the run's own env, as --set makes it
    figure8 = ev.describe_suite(TRACK, TRACK.env, {})
    assert TRACK.line == figure8 and "{" not in ev.SUITES["track_robust"].line
    assert f"peak {track.TrackTask().peak_speed_m_s():.2f} m/s" in figure8 and "--set" not in figure8
