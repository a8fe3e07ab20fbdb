"""Robustness suites of agents.evaluate, the lag-aware LQR, and replays of the realism observations."""

from __future__ import annotations

import itertools
import json
import math

import gymnasium as gym
import numpy as np
import pytest
from run_helpers import untrained_run

import agents.evaluate as ev
from agents import replay as replay_cli
from agents.evaluate import SUITES, evaluate_controller, suite_env_kwargs
from agents.policies import MOTOR_ORDER
from agents.train import check_seed
from quadcopter_env.control.lqr import LagLQRController, LQRController, euler_layout
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.params import LAYOUTS, resolve_params
from quadcopter_env.tasks.hover import TERMINATION_REASONS

CF2X = resolve_params("cf2x")


def test_suite_seeds_are_disjoint_and_training_refuses_them():
    firsts = sorted([*(s.seed for s in SUITES.values()), ev.VALIDATION_SEED])
    assert all(b - a >= ev.MAX_SUITE_EPISODES for a, b in itertools.pairwise(firsts))
    for seed in (ev.ROBUST_SEED - 10, ev.ROBUST_SEED + 999, ev.THROWN_SEED + 500, ev.EVAL_SEED + 900,
                 ev.TRACK_SEED + 1, ev.TRACK_ROBUST_SEED + 999):  # fmt: skip
        with pytest.raises(ValueError, match=r"overlaps the (EVAL_SEED|\w+ suite) episodes"):
            check_seed(seed, 128, 100)
    check_seed(0, 128, 100)


def test_nominal_keeps_the_runs_env_without_perturbations_and_the_others_fix_theirs():
    own = {"model": "cf2x", "observation": "rotation_matrix", "action_history": 8, "randomize": "cf2x",
           "disturbance": "l2f", "observation_noise": "l2f", "episode_seconds": 10.0}  # fmt: skip
    nominal = suite_env_kwargs(SUITES["nominal"], own)
    assert nominal == {"model": "cf2x", "observation": "rotation_matrix", "action_history": 8, "episode_seconds": 10.0}
    assert suite_env_kwargs(SUITES["nominal"], {}) == {}  # a default run: today's criterion, unchanged
    robust = suite_env_kwargs(SUITES["robust"], {**own, "randomize": None, "model": "crazyflie"})
    assert robust == {"observation": "rotation_matrix", "action_history": 8, **SUITES["robust"].env}
    thrown = suite_env_kwargs(SUITES["thrown"], own)
    assert thrown["observation"] == "rotation_matrix" and thrown["max_tilt_rad"] == math.pi
    with pytest.raises(ValueError, match=r"^runs/x was made for observation='euler', but the thrown suite flies"):
        suite_env_kwargs(SUITES["thrown"], {"model": "cf2x"}, who="runs/x")


def test_thrown_starts_far_from_hover_and_never_ends_on_tilt():
    env = QuadcopterVectorEnv(200, **SUITES["thrown"].env)
    env.reset(seed=ev.THROWN_SEED)
    out, _, _ = env.step_arrays(np.zeros((200, 4), dtype=np.float32))
    env.close()
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (out.state[:, 7] ** 2 + out.state[:, 8] ** 2), -1, 1)))
    assert tilt.max() > 70.0  # starts tilted up to 90 degrees
    assert not np.any(out.termination == TERMINATION_REASONS.index("tilt"))  # never ends on tilt
    with pytest.raises(ValueError, match=r"^max_tilt_rad must lie in \(0, pi/2\) with the Euler observation"):
        QuadcopterVectorEnv(1, max_tilt_rad=math.pi)


def test_rotation_matrix_observation_reads_as_the_euler_one():
    kw = {"model": "cf2x", "randomize": "cf2x"}
    e_obs, _ = gym.make("Quadcopter-v0", **kw).reset(seed=3)
    r_obs, _ = gym.make("Quadcopter-v0", observation="rotation_matrix", action_history=2, **kw).reset(seed=3)
    np.testing.assert_allclose(euler_layout(r_obs, "rotation_matrix", 2), e_obs, atol=2e-6)
    with pytest.raises(ValueError, match="observations must have shape"):
        euler_layout(r_obs, "rotation_matrix", 0)
    with pytest.raises(ValueError, match="the LQR reads the observation modes"):
        LQRController(CF2X, observation="imu")


