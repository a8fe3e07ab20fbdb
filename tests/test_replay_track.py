"""Rerun replays of the tracking task: the reference path, its moving point and the tracking error, read back from
the ``.rrd`` files (the readers of ``test_replay.py``)."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
import rerun as rr
from run_helpers import untrained_run
from test_replay import PLOT_GROUPS, expected_entities, ns, read_recording, temporal

import quadcopter_env  # noqa: F401  (registers Quadcopter-v0)
from agents import replay as replay_cli
from agents.policies import load_controller
from quadcopter_env.tasks import track
from quadcopter_env.tasks.hover import REWARD_TERMS as HOVER_TERMS
from quadcopter_env.tasks.hover import HoverTask
from quadcopter_env.viz.replay import (
    REFERENCE_PLOT_GROUPS,
    RecordReplay,
    RecordReplayVector,
    Trajectory,
    TrajectoryBuilder,
    plot_groups,
    plot_series_names,
)

#: Short tracking episodes on the cf2x, which the geometric baseline flies.
TRACK = {"task": "track", "model": "cf2x", "episode_seconds": 0.3}
DT = 0.01


@pytest.fixture(scope="module")
def geometric():
    """The geometric baseline for the tracking task's observation (the same for every reference)."""
    controller, _ = load_controller("geometric", TRACK)
    return controller


def expected_track_entities(vehicles: list[str]) -> set[str]:
    """The hover recording's entities, the target replaced by the reference path and point, and the
    tracking-error panel."""
    paths = expected_entities(vehicles) - {f"/world/targets/{v}" for v in vehicles}
    for v in vehicles:
        paths |= {f"/world/references/{v}", f"/world/reference_points/{v}", f"/plots/tracking_error_m/{v}"}
    return paths


def reference_entities(data: dict, vehicle: str) -> dict[str, tuple[np.ndarray, np.ndarray | list]]:
    """The reference strips (one per episode, at its start), the moving point and the tracking error of one
    vehicle: ``name -> (times in ns, values)``."""
    t_path, paths = temporal(data, f"/world/references/{vehicle}", "LineStrips3D:strips")
    t_point, points = temporal(data, f"/world/reference_points/{vehicle}", "Points3D:positions")
    t_error, errors = temporal(data, f"/plots/tracking_error_m/{vehicle}", "Scalars:scalars")
    return {
        "paths": (t_path, [np.array(p[0], dtype=np.float64) for p in paths]),
        "points": (t_point, np.array(points, dtype=np.float64)[:, 0]),
        "errors": (t_error, np.array(errors, dtype=np.float64)[:, 0]),
    }


def fly_track(env: gym.Env, controller, seed: int) -> tuple[list[tuple], np.ndarray]:
    """One episode: the reset and step returns, and the env's task state after the reset and after each step."""
    returns = [env.reset(seed=seed)]
    task_states = [env.unwrapped.task_state]
    while True:
        step = env.step(controller(returns[-1][0][None])[0])
        returns.append(step)
        task_states.append(env.unwrapped.task_state)
        if step[2] or step[3]:
            return returns, np.array(task_states)


@pytest.mark.parametrize("reference", ["figure8", "waypoints"])
def test_a_single_env_recording_draws_each_episodes_reference_and_the_distance_to_it(tmp_path, geometric, reference):
    path = tmp_path / f"{reference}.rrd"
    env = RecordReplay(gym.make("Quadcopter-v0", reference=reference, **TRACK), path)
    task = env.unwrapped.settings.task
    flights = [fly_track(env, geometric, seed) for seed in (0, 1)]
    env.close()

    data = read_recording(path)
    assert set(data) == expected_track_entities(["vehicle_0"])
    ref = reference_entities(data, "vehicle_0")
    start_s, rows = 0.0, 0
    for (returns, task_states), path_times, strip in zip(flights, *ref["paths"], strict=True):
        n = len(returns)
        times = ns(start_s + DT * np.arange(n))
        # The path is logged once, at the episode's start: the closed form over the episode's state times.
        closed_form = track.reference_path(task, task_states[0], DT * np.arange(n))[:, 0:3]
        assert path_times == times[0]
        np.testing.assert_allclose(strip, closed_form, rtol=0, atol=1e-6)
        # The point is at the env's own reference (its task state after each step), row by row.
        np.testing.assert_array_equal(ref["points"][0][rows : rows + n], times)
        points = ref["points"][1][rows : rows + n]
        np.testing.assert_allclose(points, task_states[:, 0:3], rtol=0, atol=1e-6)
        np.testing.assert_allclose(points, closed_form, rtol=0, atol=1e-6)
        states = np.stack([returns[0][1]["state"]] + [step[4]["state"] for step in returns[1:]])
        np.testing.assert_array_equal(ref["errors"][0][rows : rows + n], times)
        distance = np.linalg.norm(states[:, 0:3] - task_states[:, 0:3], axis=1)
        np.testing.assert_allclose(ref["errors"][1][rows : rows + n], distance, rtol=0, atol=1e-12)
        assert distance.max() > 1e-3  # a real distance, not the reference compared with itself
        start_s, rows = start_s + n * DT, rows + n
    assert rows == len(ref["points"][0])
    # Another episode draws another phase (figure8) or other waypoints: its path replaces the first.
    assert np.max(np.abs(ref["paths"][1][0][0] - ref["paths"][1][1][0])) > 1e-2

    # The track task's own reward terms, named and valued as the env's info has them.
    _, names = data["/plots/reward_terms/vehicle_0"]["SeriesLines:names"]
    assert names == [list(track.REWARD_TERMS)] and track.REWARD_TERMS != HOVER_TERMS
    _, terms = temporal(data, "/plots/reward_terms/vehicle_0", "Scalars:scalars")
    returns = flights[0][0]
    expected = [[step[4][f"reward_{name}"] for name in track.REWARD_TERMS] for step in returns[1:]]
    np.testing.assert_array_equal(np.array(terms)[: len(expected)], expected)


