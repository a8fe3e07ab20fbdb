"""The landing task (``task="land"``, quadcopter_env/tasks/land.py): its reference, touchdown, reward, the
single and vector env alike, its suite flown by a baseline, and its recipe end to end (train, evaluate, export,
replay). It is added as files only: no other module names it."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from scipy.integrate import quad
from vector_helpers import SingleEnvs

import agents.evaluate as ev
from agents.policies import load_controller
from quadcopter_env.actuators.motor_speeds import hover_action
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.tasks import land

ROOT = Path(__file__).resolve().parent.parent
LEVEL = {"velocity": (0.0, 0.0, 0.0), "euler": (0.0, 0.0, 0.0), "body_rates": (0.0, 0.0, 0.0)}


def test_the_reference_descends_then_flares_and_its_velocity_and_acceleration_are_its_derivatives():
    task = land.LandTask()
    times = np.linspace(0.0, 10.0, 4001)
    path = land.reference_path(task, np.zeros(3), times)
    lowest = task.pad_z_m + task.contact_height_m - land.SINK_BELOW_CONTACT_M
    z, vz, az = path[:, 2], path[:, 5], path[:, 8]
    np.testing.assert_array_equal(path[:, :2], np.broadcast_to(task.target_N[:2], (times.size, 2)))
    assert z[0] == task.target_N[2] and np.all(np.diff(z) < 0) and np.all(z > lowest)
    # Linear at the descent speed down to the flare height, then slower, continuously.
    d_flare = land.FLARE_M + land.SINK_BELOW_CONTACT_M
    t_flare = (task.target_N[2] - lowest - d_flare) / task.descent_speed_m_s
    before = times < t_flare
    np.testing.assert_allclose(vz[before], -task.descent_speed_m_s, rtol=0, atol=1e-15)
    assert np.all(np.abs(vz[~before]) < task.descent_speed_m_s + 1e-12)
    # The velocity is the position's derivative, the acceleration the velocity's (central differences).
    dt = times[1] - times[0]
    np.testing.assert_allclose(np.gradient(z, dt)[1:-1], vz[1:-1], atol=2e-3)
    away = np.abs(times - t_flare) > 2 * dt  # the acceleration jumps where the flare begins
    np.testing.assert_allclose(np.gradient(vz, dt)[1:-1][away[1:-1]], az[1:-1][away[1:-1]], atol=2e-3)
    # Integrating the velocity from the start gives the height (the two closed forms agree).
    for t in (1.0, t_flare + 0.5, 9.0):
        i = round(t / dt)
        dz, _ = quad(
            lambda s: land.reference_path(task, np.zeros(3), np.array([s]))[0, 5], 0.0, times[i], points=[t_flare]
        )
        assert abs(task.target_N[2] + dz - z[i]) < 1e-9
    # A follower meets the pad at about v SINK / D, below the touchdown speed the task asks.
    assert task.descent_speed_m_s * land.SINK_BELOW_CONTACT_M / d_flare < task.touchdown_speed_m_s


def _touchdown(position, velocity, **kwargs):
    """The termination reason and reward of one step from ``position`` with ``velocity``, motors at hover."""
    env = gym.make("Quadcopter-v0", task="land", **kwargs)
    env.reset(seed=0, options={**LEVEL, "position": position, "velocity": velocity})
    p = env.unwrapped.settings.params
    hover = np.full(4, hover_action(p.omega_hover, p.omega_min, p.omega_max), dtype=np.float32)
    _, reward, terminated, _, info = env.step(hover)
    speed = float(np.linalg.norm(env.unwrapped.state[3:6]))
    return (info["termination"] if terminated else ""), reward, info, speed


@pytest.mark.parametrize(
    ("position", "velocity", "reason"),
    [
        ((0.05, 0.0, 0.021), (0.0, 0.0, -0.2), "landed"),
        ((0.05, 0.0, 0.021), (0.0, 0.0, -0.6), "hard_touchdown"),
        ((0.5, 0.0, 0.021), (0.0, 0.0, -0.2), "off_pad"),
        ((0.05, 0.0, 0.5), (0.0, 0.0, -0.2), ""),
    ],
)
def test_touchdown_lands_only_on_the_pad_slow_enough_and_pays_the_bonus_for_it(position, velocity, reason):
    got, reward, info, speed = _touchdown(position, velocity)
    assert got == reason
    weights, limit = land.LandWeights(), land.LandTask().touchdown_speed_m_s
    bonus = weights.landed * (1.0 - 0.5 * speed / limit) if reason == "landed" else 0.0
    assert math.isclose(info["reward_landed"], bonus, rel_tol=1e-12, abs_tol=0.0)
    assert reason != "landed" or weights.landed / 2 < bonus < weights.landed
    assert info["reward_crash"] == (-weights.crash if reason in ("hard_touchdown", "off_pad") else 0.0)
    assert math.isclose(reward, sum(v for k, v in info.items() if k.startswith("reward_")), rel_tol=1e-12)


def test_a_bad_landing_keyword_gives_one_line():
    for kwargs, message in (
        ({"pad_radius_m": 0.0}, "pad_radius_m must be positive"),
        ({"pad_z_m": -1.0}, "pad_z_m (-1.0 m) must not lie below ground_z_m"),
        ({"target_N": (0.0, 0.0, 0.31)}, "the start box reaches the pad"),
    ):
        with pytest.raises(ValueError) as err:
            gym.make("Quadcopter-v0", task="land", **kwargs)
        assert message in str(err.value) and "\n" not in str(err.value)


def test_its_vector_env_equals_its_single_envs_through_autoresets():
    n, kwargs = 3, {"task": "land", "episode_seconds": 0.3, "target_N": (0.0, 0.0, 0.4), "start_position_m": 0.1}
    vector, singles = QuadcopterVectorEnv(n, **kwargs), SingleEnvs(n, **kwargs)
    obs, _ = vector.reset(seed=10)
    np.testing.assert_array_equal(obs, singles.reset(seed=10))
    rng = np.random.default_rng(3)
    fall = np.full((n, 4), -0.6, dtype=np.float32)  # motors low: some episodes reach the pad in the window
    reasons = set()
    for _ in range(60):
        actions = (fall + 0.2 * rng.uniform(-1, 1, (n, 4))).astype(np.float32)
        reasons.update(singles.check(actions, *vector.step(actions)))
    assert reasons & {"landed", "hard_touchdown", "off_pad"}


def test_the_land_suite_is_the_tasks_and_the_lqr_with_lag_passes_it():
    suite = ev.SUITES["land"]
    assert suite.env["task"] == "land" and ev.criterion_for(suite.env) is land.CRITERION
    assert suite.line == "cf2x nominal, landing from 1 m at 0.25 m/s on a 0.2 m pad, touchdown under 0.3 m/s"
    controller, kwargs = load_controller("lqr_lag", dict(suite.env))
    result = ev.evaluate_controller(controller, kwargs, name="lqr_lag", episodes=20, seed=suite.seed,
                                    criterion=land.CRITERION)  # fmt: skip
    assert result.passed and result.successes >= 19 and result.crash_rate <= 0.05, ev.format_table([result])
    assert 3.0 < result.landing_time_mean_s < 8.0
    assert ev.format_table([result]).splitlines()[0].split()[:2] == ["controller", "land"]


def test_no_module_outside_its_own_file_names_the_landing_task():
    """The worked example of docs/extending.md: the task is its file and its register_task line."""
    pattern = re.compile(r"tasks\.land\b|\bLandTask\b|\bLandingCriterion\b|[\"']land[\"']")
    named = []
    for folder in ("quadcopter_env", "agents"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path.name != "land.py" and pattern.search(path.read_text()):
                named.append(str(path.relative_to(ROOT)))
    assert named == []


def test_the_landing_recipe_trains_evaluates_exports_and_replays(tmp_path):
    from agents import export, replay, train

    sets = ["n_envs=16", "n_steps=64", "batch_size=256", "n_epochs=1", "n_timesteps=1024", "eval_freq=1048576"]
    argv = ["--config", str(ROOT / "configs/ppo_land_cf2x.yaml"), *(a for s in sets for a in ("--set", s))]
    summary = train.main([*argv, "--output-dir", str(tmp_path), "--run-name", "landrun", "--no-progress-bar"])
    run = summary.run_dir
    assert summary.status == "finished" and yaml.safe_load((run / "config.yaml").read_text())["env"]["task"] == "land"
    final = json.loads((run / "metrics.json").read_text())["evaluation"]
    assert final["criterion"]["name"] == "landing" and set(final["results"]) == {"ppo", "lqr_lag"}
    results = ev.main([str(run), "--episodes", "5"])  # a landing run flies its land suite by default
    assert set(results) == {"landrun"} and results["landrun"].episodes == 5
    suites = json.loads((run / "metrics.json").read_text())["suites"]
    assert list(suites) == ["land"] and suites["land"]["criterion"]["name"] == "landing"
    header = export.main([str(run), "--format", "c"])
    assert "task 'land'" in Path(header["file"]).read_text()
    replay.main([str(run), "--episodes", "1", "--output", str(tmp_path / "land.rrd")])
    assert (tmp_path / "land.rrd").stat().st_size > 0