def test_the_lqrs_read_past_the_position_error_integral():
    """Its 3 entries lie between the measurement and the action history: the LQRs read the same state."""
    kw = {"model": "cf2x", "randomize": "cf2x", "observation": "rotation_matrix", "action_history": 2}
    plain, integral = gym.make("Quadcopter-v0", **kw), gym.make("Quadcopter-v0", position_error_integral=0.5, **kw)
    p_obs, _ = plain.reset(seed=3)
    i_obs, _ = integral.reset(seed=3)
    for _ in range(5):
        p_obs, i_obs = plain.step(np.full(4, 0.3, np.float32))[0], integral.step(np.full(4, 0.3, np.float32))[0]
    assert i_obs.shape == (18 + 3 + 2 * 4,) and np.all(i_obs[18:21] != 0)
    np.testing.assert_array_equal(euler_layout(i_obs, "rotation_matrix", 2), euler_layout(p_obs, "rotation_matrix", 2))
    mode = {"observation": "rotation_matrix", "action_history": 2}
    for design in (LQRController, LagLQRController):  # one each: the lag-aware one keeps a state
        np.testing.assert_array_equal(design(CF2X, **mode)(i_obs[None]), design(CF2X, **mode)(p_obs[None]))
    with pytest.raises(
        ValueError, match=r"\(\.\.\., 26\), or \(\.\.\., 29\) with position_error_integral, got \(28,\)"
    ):
        euler_layout(i_obs[:-1], "rotation_matrix", 2)


def test_every_hover_suite_flies_the_runs_integral_radius():
    """The radius decides what the policy observes: a suite keeps the run's, as it keeps the integral's bound."""
    own = {"model": "cf2x", "observation": "rotation_matrix", "position_error_integral": 0.5, "randomize": "cf2x"}
    for suite in (s for s in SUITES.values() if s.task == "hover"):
        assert "position_error_integral_radius_m" not in suite_env_kwargs(suite, own)
        kwargs = suite_env_kwargs(suite, {**own, "position_error_integral_radius_m": 0.25})
        assert kwargs["position_error_integral_radius_m"] == 0.25, suite.name
        gym.make("Quadcopter-v0", **kwargs)


def test_lag_lqr_predicts_the_motor_speeds_the_env_applies():
    env = gym.make("Quadcopter-v0", model="cf2x")
    lqr = LagLQRController(CF2X)
    obs, _ = env.reset(seed=11)
    lqr.reset(1)
    worst = 0.0
    for _ in range(300):
        action = lqr(obs[None])[0]
        obs, _, terminated, _, info = env.step(action)
        worst = max(worst, float(np.abs(lqr.omega_est[0] - info["motor_speeds_rad_s"]).max()))
        assert not terminated
    assert worst < 1e-6 * float(CF2X.omega_max)


def test_lag_lqr_hovers_cf2x_where_the_instant_motor_design_crashes():
    kw = {"model": "cf2x"}
    lag = evaluate_controller(LagLQRController(CF2X), kw, episodes=20)
    plain = evaluate_controller(LQRController(CF2X), kw, episodes=20)
    assert lag.successes == 20 and lag.ss_error_mean_m < 0.02
    assert plain.successes == 0 and plain.crash_rate == 1.0


def test_cli_flies_every_suite_and_refuses_a_bad_suite(tmp_path, capsys):
    out = tmp_path / "m.json"
    results = ev.main(["lqr", "lqr_lag", "--suite", "all", "-n", "4", "--output", str(out)])
    text = capsys.readouterr().out
    assert "suite robust" in text and "suite thrown" in text and "successes per suite" in text
    assert set(results) == {f"{s}/{c}" for s in SUITES for c in ("lqr", "lqr_lag")}
    assert results["nominal/lqr"].seed == ev.EVAL_SEED and results["robust/lqr"].seed == ev.ROBUST_SEED
    assert out.read_text().count('"robust"') >= 1
    with pytest.raises(SystemExit):
        ev.main(["lqr", "--suite", "windy"])
    assert (
        "--suite must be one of nominal, robust, thrown, land, track, track_robust, track_fast, track_waypoints or "
        "all, got 'windy'" in capsys.readouterr().err
    )
    for suite in ("robust", "nominal"):  # one rule for every suite
        with pytest.raises(SystemExit):
            ev.main(["lqr", "--suite", suite, "-n", "1001"])
        line = capsys.readouterr().err.strip().splitlines()[-1]
        assert line.endswith("--episodes: a suite holds 1000 held-out episodes, got 1001: give at most 1000")


@pytest.fixture(scope="module")
def plus_run(tmp_path_factory):
    """An untrained '+'-layout run (the crazyflie default, Euler observation), as ``make train`` makes."""
    return untrained_run(tmp_path_factory.mktemp("plus") / "plus_run", {"episode_seconds": 5.0})


