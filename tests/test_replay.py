"""Rerun replays, read back from the ``.rrd`` files without a viewer (``rr.chunk.RrdReader``, ``rerun rrd verify``)."""

from __future__ import annotations

import dataclasses
import shlex
import subprocess
import sys
import textwrap
from collections import defaultdict
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import rerun as rr
from run_helpers import untrained_run
from scipy.spatial.transform import Rotation

import quadcopter_env  # noqa: F401  (registers Quadcopter-v0)
from agents import replay as replay_cli
from quadcopter_env.control.lqr import LQRController
from quadcopter_env.layout import MEASUREMENTS
from quadcopter_env.physics.params import FRONT_MOTORS, MOTOR_ORDER, PRESETS
from quadcopter_env.physics.rotations import (
    euler_from_quat,
    euler_rates_from_body_rates,
    quat_from_euler,
    quat_from_xyzw,
    quat_to_xyzw,
    rotmat_from_quat,
)
from quadcopter_env.tasks.hover import REWARD_TERMS, HoverTask
from quadcopter_env.viz.render import ARM_RGB, FRONT_ARM_RGB
from quadcopter_env.viz.replay import (
    PLOT_GROUPS,
    RecordReplay,
    RecordReplayVector,
    ReplayWriter,
    Trajectory,
    TrajectoryBuilder,
    chain_episodes,
    import_rerun,
    quat_to_rerun,
    write_recording,
)

SHORT = {"episode_seconds": 0.5}
CRAZYFLIE = PRESETS["crazyflie"]


# ----------------------------------------------------------------------------------------------------
# Reading a recording back.


def read_recording(path: Path) -> dict[str, dict[str, tuple[np.ndarray, list]]]:
    """``entity -> component -> (times in ns, rows)`` of the temporal data, rows sorted by time.

    Static rows are under the time ``-1``.
    """
    columns: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for chunk in rr.chunk.RrdReader(path).stream().collect().stream():
        batch = chunk.to_record_batch()
        n = batch.num_rows
        times = [-1] * n if chunk.is_static else batch.column("sim_time").cast("int64").to_pylist()
        for name in batch.schema.names:
            if name.startswith("rerun.") or name == "sim_time":
                continue
            for t, row in zip(times, batch.column(name).to_pylist(), strict=True):
                columns[chunk.entity_path][name].append((t, row))
    out: dict[str, dict[str, tuple[np.ndarray, list]]] = {}
    for entity, comps in columns.items():
        out[entity] = {}
        for comp, rows in comps.items():
            rows.sort(key=lambda item: item[0])
            out[entity][comp] = (np.array([t for t, _ in rows]), [r for _, r in rows])
    return out


def temporal(data: dict, entity: str, component: str) -> tuple[np.ndarray, list]:
    times, rows = data[entity][component]
    keep = times >= 0
    return times[keep], [r for r, k in zip(rows, keep, strict=True) if k]


def ns(seconds: np.ndarray) -> np.ndarray:
    """Seconds rounded to integer nanoseconds, as the recording stores them."""
    return np.round(np.asarray(seconds) * 1e9).astype(np.int64)


def rrd_verify(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )


# ----------------------------------------------------------------------------------------------------
# Fixtures: real flights.


def fly(env: gym.Env, controller, seed: int) -> list[tuple]:
    """One episode through ``env``: the reset and step returns, in order."""
    returns = [env.reset(seed=seed)]
    while True:
        step = env.step(controller(returns[-1][0][None])[0])
        returns.append(step)
        if step[2] or step[3]:
            return returns


@pytest.fixture(scope="module")
def lqr_episode() -> tuple[Trajectory, list[tuple]]:
    env = gym.make("Quadcopter-v0", **SHORT)
    returns = fly(env, LQRController(env.unwrapped.params), seed=3)
    s = env.unwrapped.settings
    builder = TrajectoryBuilder(s.dt, s.params, s.task, vehicle="vehicle_0", start_time_s=0.25)
    builder.reset(*returns[0])
    for step in returns[1:]:
        builder.step(*step)
    return builder.build(), returns


@pytest.fixture(scope="module")
def lqr_file(lqr_episode, tmp_path_factory) -> Path:
    return write_recording(tmp_path_factory.mktemp("rrd") / "lqr.rrd", [lqr_episode[0]])


# ----------------------------------------------------------------------------------------------------
# The quaternion boundary.


