"""Fly a controller through episodes of ``Quadcopter-v0`` in lockstep: the one rollout of ``agents.evaluate`` and
``agents.replay``.

:class:`Flight` makes one :class:`~quadcopter_env.envs.vector_env.QuadcopterVectorEnv` (next-step autoreset, so the
observation of an episode's last step is the one returned, not a reset's), resets episode ``i`` with
``seed + i`` and steps every episode still flying by one control period per iteration. The controller gets one
batch of observations per control step: those of the episodes still flying, ``(n_flying, obs_size)`` float32,
and returns actions ``(n_flying, 4)``. A controller with state (``stateful = True``, such as
:class:`~quadcopter_env.control.lqr.LagLQRController`) is ``reset(episodes)`` first and then gets every episode's
row at every step, so that its rows stay the episodes'; the actions of the ended ones are dropped.

What is recorded is the caller's: :func:`agents.evaluate.rollout` keeps arrays for the hover criterion,
:func:`agents.replay.rollout` builds trajectories for Rerun.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.policies import Controller
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv

if TYPE_CHECKING:
    from quadcopter_env.engine.simulator import VectorStepOut


@dataclasses.dataclass(frozen=True)
class FlightStep:
    """One control step of a :class:`Flight`."""

    t: int  #: the control step, from 0
    rows: np.ndarray  #: (k,) int, ascending: the episodes that flew this step (the others' rows are no episode's)
    out: VectorStepOut  #: every sub-env's results of the step (new arrays: they may be kept)
    #: (N, S) every sub-env's task state after the step (the task's ``STATE`` layout: ``reference_N`` first), a copy
    task_states: np.ndarray


class Flight:
    """``episodes`` episodes of ``Quadcopter-v0`` (env keywords ``env_kwargs``) flown at once by ``controller``.

    Made, the env is built and reset (:attr:`start_obs`, :attr:`start_info`, :attr:`start_task_states`: every
    sub-env's task state after the reset, the episode's draws included); iterating steps it until every
    episode has ended or the step budget is spent, yielding a :class:`FlightStep` per control step, and then
    closes the env.
    """

    def __init__(
        self, controller: Controller, env_kwargs: Mapping[str, Any] | None = None, episodes: int = 100, seed: int = 0
    ) -> None:
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
        self.controller = controller
        self.episodes = episodes
        self.env = QuadcopterVectorEnv(episodes, autoreset_mode="NextStep", **dict(env_kwargs or {}))
        self.settings = self.env.settings
        self.max_steps = self.env.max_episode_steps
        self.start_obs, self.start_info = self.env.reset(seed=seed)
        self.start_task_states = self.env.task_states

    def __iter__(self) -> Iterator[FlightStep]:
        controller, n = self.controller, self.episodes
        idle_action = self.settings.hover_action
        flying = np.ones(n, dtype=bool)
        actions = np.empty((n, 4), dtype=np.float32)
        stateful = bool(getattr(controller, "stateful", False))
        if stateful:
            controller.reset(n)  # type: ignore[attr-defined]
        obs = self.start_obs
        try:
            for t in range(self.max_steps):
                if not flying.any():
                    break
                actions[:] = idle_action  # ended episodes: any finite action (the env resets them)
                if stateful:  # keeps one state per episode: it sees every row, the ended ones' actions are dropped
                    actions[flying] = np.asarray(controller(obs), dtype=np.float32).reshape(-1, 4)[flying]
                else:
                    actions[flying] = np.asarray(controller(obs[flying]), dtype=np.float32).reshape(-1, 4)
                out, _, _ = self.env.step_arrays(actions)
                yield FlightStep(t, np.flatnonzero(flying), out, self.env.task_states)
                flying &= ~(out.terminated | out.truncated)
                obs = out.obs
        finally:
            self.env.close()
