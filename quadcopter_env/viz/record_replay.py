"""Wrappers that record the episodes of ``Quadcopter-v0`` envs into Rerun replays (:mod:`quadcopter_env.viz.replay`).

:class:`RecordReplay` wraps one env, :class:`RecordReplayVector` a ``gymnasium.vector.VectorEnv`` (every
vehicle in one scene); each builds a :class:`~quadcopter_env.viz.trajectory.Trajectory` per episode and hands it
to a :class:`~quadcopter_env.viz.replay.ReplayWriter`. Both are importable from :mod:`quadcopter_env.viz.replay`. They
record any task (``task="track"`` too): each episode keeps the vehicle's task state after its reset (the
episode's draws, from which the replay draws a moving reference; ``task_state`` of the single env,
``task_states`` of the native vector env, each sub-env's ``task_state`` otherwise).
"""

from __future__ import annotations

import atexit
import dataclasses
import weakref
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from quadcopter_env.physics.params import FIELDS, QuadParams
from quadcopter_env.viz.rerun_writer import DEFAULT_TRAIL_SECONDS, ReplayWriter
from quadcopter_env.viz.trajectory import TrajectoryBuilder


def _vehicle_params(params: QuadParams, i: int) -> QuadParams:
    """The scalar parameters of vehicle ``i`` of possibly per-vehicle ``params``."""
    if params.num_vehicles is None:
        return params
    return dataclasses.replace(params, **{name: float(np.asarray(getattr(params, name))[i]) for name in FIELDS})


class RecordReplay(gym.Wrapper):
    """Record episodes of a ``Quadcopter-v0`` env into one ``.rrd`` file, finished when the env closes.

    Recorded episodes follow one another on the timeline, one control period apart. Each finished episode is
    flushed to the file; if the env is never closed, the file is finished at interpreter exit, so a recording
    of whole episodes is a valid ``.rrd`` under its own name, not a ``.partial``, also without ``close()``.

    Args:
        env: a ``Quadcopter-v0`` env (any wrappers around it).
        path: the ``.rrd`` file to write.
        episode_trigger: ``episode_index -> bool``, which episodes to record; default every one.
        vehicle: the vehicle's entity name.
        trail_seconds: trail shown behind the vehicle in the default blueprint (s).
    """

    def __init__(
        self,
        env: gym.Env,
        path: str | Path,
        *,
        episode_trigger: Callable[[int], bool] | None = None,
        vehicle: str = "vehicle_0",
        trail_seconds: float = DEFAULT_TRAIL_SECONDS,
    ) -> None:
        super().__init__(env)
        settings = _settings_of(env.unwrapped)
        self._dt_s, self._params, self._task = settings.dt, _vehicle_params(settings.params, 0), settings.task
        self._mode_name = _observation_mode(settings)
        self._trigger = episode_trigger or (lambda _: True)
        self._vehicle = vehicle
        self._writer = ReplayWriter(path, [vehicle], trail_seconds=trail_seconds, task=self._task)
        _finish_at_exit(self._writer, self)
        self._builder: TrajectoryBuilder | None = None
        self._episode_index = -1
        self._clock_s = 0.0

    @property
    def path(self) -> Path:
        """The ``.rrd`` file this wrapper writes (complete once the env is closed)."""
        return self._writer.path

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        self._flush_episode()
        self._episode_index += 1
        if self._trigger(self._episode_index):
            self._builder = TrajectoryBuilder(
                self._dt_s,
                self._params,
                self._task,
                self._vehicle,
                self._episode_index,
                self._clock_s,
                observation_mode=self._mode_name,
            )
            self._builder.reset(obs, info, task_state=_task_state(self.env.unwrapped))
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(action)
        if self._builder is not None:
            self._builder.step(obs, reward, terminated, truncated, info)
            if terminated or truncated:
                self._flush_episode()
        return obs, reward, terminated, truncated, info

    def _flush_episode(self) -> None:
        if self._builder is None:
            return
        trajectory = self._builder.build()
        self._builder = None
        self._writer.log(trajectory)
        self._writer.recording.flush()
        self._clock_s = trajectory.end_time_s + self._dt_s

    def close(self) -> None:
        """Log an unfinished episode, finish the file, close the env."""
        if not self._writer.closed:
            self._flush_episode()
            self._writer.close()
        super().close()