def test_the_track_blueprint_adds_the_tracking_error_panel(tmp_path, geometric):
    path = tmp_path / "blueprint.rrd"
    env = RecordReplay(gym.make("Quadcopter-v0", **TRACK), path)
    fly_track(env, geometric, seed=2)
    env.close()
    reader = rr.chunk.RrdReader(path)
    [blueprint] = reader.blueprints()
    origins = []
    for chunk in reader.stream(store=blueprint).collect().stream():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            origins += [row[0] for row in batch.column("ViewBlueprint:space_origin").to_pylist()]
    assert {f"/plots/{group}" for group, _, _ in PLOT_GROUPS + REFERENCE_PLOT_GROUPS} <= set(origins)
    assert plot_groups(env.unwrapped.settings.task) == PLOT_GROUPS + REFERENCE_PLOT_GROUPS
    assert plot_groups(HoverTask()) == plot_groups() == PLOT_GROUPS


def drive_track_vector(envs: gym.vector.VectorEnv, path, steps: int, controller) -> tuple[np.ndarray, np.ndarray]:
    """Record ``steps`` step calls of 2 vehicles; the true states and task states after the reset and each call."""
    envs = RecordReplayVector(envs, path)
    obs, infos = envs.reset(seed=5)
    base = envs.unwrapped

    def task_states() -> np.ndarray:
        if hasattr(base, "task_states"):
            return base.task_states
        return np.stack(base.get_attr("task_state"))

    states, references = [infos["state"]], [task_states()]
    for _ in range(steps):
        obs, _, _, _, infos = envs.step(controller(obs))
        states.append(infos["state"])
        references.append(task_states())
    envs.close()
    return np.array(states), np.array(references)


