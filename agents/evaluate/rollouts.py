"""Fly a controller through a suite's episodes at once and judge them on a criterion: the rollout of
``agents.evaluate``, of the training's periodic evaluation and of the sweeps."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.policies import (
    Controller,
)
from agents.rollout import Flight
from quadcopter_env.physics.dynamics import P_N, Q_NC
from quadcopter_env.physics.rotations import euler_from_quat, tilt_angle
from quadcopter_env.registration import DEFAULT_TASK, task_criterion
from quadcopter_env.tasks.criteria import (
    EVAL_SEED,
    Criterion,
    Evaluation,
    Rollout,
)


def rollout(
    controller: Controller, env_kwargs: Mapping[str, Any] | None = None, episodes: int = 100, seed: int = EVAL_SEED
) -> Rollout:
    """Fly ``episodes`` full episodes of ``Quadcopter-v0`` at once (episode ``i`` seeded ``seed + i``).

    The controller gets the observations of the episodes still flying, ``(n_flying, obs_size)`` float32, and
    returns actions ``(n_flying, 4)``; a controller with state gets every episode's row (:mod:`agents.rollout`).
    The attitude is read from the true state, whatever the observation mode; the distance is to the task
    state's ``reference_N`` block after the step (the task's ``STATE`` layout).
    """
    flight = Flight(controller, env_kwargs, episodes, seed)
    settings, steps = flight.settings, flight.max_steps
    p = settings.params
    reference = settings.task_component.STATE["reference_N"]

    error = np.zeros((steps, episodes))
    tilt = np.zeros((steps, episodes))
    euler = np.zeros((steps, episodes, 3))
    omega = np.zeros((steps, episodes, 4))
    reward = np.zeros((steps, episodes))
    steps_flown = np.full(episodes, steps)
    code = np.zeros(episodes, dtype=np.int64)
    for step in flight:
        t, rows, out = step.t, step.rows, step.out
        state = out.state[rows]
        error[t, rows] = np.linalg.norm(state[:, P_N] - step.task_states[rows][:, reference], axis=1)
        tilt[t, rows] = tilt_angle(state[:, Q_NC])
        euler[t, rows] = euler_from_quat(state[:, Q_NC])
        omega[t, rows] = out.omega[rows]
        reward[t, rows] = out.reward[rows]
        ended = rows[out.terminated[rows]]
        steps_flown[ended] = t + 1
        code[ended] = out.termination[ended]
    return Rollout(
        dt=settings.dt,
        omega_hover=float(p.omega_hover),
        error_m=error,
        tilt_rad=tilt,
        euler_rad=euler,
        omega_rad_s=omega,
        reward=reward,
        steps_flown=steps_flown,
        terminated=code != 0,
        termination=np.asarray(settings.task_component.TERMINATION_REASONS)[code],
        layout=str(p.layout),
    )


def judge(run: Rollout, name: str = "", seed: int = EVAL_SEED, criterion: Criterion | None = None) -> Evaluation:
    """Apply ``criterion`` (default: the default task's) to every episode of ``run``."""
    return (criterion or task_criterion(DEFAULT_TASK)).judge(run, name, seed)


def evaluate_controller(
    controller: Controller,
    env_kwargs: Mapping[str, Any] | None = None,
    *,
    name: str = "",
    episodes: int = 100,
    seed: int = EVAL_SEED,
    criterion: Criterion | None = None,
) -> Evaluation:
    """Roll out ``episodes`` episodes under ``controller`` and judge them on ``criterion`` (default: the default
    task's)."""
    return judge(rollout(controller, env_kwargs, episodes, seed), name=name, seed=seed, criterion=criterion)