class RecordReplayVector(gym.vector.VectorWrapper):
    """Record every episode of every vehicle of a vector ``Quadcopter-v0`` env into one ``.rrd`` scene.

    Works with any ``gymnasium.vector.VectorEnv`` over ``Quadcopter-v0`` (``gym.make_vec(...,
    vectorization_mode="sync")`` or the native vector env) in each autoreset mode: next-step (the step after
    an episode ends is its reset), same-step (``final_obs``/``final_info`` hold the last step) and disabled
    (``reset(options={"reset_mask": ...})``). Vehicle ``i`` is ``vehicle_{i}``; its episodes follow one
    another on its timeline, one control period apart, so all vehicles start at time 0.
    """

    def __init__(self, env: gym.vector.VectorEnv, path: str | Path, *, trail_seconds: float = DEFAULT_TRAIL_SECONDS):
        super().__init__(env)
        n = env.num_envs
        self._meta = [(s.dt, s.params, s.task, _observation_mode(s)) for s in _vector_settings(env.unwrapped, n)]
        self._vehicles = [f"vehicle_{i}" for i in range(n)]
        self._writer = ReplayWriter(path, self._vehicles, trail_seconds=trail_seconds, task=self._meta[0][2])
        _finish_at_exit(self._writer, self)
        mode = env.metadata.get("autoreset_mode", gym.vector.AutoresetMode.NEXT_STEP)
        self._mode = mode if isinstance(mode, gym.vector.AutoresetMode) else gym.vector.AutoresetMode(mode)
        self._builders: list[TrajectoryBuilder | None] = [None] * n
        self._episodes = [0] * n
        self._clock_s = [0.0] * n
        self._resetting = np.zeros(n, dtype=bool)

    @property
    def path(self) -> Path:
        """The ``.rrd`` file this wrapper writes (complete once the env is closed)."""
        return self._writer.path

    def reset(self, *, seed: Any = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, infos = self.env.reset(seed=seed, options=options)
        mask = (options or {}).get("reset_mask")
        reset_ids = range(self.num_envs) if mask is None else np.flatnonzero(mask)
        task_states = _TaskStates(self.env.unwrapped)
        for i in reset_ids:
            self._flush(i)
            self._start(i, obs[i], _env_info(infos, i), task_states[i])
        self._resetting[:] = False
        return obs, infos

    def step(self, actions: Any) -> tuple[Any, Any, Any, Any, dict[str, Any]]:
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        same_step = self._mode == gym.vector.AutoresetMode.SAME_STEP
        task_states = _TaskStates(self.env.unwrapped)  # read once, if a vehicle starts an episode in this step
        for i in range(self.num_envs):
            if self._resetting[i]:  # next-step autoreset: this step was vehicle i's reset
                self._start(i, obs[i], _env_info(infos, i), task_states[i])
                continue
            builder = self._builders[i]
            if builder is None:
                continue
            done = bool(terminations[i] or truncations[i])
            if done and same_step:
                last_obs, last_info = infos["final_obs"][i], _env_info(infos["final_info"], i)
            else:
                last_obs, last_info = obs[i], _env_info(infos, i)
            builder.step(last_obs, float(rewards[i]), bool(terminations[i]), bool(truncations[i]), last_info)
            if done:
                self._flush(i)
                if same_step:
                    self._start(i, obs[i], _env_info(infos, i), task_states[i])
        if self._mode == gym.vector.AutoresetMode.NEXT_STEP:
            self._resetting = np.logical_or(terminations, truncations)
        return obs, rewards, terminations, truncations, infos

    def _start(self, i: int, obs: np.ndarray, info: Mapping[str, Any], task_state: np.ndarray) -> None:
        dt_s, params, task, mode = self._meta[i]
        builder = TrajectoryBuilder(
            dt_s, params, task, self._vehicles[i], self._episodes[i], self._clock_s[i], observation_mode=mode
        )
        builder.reset(obs, info, task_state=task_state)
        self._builders[i] = builder

    def _flush(self, i: int) -> None:
        builder = self._builders[i]
        if builder is None:
            return
        trajectory = builder.build()
        self._builders[i] = None
        self._writer.log(trajectory)
        self._episodes[i] += 1
        self._clock_s[i] = trajectory.end_time_s + trajectory.dt_s

    def close(self, **kwargs: Any) -> None:
        """Log unfinished episodes, finish the file, close the env."""
        if not self._writer.closed:
            for i in range(self.num_envs):
                self._flush(i)
            self._writer.close()
        super().close(**kwargs)


def _finish_at_exit(writer: ReplayWriter, owner: Any) -> None:
    """Finish ``writer``'s file when ``owner`` (its wrapper) is collected, or at interpreter exit, if nothing
    closed it before.

    The exit hook is registered after ``import rerun`` registered its own, so it runs first (``atexit`` is
    last in, first out), while the recording stream can still write the file's end.
    """
    weakref.finalize(owner, writer.close)
    ref = weakref.ref(writer)

    def finish() -> None:
        live = ref()
        if live is not None and not live.closed:
            live.close()

    atexit.register(finish)


def _settings_of(env: Any) -> Any:
    settings = getattr(env, "settings", None)
    if settings is None or not hasattr(settings, "task"):
        raise TypeError(f"replays record Quadcopter-v0 envs (with .settings); got {type(env).__name__}")
    return settings


def _observation_mode(settings: Any) -> str:
    """The env's observation mode (``"euler"`` for settings without realism options)."""
    realism = getattr(settings, "realism", None)
    return str(getattr(realism, "observation", "euler"))


def _vector_settings(env: Any, n: int) -> list[Any]:
    """Per-vehicle ``(dt, params, task)`` holders of a native vector env or of one built from single envs."""
    if hasattr(env, "settings"):
        s = _settings_of(env)
        return [dataclasses.replace(s, params=_vehicle_params(s.params, i)) for i in range(n)]
    if hasattr(env, "get_attr"):
        settings = env.get_attr("settings")
        return [dataclasses.replace(s, params=_vehicle_params(s.params, 0)) for s in settings]
    raise TypeError(f"cannot read the Quadcopter-v0 settings of the vector env {type(env).__name__}")


def _task_state(env: Any) -> np.ndarray:
    """The task state of a single ``Quadcopter-v0`` env (its reference now, then the episode's draws)."""
    task_state = getattr(env, "task_state", None)
    if task_state is None:
        raise TypeError(f"replays record Quadcopter-v0 envs (with .task_state); got {type(env).__name__}")
    return np.asarray(task_state, dtype=np.float64)


class _TaskStates:
    """The task states of a vector env's vehicles after a reset or step, read on first use: the native vector
    env's ``task_states``, else each sub-env's ``task_state`` (``get_attr``)."""

    def __init__(self, env: Any) -> None:
        self._env = env
        self._rows: np.ndarray | None = None

    def __getitem__(self, i: int) -> np.ndarray:
        if self._rows is None:
            if hasattr(self._env, "task_states"):
                self._rows = np.asarray(self._env.task_states, dtype=np.float64)
            elif hasattr(self._env, "get_attr"):
                self._rows = np.stack([np.asarray(s, dtype=np.float64) for s in self._env.get_attr("task_state")])
            else:
                raise TypeError(f"cannot read the task states of the vector env {type(self._env).__name__}")
        return self._rows[i]


def _env_info(infos: Mapping[str, Any], i: int) -> dict[str, Any]:
    """Vehicle ``i``'s entries of a vector env's info dict (arrays with ``_key`` masks)."""
    out = {}
    for key, value in infos.items():
        if key.startswith("_") or isinstance(value, Mapping):
            continue
        mask = infos.get(f"_{key}")
        if mask is None or mask[i]:
            out[key] = value[i]
    return out