def test_quat_to_rerun_is_xyzw_and_round_trips():
    q_wxyz = quat_from_euler(np.array([[0.3, -0.2, 1.1], [0.0, 0.0, np.pi / 2]]))
    q_xyzw = quat_to_rerun(q_wxyz)
    assert q_xyzw.dtype == np.float32
    np.testing.assert_array_equal(q_xyzw, np.roll(q_wxyz, -1, axis=-1).astype(np.float32))
    # Rerun's order is scipy's scalar-last order: the same rotation matrix.
    R_scipy = Rotation.from_quat(q_xyzw.astype(np.float64)).as_matrix()
    np.testing.assert_allclose(R_scipy, rotmat_from_quat(q_wxyz), atol=1e-6)
    np.testing.assert_allclose(q_xyzw[1], [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-7)
    np.testing.assert_array_equal(quat_from_xyzw(quat_to_xyzw(q_wxyz)), q_wxyz)


# ----------------------------------------------------------------------------------------------------
# One episode, read back.


def expected_entities(vehicles: list[str]) -> set[str]:
    paths = {"/world", "/world/ground", "/world/flight_volume", "/__properties"}
    for v in vehicles:
        paths |= {f"/world/{v}", f"/world/{v}/body", f"/world/{v}/rotors", f"/world/{v}/thrust"}
        paths |= {f"/world/trails/{v}", f"/world/targets/{v}", f"/events/{v}"}
        paths |= {f"/plots/{group}/{v}" for group, _, _ in PLOT_GROUPS}
    return paths


def test_entity_paths(lqr_file):
    assert set(read_recording(lqr_file)) == expected_entities(["vehicle_0"])


def test_one_row_per_step_on_the_timeline(lqr_file, lqr_episode):
    tr = lqr_episode[0]
    data = read_recording(lqr_file)
    t_state = ns(tr.times_s)
    assert tr.num_steps == 50 and tr.truncated
    # Motor speeds are held over the control period that starts at t_{k-1}; rewards belong to the state at t_k.
    expected_times = {
        ("/world/vehicle_0", "Transform3D:translation"): t_state,
        ("/plots/euler_rad/vehicle_0", "Scalars:scalars"): t_state,
        ("/plots/motor_speeds_rad_s/vehicle_0", "Scalars:scalars"): t_state[:-1],
        ("/world/vehicle_0/rotors", "Ellipsoids3D:colors"): t_state[:-1],
        ("/world/vehicle_0/thrust", "Arrows3D:vectors"): t_state[:-1],
        ("/plots/reward/vehicle_0", "Scalars:scalars"): t_state[1:],
        ("/world/trails/vehicle_0", "LineStrips3D:strips"): t_state[1:],
    }
    for (entity, comp), expected in expected_times.items():
        np.testing.assert_array_equal(temporal(data, entity, comp)[0], expected, err_msg=entity)


def test_logged_values_equal_the_trajectory(lqr_file, lqr_episode):
    tr, returns = lqr_episode
    data = read_recording(lqr_file)
    states = np.stack([returns[0][1]["state"]] + [step[4]["state"] for step in returns[1:]])
    np.testing.assert_array_equal(tr.state, states)

    _, translation = temporal(data, "/world/vehicle_0", "Transform3D:translation")
    np.testing.assert_array_equal(np.array(translation)[:, 0], states[:, 0:3].astype(np.float32))
    _, quaternion = temporal(data, "/world/vehicle_0", "Transform3D:quaternion")
    q_xyzw = np.array(quaternion)[:, 0]
    np.testing.assert_array_equal(q_xyzw, states[:, [7, 8, 9, 6]].astype(np.float32))

    _, motors = temporal(data, "/plots/motor_speeds_rad_s/vehicle_0", "Scalars:scalars")
    np.testing.assert_array_equal(np.array(motors), np.stack([step[4]["motor_speeds_rad_s"] for step in returns[1:]]))
    _, terms = temporal(data, "/plots/reward_terms/vehicle_0", "Scalars:scalars")
    expected_terms = [[step[4][f"reward_{name}"] for name in REWARD_TERMS] for step in returns[1:]]
    np.testing.assert_array_equal(np.array(terms), expected_terms)
    _, total = temporal(data, "/plots/reward/vehicle_0", "Scalars:scalars")
    np.testing.assert_array_equal(np.array(total)[:, 0], [step[1] for step in returns[1:]])
    np.testing.assert_allclose(np.array(terms).sum(axis=1), np.array(total)[:, 0], atol=1e-12)
    _, euler = temporal(data, "/plots/euler_rad/vehicle_0", "Scalars:scalars")
    obs = np.stack([returns[0][0]] + [step[0] for step in returns[1:]])
    np.testing.assert_array_equal(np.array(euler), obs[:, 0:3].astype(np.float64))

    _, names = data["/plots/reward_terms/vehicle_0"]["SeriesLines:names"]
    assert names == [list(REWARD_TERMS)]
    _, events = temporal(data, "/events/vehicle_0", "TextLog:text")
    assert len(events) == 2 and "start" in events[0][0] and "truncated after 50 steps" in events[1][0]


@pytest.mark.parametrize("observation", ["rotation_matrix", "imu"])
def test_modes_without_euler_angles_plot_the_true_states_measurement_and_x_airframes_name_their_motors(
    tmp_path, observation
):
    path = tmp_path / f"{observation}.rrd"
    kwargs = {"observation": observation, "action_history": 1, "position_error_integral": 0.5, "model": "cf2x"}
    env = RecordReplay(gym.make("Quadcopter-v0", observation_noise="l2f", episode_seconds=0.2, **kwargs), path)
    returns = fly(env, lambda obs: np.zeros((1, 4), dtype=np.float32), seed=4)
    target = env.unwrapped.settings.task.target_N
    env.close()
    data = read_recording(path)
    states = np.stack([returns[0][1]["state"]] + [step[4]["state"] for step in returns[1:]])
    plotted = {
        group: np.array(temporal(data, f"/plots/{group}/vehicle_0", "Scalars:scalars")[1])
        for group in ("euler_rad", "euler_rates_rad_s", "position_error_m", "velocity_m_s")
    }
    euler = euler_from_quat(states[:, 6:10])
    np.testing.assert_allclose(plotted["euler_rad"], euler, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        plotted["euler_rates_rad_s"], euler_rates_from_body_rates(euler, states[:, 10:13]), rtol=0, atol=1e-9
    )
    np.testing.assert_array_equal(plotted["position_error_m"], states[:, 0:3] - target)
    np.testing.assert_array_equal(plotted["velocity_m_s"], states[:, 3:6])
    # The noisy observation's own position error differs: the plot is the true state's.
    observed = np.stack([returns[0][0]] + [step[0] for step in returns[1:]])
    observed = observed[:, MEASUREMENTS[observation]["position_error_m"]]
    assert np.max(np.abs(observed - plotted["position_error_m"])) > 1e-4

    _, names = data["/plots/motor_speeds_rad_s/vehicle_0"]["SeriesLines:names"]
    assert names == [list(MOTOR_ORDER["x"])]
    _, colors = data["/world/vehicle_0/body"]["LineStrips3D:colors"]
    packed = [(r << 24) | (g << 16) | (b << 8) | 0xFF for r, g, b in (FRONT_ARM_RGB, ARM_RGB)]
    assert colors == [[packed[0] if j in FRONT_MOTORS["x"] else packed[1] for j in range(4)]]


def test_the_replay_module_exports_what_its_parts_define():
    from quadcopter_env.viz import record_replay, replay, trajectory

    assert replay.Trajectory is trajectory.Trajectory and replay.TrajectoryBuilder is trajectory.TrajectoryBuilder
    assert replay.chain_episodes is trajectory.chain_episodes
    assert replay.RecordReplay is record_replay.RecordReplay
    assert replay.RecordReplayVector is record_replay.RecordReplayVector
    assert all(hasattr(replay, name) for name in replay.__all__)
    with pytest.raises(AttributeError, match="has no attribute 'Recorder'"):
        replay.Recorder  # noqa: B018


def test_blueprint_is_in_the_file(lqr_file):
    reader = rr.chunk.RrdReader(lqr_file)
    [blueprint] = reader.blueprints()
    origins, overrides = [], []
    for chunk in reader.stream(store=blueprint).collect().stream():
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            origins += [row[0] for row in batch.column("ViewBlueprint:space_origin").to_pylist()]
        if "VisibleTimeRanges:ranges" in batch.schema.names:
            overrides.append(chunk.entity_path)
    assert "/world" in origins and "/events" in origins
    assert {f"/plots/{group}" for group, _, _ in PLOT_GROUPS} <= set(origins)
    assert len(overrides) == 1 and overrides[0].endswith("/world/trails/vehicle_0/visualizers")


def test_rerun_rrd_verify_accepts_the_file(lqr_file):
    result = rrd_verify(lqr_file)
    assert result.returncode == 0, result.stderr


# ----------------------------------------------------------------------------------------------------
# A killed writer.

KILLED_WRITER = """
import os, signal, sys
import numpy as np
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.viz.replay import ReplayWriter, Trajectory
from quadcopter_env.tasks.hover import HoverTask

n = 200
state = np.zeros((n + 1, 13))
state[:, 2] = np.linspace(1.0, 1.5, n + 1)
state[:, 6] = 1.0
tr = Trajectory(state, np.zeros((n + 1, 12)), np.full((n, 4), 1500.0), np.zeros((n, 8)), np.zeros(n), 0.01,
                PRESETS["crazyflie"], HoverTask(), truncated=True)
writer = ReplayWriter(sys.argv[1], ["vehicle_0"])
writer.log(tr)
writer.recording.flush()
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_writer_leaves_no_file_that_claims_to_be_complete(tmp_path):
    path = tmp_path / "killed.rrd"
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(KILLED_WRITER), str(path)],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == -9, result.stderr
    assert not path.exists()
    partial = path.with_name("killed.rrd.partial")
    assert partial.stat().st_size > 0
    verdict = rrd_verify(partial)
    assert verdict.returncode != 0 and "footer" in (verdict.stdout + verdict.stderr).lower()


def test_a_closed_writer_renames_and_an_exception_keeps_the_partial_name(tmp_path, lqr_episode):
    with ReplayWriter(tmp_path / "ok.rrd", ["vehicle_0"]) as writer:
        writer.log(lqr_episode[0])
        assert not (tmp_path / "ok.rrd").exists()
    assert (tmp_path / "ok.rrd").is_file() and not (tmp_path / "ok.rrd.partial").exists()
    with pytest.raises(RuntimeError, match="boom"), ReplayWriter(tmp_path / "bad.rrd", ["vehicle_0"]) as writer:
        writer.log(lqr_episode[0])
        raise RuntimeError("boom")
    assert not (tmp_path / "bad.rrd").exists() and (tmp_path / "bad.rrd.partial").exists()


# ----------------------------------------------------------------------------------------------------
# Recording from environments.


def test_record_replay_wrapper_records_each_episode_back_to_back(tmp_path):
    path = tmp_path / "wrapped.rrd"
    env = RecordReplay(gym.make("Quadcopter-v0", episode_seconds=1.0), path, episode_trigger=lambda k: k != 1)
    lqr = LQRController(env.unwrapped.params)
    free_fall = fly(env, lambda obs: -np.ones((1, 4), dtype=np.float32), seed=0)  # episode 0: recorded
    fly(env, lqr, seed=1)  # episode 1: skipped by the trigger
    hover = fly(env, lqr, seed=2)  # episode 2: recorded
    env.reset(seed=3)  # episode 3: unfinished when the env closes
    env.step(np.zeros(4, dtype=np.float32))
    assert not path.exists()
    env.close()

    assert free_fall[-1][2] and free_fall[-1][4]["termination"] == "ground"
    data = read_recording(path)
    times, translation = temporal(data, "/world/vehicle_0", "Transform3D:translation")
    n0, n2 = len(free_fall) - 1, len(hover) - 1
    dt = 0.01
    t0 = np.arange(n0 + 1) * dt
    t2 = t0[-1] + dt + np.arange(n2 + 1) * dt
    t3 = t2[-1] + dt + np.arange(2) * dt
    np.testing.assert_array_equal(times, ns(np.concatenate([t0, t2, t3])))
    states = [r[1]["state"] for r in free_fall[:1]] + [r[4]["state"] for r in free_fall[1:]]
    states += [hover[0][1]["state"]] + [r[4]["state"] for r in hover[1:]]
    np.testing.assert_array_equal(np.array(translation)[: n0 + n2 + 2, 0], np.array(states)[:, 0:3].astype(np.float32))
    _, events = temporal(data, "/events/vehicle_0", "TextLog:text")
    _, levels = temporal(data, "/events/vehicle_0", "TextLog:level")
    texts = [e[0] for e in events]
    assert "episode 0: terminated (ground)" in texts[1] and levels[1] == ["WARN"]
    assert "episode 2: truncated after 100 steps" in texts[3]
    assert "episode 3: unfinished after 1 steps" in texts[5]
    assert rrd_verify(path).returncode == 0


LQR = LQRController(CRAZYFLIE)


def lqr_actions(obs: np.ndarray) -> np.ndarray:
    return LQR(obs).astype(np.float32)


def drive_vector(path: Path, mode: gym.vector.AutoresetMode, steps: int) -> None:
    """Fly 3 vehicles of a sync vector env for ``steps`` step calls, resetting by hand when autoreset is off."""
    envs = gym.make_vec(
        "Quadcopter-v0",
        num_envs=3,
        vectorization_mode="sync",
        vector_kwargs={"autoreset_mode": mode},
        episode_seconds=0.3,
        start_body_rate_rad_s=4.0,
    )
    envs = RecordReplayVector(envs, path)
    obs, _ = envs.reset(seed=7)
    for _ in range(steps):
        obs, _, terminated, truncated, _ = envs.step(lqr_actions(obs))
        done = terminated | truncated
        if mode == gym.vector.AutoresetMode.DISABLED and done.any():
            obs, _ = envs.reset(options={"reset_mask": done})
    envs.close()


@pytest.fixture(scope="module")
def next_step_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("vec") / "next.rrd"
    drive_vector(path, gym.vector.AutoresetMode.NEXT_STEP, 100)
    return path


def test_vector_recorder_writes_every_vehicle_and_episode(next_step_file):
    data = read_recording(next_step_file)
    vehicles = [f"vehicle_{i}" for i in range(3)]
    assert set(data) == expected_entities(vehicles)
    for v in vehicles:
        times, _ = temporal(data, f"/world/{v}", "Transform3D:translation")
        _, rewards = temporal(data, f"/plots/reward/{v}", "Scalars:scalars")
        event_times, events = temporal(data, f"/events/{v}", "TextLog:text")
        episodes = len(events) // 2
        assert episodes >= 3, "every vehicle should finish several 0.3 s episodes in 100 steps"
        # Each episode has one more state row than steps; the next one resets one control period later.
        assert len(times) == len(rewards) + episodes
        np.testing.assert_array_equal(np.diff(times), ns(0.01))
        starts, ends = event_times[0::2], event_times[1::2]
        np.testing.assert_array_equal(starts[1:] - ends[:-1], ns(0.01))
        assert all("start" in e[0] for e in events[0::2]) and all("after" in e[0] for e in events[1::2])
        # 100 step calls: under next-step autoreset each reset after the first takes one of them.
        assert len(rewards) == 100 - (episodes - 1)


def test_vector_recorder_first_episodes_equal_single_envs(next_step_file):
    data = read_recording(next_step_file)
    for i in range(3):
        env = gym.make("Quadcopter-v0", episode_seconds=0.3, start_body_rate_rad_s=4.0)
        returns = fly(env, lqr_actions, seed=7 + i)
        states = np.array([returns[0][1]["state"]] + [r[4]["state"] for r in returns[1:]])
        _, translation = temporal(data, f"/world/vehicle_{i}", "Transform3D:translation")
        np.testing.assert_array_equal(np.array(translation)[: len(states), 0], states[:, 0:3].astype(np.float32))


@pytest.mark.parametrize("mode", [gym.vector.AutoresetMode.SAME_STEP, gym.vector.AutoresetMode.DISABLED])
def test_vector_recorder_agrees_across_autoreset_modes(tmp_path, next_step_file, mode):
    path = tmp_path / f"{mode.value}.rrd"
    drive_vector(path, mode, 100)
    reference, data = read_recording(next_step_file), read_recording(path)
    for i in range(3):
        pairs = [(f"/world/vehicle_{i}", "Transform3D:quaternion"), (f"/plots/reward/vehicle_{i}", "Scalars:scalars")]
        for entity, comp in pairs:
            t_ref, rows_ref = temporal(reference, entity, comp)
            t, rows = temporal(data, entity, comp)
            # Same-step and manual resets spend no step call on a reset, so they get further in 100 calls.
            assert len(t) > len(t_ref)
            np.testing.assert_array_equal(t[: len(t_ref)], t_ref)
            assert rows[: len(rows_ref)] == rows_ref


# ----------------------------------------------------------------------------------------------------
# agents.replay


def test_agents_replay_writes_side_by_side_and_sequential_replays(tmp_path, capsys, monkeypatch):
    launched = []
    monkeypatch.setattr(replay_cli.subprocess, "Popen", lambda cmd: launched.append(cmd))
    monkeypatch.setattr(replay_cli, "has_display", lambda: False)
    summary = replay_cli.main(["lqr", "--output", str(tmp_path / "lqr.rrd"), "-n", "3", "--set", "episode_seconds=0.4"])
    assert [e["vehicle"] for e in summary["episodes"]] == ["vehicle_0", "vehicle_1", "vehicle_2"]
    assert all(e["outcome"] == "truncated" and e["steps"] == 40 for e in summary["episodes"])
    data = read_recording(tmp_path / "lqr.rrd")
    assert set(data) == expected_entities(["vehicle_0", "vehicle_1", "vehicle_2"])
    assert "rerun " in capsys.readouterr().err

    summary = replay_cli.main(
        ["zero", "--output", str(tmp_path / "seq.rrd"), "-n", "2", "--sequential", "--seed", "5", "--spawn"]
    )
    assert [e["outcome"] for e in summary["episodes"]] == ["terminated (ground)"] * 2
    assert "no display here" in capsys.readouterr().err and not launched
    data = read_recording(tmp_path / "seq.rrd")
    assert not any("vehicle_1" in entity for entity in data)
    times, _ = temporal(data, "/world/vehicle_0", "Transform3D:translation")
    assert len(times) == sum(e["steps"] + 1 for e in summary["episodes"])


def test_agents_replay_spawn_opens_the_viewer_on_the_file_where_a_display_exists(tmp_path, monkeypatch):
    launched = []
    monkeypatch.setattr(replay_cli.subprocess, "Popen", lambda cmd: launched.append(cmd))
    monkeypatch.setattr(replay_cli, "has_display", lambda: True)
    out = str(tmp_path / "h.rrd")
    replay_cli.main(["balanced", "--output", out, "-n", "1", "--set", "episode_seconds=0.1", "--spawn"])
    assert launched == [[sys.executable, "-m", "rerun", out]]


def test_agents_replay_rollout_is_deterministic():
    controller = LQRController(CRAZYFLIE)
    a = replay_cli.rollout(controller, SHORT, episodes=2, seed=11)
    b = replay_cli.rollout(controller, SHORT, episodes=2, seed=11)
    for x, y in zip(a, b, strict=True):
        assert x.state.tobytes() == y.state.tobytes() and x.reward.tobytes() == y.reward.tobytes()
    assert a[0].state.tobytes() != a[1].state.tobytes()


def test_agents_replay_rollout_records_what_single_envs_fly():
    lqr = LQRController(CRAZYFLIE)

    def controller(obs: np.ndarray) -> np.ndarray:  # row by row: the same actions in a batch and alone
        return np.concatenate([lqr(row[None]) for row in obs])

    trajectories = replay_cli.rollout(controller, SHORT, episodes=2, seed=11)
    for i, tr in enumerate(trajectories):
        env = gym.make("Quadcopter-v0", **SHORT)
        builder = TrajectoryBuilder(tr.dt_s, tr.params, tr.task, vehicle=tr.vehicle)
        obs, info = env.reset(seed=11 + i)
        builder.reset(obs, info)
        while not builder.done:
            obs, reward, terminated, truncated, info = env.step(np.asarray(controller(obs[None]))[0])
            builder.step(obs, reward, terminated, truncated, info)
        single = builder.build()
        for field in ("state", "observation", "motor_speeds_rad_s", "reward_terms", "reward"):
            assert getattr(tr, field).tobytes() == getattr(single, field).tobytes(), field
        assert (tr.termination, tr.truncated, tr.vehicle) == (single.termination, single.truncated, f"vehicle_{i}")


def test_chain_episodes_puts_them_one_control_period_apart(lqr_episode):
    tr = lqr_episode[0]
    chained = chain_episodes([tr, tr, tr], vehicle="solo")
    assert [c.vehicle for c in chained] == ["solo"] * 3 and [c.episode for c in chained] == [0, 1, 2]
    assert chained[1].start_time_s == pytest.approx(tr.num_steps * tr.dt_s + tr.dt_s)
    assert chained[2].start_time_s == pytest.approx(2 * (tr.num_steps + 1) * tr.dt_s)


# ----------------------------------------------------------------------------------------------------
# Clear errors.


def test_bad_inputs_raise_clear_errors(tmp_path, lqr_episode, monkeypatch):
    tr = lqr_episode[0]
    with pytest.raises(ValueError, match=r"must end in \.rrd"):
        ReplayWriter(tmp_path / "replay.mp4", ["vehicle_0"])
    with pytest.raises(ValueError, match="vehicle names"):
        ReplayWriter(tmp_path / "x.rrd", ["vehicle 0"])
    with pytest.raises(ValueError, match=r"motor_speeds_rad_s must have shape \(50, 4\)"):
        dataclasses.replace(tr, motor_speeds_rad_s=tr.motor_speeds_rad_s[:-1])
    with pytest.raises(ValueError, match="termination must be one of"):
        dataclasses.replace(tr, termination="crashed")
    with ReplayWriter(tmp_path / "y.rrd", ["vehicle_0"]) as writer, pytest.raises(ValueError, match="not declared"):
        writer.log(dataclasses.replace(tr, vehicle="vehicle_9"))
    with pytest.raises(TypeError, match="Quadcopter-v0"):
        RecordReplay(gym.make("CartPole-v1"), tmp_path / "cartpole.rrd")
    builder = TrajectoryBuilder(0.01, CRAZYFLIE, HoverTask())
    with pytest.raises(KeyError, match="info has no 'state'"):
        builder.reset(np.zeros(12), {})
    monkeypatch.setitem(sys.modules, "rerun", None)
    with pytest.raises(ImportError, match=r"pip install 'quadcopter_env\[replay\]'"):
        import_rerun()


def test_agents_replay_reads_a_run_folder_through_load_controller(tmp_path):
    """The run-folder path: an (untrained) SB3 PPO saved in the run-folder layout of agents.policies."""
    run = untrained_run(tmp_path / "run", {"episode_seconds": 0.2, "target_N": [0.0, 0.0, 1.5]})
    summary = replay_cli.main([str(run), "--output", str(tmp_path / "run.rrd"), "-n", "2"])
    assert all(e["steps"] <= 20 for e in summary["episodes"])
    data = read_recording(tmp_path / "run.rrd")
    _, target = data["/world/targets/vehicle_0"]["Points3D:positions"]
    np.testing.assert_array_equal(target[0][0], np.float32([0.0, 0.0, 1.5]))


def test_a_run_replays_into_its_folder_and_the_printed_viewer_command_works_as_printed(tmp_path, capsys):
    run = untrained_run(tmp_path / "run", {"episode_seconds": 0.2})
    summary = replay_cli.main([str(run), "-n", "1"])
    assert summary["output"] == str(run / "replay.rrd") == str(run / replay_cli.REPLAY_FILE)  # as train --replay
    hint = capsys.readouterr().err.strip().splitlines()[-1]
    assert hint.startswith("open it with: ")
    command = shlex.split(hint.removeprefix("open it with: "))
    assert command == replay_cli.viewer_command(run / "replay.rrd")
    # The printed command, with the viewer's file argument swapped for its headless check, outside the venv's PATH.
    result = subprocess.run(
        [*command[:-1], "rrd", "verify", command[-1]],
        env={"PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    with pytest.raises(SystemExit):
        replay_cli.main(["lqr", "-n", "1"])  # a baseline has no folder to write into
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.endswith("error: lqr is a baseline, with no run folder to write into: give --output FILE.rrd")


UNCLOSED_RECORDER = """
import sys

import gymnasium as gym
import numpy as np

import quadcopter_env  # noqa: F401
from quadcopter_env.viz.replay import RecordReplay

env = RecordReplay(gym.make("Quadcopter-v0", episode_seconds=0.2), sys.argv[1])
for seed in (0, 1):
    env.reset(seed=seed)
    while not any(env.step(np.zeros(4, dtype=np.float32))[2:4]):
        pass
# no env.close(): the interpreter exits with the wrapper alive
"""


def test_record_replay_without_close_leaves_a_finished_file_at_exit(tmp_path):
    path = tmp_path / "unclosed.rrd"
    root = Path(__file__).resolve().parent.parent
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(UNCLOSED_RECORDER), str(path)],
        cwd=root,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert path.is_file() and not path.with_name("unclosed.rrd.partial").exists()
    assert rrd_verify(path).returncode == 0
    _, events = temporal(read_recording(path), "/events/vehicle_0", "TextLog:text")
    ends = [e[0] for e in events if "episode" in e[0] and ("terminated" in e[0] or "truncated" in e[0])]
    assert len(ends) == 2, [e[0] for e in events]