@pytest.mark.parametrize("vectorization_mode", ["vector_entry_point", "sync"])
def test_a_vector_recording_draws_every_vehicles_reference_episode_by_episode(tmp_path, geometric, vectorization_mode):
    path = tmp_path / f"{vectorization_mode}.rrd"
    envs = gym.make_vec("Quadcopter-v0", num_envs=2, vectorization_mode=vectorization_mode, **TRACK)
    assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    task = envs.unwrapped.get_attr("settings")[0].task if vectorization_mode == "sync" else envs.unwrapped.settings.task
    steps = 70  # 0.3 s episodes: three for each vehicle
    states, task_states = drive_track_vector(envs, path, steps, geometric)

    data = read_recording(path)
    assert set(data) == expected_track_entities(["vehicle_0", "vehicle_1"])
    for i in range(2):
        ref = reference_entities(data, f"vehicle_{i}")
        # Next-step autoreset: every call gives each vehicle one state row (a step's or a reset's), dt apart.
        times = ns(DT * np.arange(steps + 1))
        np.testing.assert_array_equal(ref["points"][0], times)
        np.testing.assert_allclose(ref["points"][1], task_states[:, i, 0:3], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(ref["errors"][0], times)
        distance = np.linalg.norm(states[:, i, 0:3] - task_states[:, i, 0:3], axis=1)
        np.testing.assert_allclose(ref["errors"][1], distance, rtol=0, atol=1e-12)
        # One path per episode, at its reset row: the closed form from that row's draws.
        starts = np.round(ref["paths"][0] / ns(DT)).astype(int)
        assert len(starts) == 3 and starts[0] == 0
        ends = [*starts[1:], steps + 1]
        for start, end, strip in zip(starts, ends, ref["paths"][1], strict=True):
            closed_form = track.reference_path(task, task_states[start, i], DT * np.arange(end - start))
            np.testing.assert_allclose(strip, closed_form[:, 0:3], rtol=0, atol=1e-6)
            np.testing.assert_allclose(strip, task_states[start:end, i, 0:3], rtol=0, atol=1e-6)


# ----------------------------------------------------------------------------------------------------
# agents.replay


def test_agents_replay_of_the_geometric_baseline_on_the_track_task(tmp_path):
    out = tmp_path / "geometric.rrd"
    kwargs = ["--set", "task=track", "--set", "model=cf2x", "--set", "episode_seconds=0.3"]
    summary = replay_cli.main(["geometric", "--output", str(out), "-n", "2", *kwargs])
    assert [e["outcome"] for e in summary["episodes"]] == ["truncated", "truncated"]
    data = read_recording(out)
    assert set(data) == expected_track_entities(["vehicle_0", "vehicle_1"])
    for i in range(2):
        env = gym.make("Quadcopter-v0", **TRACK)
        env.reset(seed=i)  # episode i is reset with seed i: the same draws
        steps = summary["episodes"][i]["steps"]
        closed_form = track.reference_path(env.unwrapped.settings.task, env.unwrapped.task_state, DT * np.arange(31))
        ref = reference_entities(data, f"vehicle_{i}")
        assert steps == 30 and list(ref["paths"][0]) == [0]
        np.testing.assert_allclose(ref["paths"][1][0], closed_form[:, 0:3], rtol=0, atol=1e-6)
        np.testing.assert_array_equal(ref["points"][0], ns(DT * np.arange(31)))
        np.testing.assert_allclose(ref["points"][1], closed_form[:, 0:3], rtol=0, atol=1e-6)
        _, translation = temporal(data, f"/world/vehicle_{i}", "Transform3D:translation")
        position = np.array(translation, dtype=np.float64)[:, 0]
        distance = np.linalg.norm(position - closed_form[:, 0:3], axis=1)
        np.testing.assert_allclose(ref["errors"][1], distance, rtol=0, atol=1e-6)  # positions are stored as float32
        assert distance.max() > 1e-3


def test_agents_replay_of_a_run_folder_trained_on_the_track_task(tmp_path):
    run = untrained_run(tmp_path / "run", {"task": "track", "model": "cf2x", "episode_seconds": 0.2})
    summary = replay_cli.main([str(run), "-n", "1"])
    data = read_recording(summary["output"])
    assert set(data) == expected_track_entities(["vehicle_0"])
    _, names = data["/plots/reward_terms/vehicle_0"]["SeriesLines:names"]
    assert names == [list(track.REWARD_TERMS)]
    _, terms = temporal(data, "/plots/reward_terms/vehicle_0", "Scalars:scalars")
    _, total = temporal(data, "/plots/reward/vehicle_0", "Scalars:scalars")
    np.testing.assert_allclose(np.array(terms).sum(axis=1), np.array(total)[:, 0], atol=1e-12)


# ----------------------------------------------------------------------------------------------------
# Clear errors.


def test_a_track_trajectory_without_the_episodes_draws_is_refused_in_one_line():
    env = gym.make("Quadcopter-v0", **TRACK)
    obs, info = env.reset(seed=0)
    s = env.unwrapped.settings
    with pytest.raises(ValueError, match=r"needs task_state .* \(env\.unwrapped\.task_state\)$"):
        TrajectoryBuilder(s.dt, s.params, s.task).reset(obs, info)
    builder = TrajectoryBuilder(s.dt, s.params, s.task)
    builder.reset(obs, info, env.unwrapped.task_state)
    tr = builder.build()
    assert isinstance(tr, Trajectory) and tr.reward_term_names == track.REWARD_TERMS and tr.moving_reference
    with pytest.raises(ValueError, match="task_state is needed for task 'track'"):
        dataclasses.replace(tr, task_state=None)
    with pytest.raises(ValueError, match=rf"task_state must be {track.STATE_SIZE} finite numbers"):
        dataclasses.replace(tr, task_state=np.zeros(3))
    with pytest.raises(ValueError, match=r"reward_terms must have shape \(0, 8\)"):
        dataclasses.replace(tr, reward_terms=np.zeros((0, 7)))
    with pytest.raises(ValueError, match="no plot group 'thrust'; known: euler_rad"):
        plot_series_names("thrust", "x")


def test_a_recording_with_the_lookahead_draws_the_points_the_policy_observed(tmp_path):
    path = tmp_path / "lookahead.rrd"
    env = RecordReplay(gym.make("Quadcopter-v0", reference="waypoints", reference_lookahead=3, **TRACK), path)
    layout = env.unwrapped.settings.observation_layout
    hover = env.unwrapped.settings.hover_action
    returns, _ = fly_track(env, lambda obs: np.repeat(hover[None], len(obs), axis=0), seed=2)
    env.close()

    data = read_recording(path)
    assert set(data) == expected_track_entities(["vehicle_0"]) | {"/world/lookahead/vehicle_0"}
    times, points = temporal(data, "/world/lookahead/vehicle_0", "Points3D:positions")
    np.testing.assert_array_equal(times, ns(DT * np.arange(len(returns))))
    observations = [returns[0][0]] + [step[0] for step in returns[1:]]
    states = [returns[0][1]["state"]] + [step[4]["state"] for step in returns[1:]]
    for drawn, obs, state in zip(points, observations, states, strict=True):
        observed = np.stack([obs[layout[f"lookahead_{k}_m"]] for k in (1, 2, 3)]) + state[0:3]
        np.testing.assert_allclose(np.array(drawn, dtype=np.float64), observed, rtol=0, atol=1e-5)