def usage_line(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as exit_info:
        ev.main(list(argv))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


def test_suite_takes_several_names_space_or_comma_separated(tmp_path, capsys):
    spaced = ev.main(["lqr", "--suite", "nominal", "robust", "-n", "2", "-o", str(tmp_path / "m.json")])
    comma = ev.main(["lqr", "--suite", "robust,nominal", "-n", "2"])
    assert set(spaced) == set(comma) == {"nominal/lqr", "robust/lqr"}
    np.testing.assert_array_equal(spaced["robust/lqr"].episode_error_mean_m, comma["robust/lqr"].episode_error_mean_m)
    assert set(json.loads((tmp_path / "m.json").read_text())["suites"]) == {"nominal", "robust"}
    capsys.readouterr()
    line = usage_line(capsys, "--suite", "robust", "lqr")  # sources after --suite are read as suites
    assert line.endswith("got 'lqr': give the run folders and baselines before --suite")
    assert usage_line(capsys, "--suite", "robust").endswith(
        "error: give at least one run folder or baseline "
        "(lqr, lqr_lag, geometric, zero, low, balanced, high, roll, pitch, yaw)"
    )


def test_all_skips_with_a_note_each_suite_a_run_cannot_fly_and_flies_the_rest(plus_run, capsys):
    """The README's robustness command on a '+' Euler hover run: nominal flies, the others are skipped."""
    results = ev.main([str(plus_run), "lqr", "lqr_lag", "--suite", "all", "-n", "2", "--set", "episode_seconds=5.0"])
    out = capsys.readouterr().out
    notes = [line for line in out.splitlines() if line.startswith("skipped ")]
    assert len(notes) == 7, notes
    assert notes[0].startswith(f"skipped plus_run in suite robust: {plus_run} was trained on the '+' layout")
    assert notes[1].startswith(f"skipped plus_run in suite thrown: {plus_run} was made for observation='euler'")
    for note, suite in zip(notes[2:], ("land", "track", "track_robust", "track_fast", "track_waypoints"), strict=True):
        assert note.startswith(f"skipped plus_run in suite {suite}: {plus_run} was made for task='hover'")
    assert set(results) == {"nominal/plus_run"} | {f"{s}/{c}" for s in SUITES for c in ("lqr", "lqr_lag")}
    suites = json.loads((plus_run / "metrics.json").read_text())["suites"]
    assert set(suites["robust"]["results"]) == {"lqr", "lqr_lag"} and set(suites["robust"]["skipped"]) == {"plus_run"}
    assert suites["nominal"]["skipped"] == {}
    # Named explicitly, a suite the run cannot fly is refused, before any episode flies.
    line = usage_line(capsys, str(plus_run), "--suite", "nominal", "thrown")
    assert "the thrown suite flies observation='rotation_matrix'" in line


def test_a_plus_layout_run_is_refused_on_the_x_layout_in_one_line(plus_run, tmp_path, capsys):
    assert set(MOTOR_ORDER) == set(LAYOUTS)
    files = {p.name: p.read_bytes() for p in plus_run.iterdir()}
    line = usage_line(capsys, str(plus_run), "--suite", "robust", "-n", "2")
    assert line.endswith(
        f"{plus_run} was trained on the '+' layout (motors front, left, back, right), but the robust suite flies "
        "the X layout (motors M1 front-right, M2 back-right, M3 back-left, M4 front-left): its actions would "
        "drive other motors; train it on that airframe (--set env.model=cf2x) or leave the robust suite out"
    )
    line = usage_line(capsys, str(plus_run), "-n", "2", "--set", "model=cf2x")  # nominal, another model asked
    assert "but the nominal suite with model='cf2x' flies the X layout" in line
    assert line.endswith("leave model out of --set")
    with pytest.raises(SystemExit):
        replay_cli.main([str(plus_run), "-o", str(tmp_path / "r.rrd"), "--set", "model=cf2x"])
    assert "but model='cf2x' flies the X layout" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in plus_run.iterdir()} == files and list(tmp_path.iterdir()) == []


def test_a_replay_records_the_rotation_matrix_observation_and_the_action_history(tmp_path):
    pytest.importorskip("rerun")
    from agents.replay import rollout as replay_rollout
    from agents.replay import write_replay

    kw = {"model": "cf2x", "observation": "rotation_matrix", "action_history": 3, "episode_seconds": 0.5}
    from agents.policies import load_controller

    controller, kwargs = load_controller("lqr_lag", kw)
    trajectories = replay_rollout(controller, kwargs, 2, seed=5)
    assert trajectories[0].observation.shape == (51, 18 + 12)
    assert trajectories[0].observation_mode == "rotation_matrix"
    out = write_replay("lqr_lag", tmp_path / "r.rrd", episodes=2, env_kwargs=kw)
    assert (tmp_path / "r.rrd").stat().st_size > 0 and out["output"]
