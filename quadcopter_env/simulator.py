"""The fused step of N vehicles: action map, RK4 substeps, observation, reward, termination.

One compiled loop over vehicles composes :mod:`quadcopter_env.dynamics` and :mod:`quadcopter_env.tasks`;
the single env runs it with N = 1 and the vector env with N vehicles, so both step the same code.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from quadcopter_env.dynamics import STATE_SIZE, rk4_s, wrench_s
from quadcopter_env.params import P_WMAX, P_WMIN
from quadcopter_env.tasks import motor_speed_s, observe_s, reward_s, termination_code_s


@njit(cache=True)
def first_bad_action(action: np.ndarray) -> int:
    """Index of the first vehicle whose action has a NaN or infinity, or -1."""
    for i in range(action.shape[0]):
        for j in range(action.shape[1]):
            if not np.isfinite(action[i, j]):
                return i
    return -1


@njit(cache=True)
def step_kernel(
    x: np.ndarray,
    action: np.ndarray,
    params: np.ndarray,
    hover_action: np.ndarray,
    target: np.ndarray,
    h: float,
    substeps: int,
    weights: np.ndarray,
    limits: np.ndarray,
    obs: np.ndarray,
    terms: np.ndarray,
    reward: np.ndarray,
    termination: np.ndarray,
    omega: np.ndarray,
) -> None:
    """Advance every vehicle by one control period, in place.

    Args:
        x: ``(N, 13)`` states, updated in place.
        action: ``(N, 4)`` finite actions; clipped to [-1, 1], then mapped to motor speeds.
        params: ``(N, 7)`` packed :class:`~quadcopter_env.params.QuadParams` rows.
        hover_action: ``(N,)`` action that commands the hover speed (for the effort term).
        target: ``(N, 3)`` target positions (m, frame N).
        h: RK4 step (s); ``substeps * h`` is the control period.
        weights: reward weights, :data:`~quadcopter_env.tasks.REWARD_TERMS` order.
        limits: :meth:`~quadcopter_env.tasks.HoverTask.limits`.
        obs, terms, reward, termination, omega: outputs, ``(N, 12)``, ``(N, K)``, ``(N,)``, the
            termination code ``(N,)`` (0 while flying, :data:`~quadcopter_env.tasks.TERMINATION_REASONS`)
            and the applied motor speeds ``(N, 4)`` (rad/s).
    """
    scratch = np.empty((5, STATE_SIZE))
    a = np.empty(4)
    for i in range(x.shape[0]):
        p = params[i]
        for j in range(4):
            a[j] = min(1.0, max(-1.0, action[i, j]))
            omega[i, j] = motor_speed_s(a[j], p[P_WMIN], p[P_WMAX])
        rk4_s(x[i], wrench_s(omega[i], p), h, substeps, scratch)
        observe_s(x[i], target[i], obs[i])
        code = termination_code_s(x[i], target[i], limits)
        termination[i] = code
        done = code != 0
        reward[i] = reward_s(x[i], a, hover_action[i], target[i], done, weights, terms[i])


@njit(cache=True)
def observe_kernel(x: np.ndarray, target: np.ndarray, obs: np.ndarray) -> None:
    """Observations ``(N, 12)`` of states ``(N, 13)``; the same function the step uses."""
    for i in range(x.shape[0]):
        observe_s(x[i], target[i], obs[i])
