"""The hover criterion and the evaluation script: judged per episode, batched, seeded, reported."""

from __future__ import annotations

import itertools
import json
import re
import sys

import gymnasium as gym
import numpy as np
import pytest
from run_helpers import untrained_run

import quadcopter_env  # noqa: F401 (registers the ids)
from agents import evaluate as ev
from agents import export as export_cli
from agents import replay as replay_cli
from agents.evaluate import EVAL_SEED, HoverCriterion, Rollout, evaluate_controller, judge, rollout
from agents.policies import TRUST_NOTICE, baseline_controller
from quadcopter_env.physics.params import PRESETS

CRAZYFLIE = PRESETS["crazyflie"]


def synthetic(error_m: np.ndarray, tilt_deg: float = 1.0, terminated: np.ndarray | None = None) -> Rollout:
    """A rollout of 10 s at 100 Hz with the given distances ``(T, n)`` and a constant tilt."""
    steps, n = error_m.shape
    terminated = np.zeros(n, dtype=bool) if terminated is None else terminated
    return Rollout(
        dt=0.01,
        omega_hover=1000.0,
        error_m=error_m,
        tilt_rad=np.full((steps, n), np.radians(tilt_deg)),
        euler_rad=np.zeros((steps, n, 3)),
        omega_rad_s=np.full((steps, n, 4), 1000.0),
        reward=np.ones((steps, n)),
        steps_flown=np.where(terminated, steps // 2, steps),
        terminated=terminated,
        termination=np.where(terminated, "tilt", ""),
    )


def test_each_condition_of_the_criterion_decides_an_episode():
    steps = 1000
    error = np.full((steps, 6), 0.01)
    error[:500, 0] = 5.0  # far away in the first half only: still a success
    error[700, 1] = 0.10  # touches the 0.10 m bound in the window: fails (strictly under)
    error[500:, 2] = 0.049  # mean just under 0.05, max under 0.10: success
    error[500:, 3] = 0.051  # mean over 0.05: fails
    terminated = np.array([False, False, False, False, True, False])
    result = judge(synthetic(error, terminated=terminated))
    np.testing.assert_array_equal(result.success, [True, False, True, False, False, True])
    assert result.successes == 3 and result.crash_rate == pytest.approx(1 / 6)
    assert result.terminations == {"tilt": 1}

    tilted = judge(synthetic(np.full((steps, 2), 0.01), tilt_deg=10.5))
    assert tilted.successes == 0  # tilt must stay under 10 degrees


def test_steady_state_figures_are_over_the_window_of_surviving_episodes():
    error = np.full((1000, 3), 0.02)
    error[500:, 1] = 0.04
    error[:, 2] = 9.0  # terminated: left out of the steady-state figures
    result = judge(synthetic(error, terminated=np.array([False, False, True])))
    assert result.ss_error_mean_m == pytest.approx(0.03)
    assert result.ss_error_max_m == pytest.approx(0.04)
    assert np.isnan(result.episode_error_mean_m[2])
    assert result.motor_effort == 0.0  # every motor at the hover speed


def test_pass_needs_95_of_100_and_scales_with_the_episode_count():
    criterion = HoverCriterion()
    assert criterion.required_successes(100) == 95
    assert criterion.required_successes(20) == 19
    error = np.full((1000, 100), 0.01)
    error[600, :5] = 1.0
    assert judge(synthetic(error)).passed  # 95 of 100
    error[600, :6] = 1.0
    assert not judge(synthetic(error)).passed  # 94 of 100


def test_lqr_passes_and_open_loop_balanced_crashes_every_episode():
    lqr = evaluate_controller(baseline_controller("lqr", CRAZYFLIE), name="lqr")
    assert lqr.passed and lqr.successes == 100 and lqr.crash_rate == 0.0
    assert lqr.ss_error_mean_m < 1e-4
    balanced = evaluate_controller(baseline_controller("balanced", CRAZYFLIE), name="balanced")
    assert balanced.successes == 0 and balanced.crash_rate == 1.0 and not balanced.passed
    assert sum(balanced.terminations.values()) == 100
    assert balanced.motor_effort < 1e-6  # it holds the hover speed


def test_episode_i_starts_like_gym_make_reset_with_seed_plus_i():
    seen = []

    def hover(obs: np.ndarray) -> np.ndarray:
        seen.append(obs.copy())
        return baseline_controller("lqr", CRAZYFLIE)(obs)

    rollout(hover, {"episode_seconds": 0.05}, episodes=3, seed=EVAL_SEED)
    for i in range(3):
        obs, _ = gym.make("Quadcopter-v0", episode_seconds=0.05).reset(seed=EVAL_SEED + i)
        np.testing.assert_array_equal(seen[0][i], obs)


def test_rollout_gives_ended_episodes_no_more_steps_and_counts_their_length():
    balanced = baseline_controller("balanced", CRAZYFLIE)
    calls = []

    def counting(obs: np.ndarray) -> np.ndarray:
        calls.append(len(obs))
        return balanced(obs)

    run = rollout(counting, {"episode_seconds": 5.0}, episodes=4, seed=EVAL_SEED)
    assert run.terminated.all() and (run.steps_flown < 500).all()
    assert calls == [int((run.steps_flown > t).sum()) for t in range(len(calls))]
    after = np.arange(run.num_steps)[:, None] >= run.steps_flown[None, :]
    assert not run.error_m[after].any() and not run.omega_rad_s[after].any()


def test_rollout_reads_the_attitude_from_the_state_in_every_observation_mode():
    from agents.policies import load_controller

    runs, seen = {}, []
    for mode in ("euler", "rotation_matrix"):
        lqr, kwargs = load_controller("lqr", {"episode_seconds": 0.5, "observation": mode})

        def recording(obs: np.ndarray, lqr=lqr, mode=mode) -> np.ndarray:
            if mode == "euler":
                seen.append(obs.copy())
            return lqr(obs)

        runs[mode] = rollout(recording, kwargs, episodes=3, seed=EVAL_SEED)
    euler = runs["euler"].euler_rad
    assert np.abs(euler).max() > 0.05  # the starts are not level: the comparison means something
    # In the euler observation mode the observation's first three entries are these angles ...
    np.testing.assert_allclose(np.stack(seen[1:])[..., 0:3], euler[: len(seen) - 1], atol=1e-6)
    # ... and with the rotation matrix observed (its first row in those entries) the plot shows the same flight.
    np.testing.assert_allclose(runs["rotation_matrix"].euler_rad, euler, atol=1e-4)


def test_evaluation_is_deterministic_and_a_short_episode_is_refused():
    lqr = baseline_controller("lqr", CRAZYFLIE)
    a = rollout(lqr, episodes=5, seed=7)
    b = rollout(lqr, episodes=5, seed=7)
    np.testing.assert_array_equal(a.error_m, b.error_m)
    with pytest.raises(ValueError, match="set episode_seconds to at least 5"):
        evaluate_controller(lqr, {"episode_seconds": 2.0}, episodes=2)
    with pytest.raises(ValueError, match="episodes must be a positive integer"):
        rollout(lqr, episodes=0)


def test_cli_prints_the_table_writes_metrics_and_plots(tmp_path, capsys):
    metrics, png = tmp_path / "metrics.json", tmp_path / "plot.png"
    results = ev.main(["lqr", "balanced", "-n", "10", "--output", str(metrics), "--plot", str(png)])
    out = capsys.readouterr().out
    assert "lqr" in out and "balanced" in out and "10/10" in out and "0/10" in out
    nominal = json.loads(metrics.read_text())["suites"]["nominal"]
    assert set(nominal["results"]) == {"lqr", "balanced"} and nominal["skipped"] == {}
    assert nominal["results"]["lqr"]["successes"] == results["lqr"].successes == 10
    assert nominal["results"]["balanced"]["ss_error_mean_m"] is None  # NaN is not JSON
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_write_metrics_keeps_the_other_sections(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text(json.dumps({"training": {"num_timesteps": 5}, "evaluation": {"old": True}}))
    ev.write_metrics(path, {"new": True})
    assert json.loads(path.read_text()) == {"training": {"num_timesteps": 5}, "evaluation": {"new": True}}
    assert not [p for p in tmp_path.iterdir() if p.name != "metrics.json"]  # no temporary files left


def test_env_keywords_reach_the_evaluation(tmp_path):
    results = ev.main(["lqr", "-n", "3", "--set", "episode_seconds=6.0", "--output", str(tmp_path / "m.json")])
    assert results["lqr"].successes == 3
    document = json.loads((tmp_path / "m.json").read_text())
    assert document["suites"]["nominal"]["env"] == {"episode_seconds": 6.0}


def test_evaluate_writes_beside_the_training_evaluation_and_keeps_each_suites_latest(tmp_path, capsys):
    run = untrained_run(tmp_path / "run", {"episode_seconds": 5.0})
    training = {"training": {"status": "finished"}, "evaluation": {"results": {"ppo": {"episodes": 100}}}}
    metrics = run / "metrics.json"
    metrics.write_text(json.dumps(training))

    ev.main([str(run), "-n", "2"])  # into the run's own metrics.json
    ev.main(["lqr", "--suite", "robust", "-n", "3", "-o", str(metrics)])
    document = json.loads(metrics.read_text())
    assert {k: document[k] for k in training} == training  # what training wrote is all there
    assert set(document["suites"]) == {"nominal", "robust"}
    assert document["suites"]["nominal"]["results"]["run"]["episodes"] == 2
    assert document["suites"]["robust"]["results"]["lqr"]["seed"] == ev.ROBUST_SEED

    ev.main([str(run), "lqr", "-n", "4"])  # the suite's latest evaluation replaces its entry, the others stay
    document = json.loads(metrics.read_text())
    assert {k: document[k] for k in training} == training
    assert set(document["suites"]["nominal"]["results"]) == {"run", "lqr"}
    assert document["suites"]["nominal"]["results"]["run"]["episodes"] == 4
    assert document["suites"]["robust"]["results"]["lqr"]["episodes"] == 3
    assert f"wrote {metrics} (section suites: nominal)" in capsys.readouterr().out


def test_the_table_separates_its_columns_and_names_their_units():
    error = np.full((1000, 3), 0.02)
    survivors = judge(synthetic(error), name="a_long_controller_name")
    crashed = judge(synthetic(error, terminated=np.ones(3, dtype=bool)), name="x")
    header, rule, *rows, legend = ev.format_table([survivors, crashed]).splitlines()
    assert re.split(r" {2,}", header) == list(ev.HoverCriterion.TABLE_HEADERS)
    assert "ss error mean (m)" in header and "ss tilt max (deg)" in header
    # Each column has its own rule, two spaces apart, and every cell lies within its column's rule.
    spans = [m.span() for m in re.finditer(r"-+", rule)]
    assert len(spans) == len(ev.HoverCriterion.TABLE_HEADERS) and all(
        b[0] - a[1] == 2 for a, b in itertools.pairwise(spans)
    )
    for line in (header, *rows):
        assert all(line[a[1] : b[0]] == "  " for a, b in itertools.pairwise(spans)), line
        assert len(line) == spans[-1][1]
    cells = [line.split() for line in rows]
    assert cells[0][:4] == ["a_long_controller_name", "3/3", "yes", "0%"] and cells[0][4] == "0.02"
    assert cells[1] == ["x", "0/3", "no", "100%", "-", "-", "-", "0"]
    assert legend.startswith("hover: not terminated")


@pytest.mark.parametrize("cli", [ev.main, replay_cli.main, export_cli.main], ids=["evaluate", "replay", "export"])
def test_every_command_that_loads_a_run_folder_says_in_its_help_that_it_runs_its_code(cli, capsys):
    with pytest.raises(SystemExit):
        cli(["--help"])
    assert TRUST_NOTICE in " ".join(capsys.readouterr().out.split())
    assert "**A run folder is code.**" in sys.modules[cli.__module__].__doc__
