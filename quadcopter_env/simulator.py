"""The fused step of N vehicles: action map, RK4 substeps, observation, reward, termination, autoreset.

One compiled function of one vehicle (:func:`step_vehicle_s`) composes :mod:`quadcopter_env.dynamics` and
:mod:`quadcopter_env.tasks`. The single env loops it over a batch of one (:func:`step_kernel`); the vector env
loops it over N vehicles and adds step counters and autoreset (:func:`vector_step_kernel`, serial, or
:func:`vector_step_kernel_parallel`, one thread per core). Every env therefore steps the same code, and the
two vector kernels differ only in ``range`` against ``prange``: vehicles are independent, so their results
are bit for bit the same.

Autoreset draws each new start state inside the kernel from the sub-env's own ``np.random.Generator``,
through the bit generator's C interface (``bit_generator.ctypes``: ``next_double`` and ``state_address``,
NumPy's documented route for Numba). ``-1 + 2 * next_double()`` is exactly what ``rng.uniform(-1, 1)``
computes, so the draws equal those of N single envs, and each generator's state advances as theirs would.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numba import njit, prange

from quadcopter_env.dynamics import rk4_s, wrench_s
from quadcopter_env.params import P_WMAX, P_WMIN
from quadcopter_env.tasks import motor_speed_s, observe_s, reward_s, start_state_s, termination_code_s, tilt_s


@njit(cache=True)
def first_bad_action(action: np.ndarray) -> int:
    """Index of the first vehicle whose action has a NaN or infinity, or -1."""
    for i in range(action.shape[0]):
        for j in range(action.shape[1]):
            if not np.isfinite(action[i, j]):
                return i
    return -1


@njit(cache=True, inline="always")
def step_vehicle_s(
    i: int,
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
    """Advance vehicle ``i`` by one control period in place; the arguments are those of :func:`step_kernel`."""
    p, a, x_i, target_i, omega_i = params[i], action[i], x[i], target[i], omega[i]
    for j in range(4):
        a[j] = min(1.0, max(-1.0, a[j]))
        omega_i[j] = motor_speed_s(a[j], p[P_WMIN], p[P_WMAX])
    rk4_s(x_i, wrench_s(omega_i, p), h, substeps)
    yaw = observe_s(x_i, target_i, obs[i])
    tilt = tilt_s(x_i)
    code = termination_code_s(x_i, target_i, limits, tilt)
    termination[i] = code
    reward[i] = reward_s(x_i, a, hover_action[i], target_i, code != 0, weights, terms[i], yaw, tilt)


def _kernel(**options: Any) -> Any:
    """``njit`` for the step kernels, without Numba's reference counting (``_nrt=False``).

    Each array view and argument binding in the per-vehicle code otherwise costs an atomic increment and
    decrement that Numba does not prune here: about 30% of a vector step. Numba compiles its own string and
    sort kernels this way. Such a kernel cannot allocate, and these do not: every array is an argument, so
    each outlives the call.
    """
    return njit(cache=True, _nrt=False, **options)


@_kernel()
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
        action: ``(N, 4)`` finite actions, clipped to [-1, 1] in place, then mapped to motor speeds.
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
    for i in range(x.shape[0]):
        step_vehicle_s(
            i, x, action, params, hover_action, target, h, substeps, weights, limits, obs, terms, reward, termination,
            omega,
        )  # fmt: skip


@njit(cache=True)
def observe_kernel(x: np.ndarray, target: np.ndarray, obs: np.ndarray) -> None:
    """Observations ``(N, 12)`` of states ``(N, 13)``; the same function the step uses."""
    for i in range(x.shape[0]):
        observe_s(x[i], target[i], obs[i])


# ----------------------------------------------------------------------------------------------------
# The vector env: N vehicles with step counters and autoreset.


class VectorModel(NamedTuple):
    """The read-only arrays of N vehicles that the vector kernels take (built once per env)."""

    params: np.ndarray  #: (N, 7) packed QuadParams rows
    hover_action: np.ndarray  #: (N,) action of the hover speed
    omega_hover: np.ndarray  #: (N,) hover speed (rad/s), the motor speed reported after a reset
    target: np.ndarray  #: (N, 3) target positions (m, N)
    weights: np.ndarray  #: reward weights, REWARD_TERMS order
    limits: np.ndarray  #: HoverTask.limits()
    start_ranges: np.ndarray  #: (4, 3) HoverTask.start_ranges()


class VectorState(NamedTuple):
    """The mutable simulation state of N vehicles, updated in place by the vector kernels."""

    x: np.ndarray  #: (N, 13) float64 states
    steps: np.ndarray  #: (N,) int64 control steps since the episode began
    uniform: np.ndarray  #: (N, 12) float64 work rows for the start-state draws


class VectorStepOut(NamedTuple):
    """What one vector step writes for every vehicle, in new arrays each step (callers may keep them)."""

    obs: np.ndarray  #: (N, 12) float32 observations (after an autoreset: of the new episode)
    reward: np.ndarray  #: (N,) float64 rewards
    terminated: np.ndarray  #: (N,) bool, the physics failed on this step
    truncated: np.ndarray  #: (N,) bool, the step budget ran out on this step
    terms: np.ndarray  #: (N, K) float64 weighted reward terms (zeros after a reset)
    termination: np.ndarray  #: (N,) int8 termination codes (0 after a reset)
    state: np.ndarray  #: (N, 13) float64 states (after an autoreset: the new start state)
    omega: np.ndarray  #: (N, 4) float64 motor speeds applied (rad/s; the hover speed after a reset)


class VectorFinal(NamedTuple):
    """How episodes ended, before their same-step autoreset: one row per vehicle (kernel buffers, reused) or
    one row per ended episode (what the vector env returns)."""

    obs: np.ndarray  #: (., 12) float32 last observation
    terms: np.ndarray  #: (., K) weighted reward terms of the last step
    termination: np.ndarray  #: (.,) int8 termination code
    state: np.ndarray  #: (., 13) last state
    omega: np.ndarray  #: (., 4) motor speeds of the last step (rad/s)


@njit(cache=True, inline="always")
def _copy_row(src: np.ndarray, dst: np.ndarray, i: int) -> None:
    # An explicit loop: a slice assignment may allocate a temporary to guard against overlap.
    for j in range(src.shape[1]):
        dst[i, j] = src[i, j]


@njit(cache=True, inline="always")
def draw_start_s(
    i: int,
    x: np.ndarray,
    steps: np.ndarray,
    uniform: np.ndarray,
    target: np.ndarray,
    start_ranges: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
) -> None:
    """Draw the start state of vehicle ``i`` from its own generator into ``x[i]``; zero its step counter."""
    u = uniform[i]
    for j in range(12):
        u[j] = -1.0 + 2.0 * next_double(rng_states[i])  # rng.uniform(-1.0, 1.0), bit for bit
    start_state_s(u, target[i], start_ranges, x[i])
    steps[i] = 0


@njit(cache=True)
def draw_start_kernel(
    params: np.ndarray,
    hover_action: np.ndarray,
    omega_hover: np.ndarray,
    target: np.ndarray,
    weights: np.ndarray,
    limits: np.ndarray,
    start_ranges: np.ndarray,
    x: np.ndarray,
    steps: np.ndarray,
    uniform: np.ndarray,
    rows: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
) -> None:
    """Draw start states of the vehicles ``rows`` (int indices) from their generators; zero their counters.

    Called as ``draw_start_kernel(*model, *state, rows, next_double, rng_states)``.
    """
    for r in range(rows.shape[0]):
        draw_start_s(rows[r], x, steps, uniform, target, start_ranges, next_double, rng_states)


def _make_vector_step_kernel(parallel: bool) -> Any:
    """Compile the vector step over ``range`` (serial) or ``prange`` (parallel); one body for both.

    The arguments are flat, since named tuples cost about 1 us each to unbox per call; the body sits in the
    loop itself, since behind an inlined per-vehicle function taking named tuples it measured 40% slower.
    """
    loop = prange if parallel else range

    @_kernel(parallel=parallel)
    def vector_step(
        params: np.ndarray,
        hover_action: np.ndarray,
        omega_hover: np.ndarray,
        target: np.ndarray,
        weights: np.ndarray,
        limits: np.ndarray,
        start_ranges: np.ndarray,
        x: np.ndarray,
        steps: np.ndarray,
        uniform: np.ndarray,
        action: np.ndarray,
        h: float,
        substeps: int,
        max_steps: int,
        same_step: bool,
        reset_first: np.ndarray,
        next_double: Any,
        rng_states: np.ndarray,
        obs: np.ndarray,
        reward: np.ndarray,
        terminated: np.ndarray,
        truncated: np.ndarray,
        terms: np.ndarray,
        termination: np.ndarray,
        state_out: np.ndarray,
        omega: np.ndarray,
        final_obs: np.ndarray,
        final_terms: np.ndarray,
        final_termination: np.ndarray,
        final_state: np.ndarray,
        final_omega: np.ndarray,
    ) -> None:
        for i in loop(action.shape[0]):
            reset = reset_first[i]
            if not reset:
                step_vehicle_s(
                    i, x, action, params, hover_action, target, h, substeps, weights, limits, obs, terms, reward,
                    termination, omega,
                )  # fmt: skip
                steps[i] += 1
                terminated[i] = termination[i] != 0
                truncated[i] = steps[i] >= max_steps
                if same_step and (terminated[i] or truncated[i]):
                    _copy_row(obs, final_obs, i)
                    _copy_row(terms, final_terms, i)
                    _copy_row(x, final_state, i)
                    _copy_row(omega, final_omega, i)
                    final_termination[i] = termination[i]
                    reset = True
            else:
                # Next-step autoreset: the episode ended on the previous step, so this step only resets.
                reward[i] = 0.0
                terminated[i] = False
                truncated[i] = False
            if reset:
                # What the single env's reset reports: the new start, zero terms, hover speeds.
                draw_start_s(i, x, steps, uniform, target, start_ranges, next_double, rng_states)
                observe_s(x[i], target[i], obs[i])
                for j in range(terms.shape[1]):
                    terms[i, j] = 0.0
                for j in range(4):
                    omega[i, j] = omega_hover[i]
                termination[i] = 0
            _copy_row(x, state_out, i)

    return vector_step


#: Step N vehicles by one control period, counting steps and autoresetting ended episodes, in place.
#:
#: Called as ``vector_step_kernel(*model, *state, action, h, substeps, max_steps, same_step, reset_first,
#: next_double, rng_states, *out, *final)`` with a :class:`VectorModel`, a :class:`VectorState` (updated in
#: place), a :class:`VectorStepOut` and a :class:`VectorFinal` of ``(N, ...)`` buffers:
#:
#: - ``action``: ``(N, 4)`` finite actions, clipped to [-1, 1] in place;
#: - ``h``, ``substeps``: RK4 step (s) and steps per control period;
#: - ``max_steps``: the step budget; an episode is truncated on its ``max_steps``-th step;
#: - ``same_step``: reset an ended episode within the step that ended it (its ``final`` rows keep the end);
#: - ``reset_first``: ``(N,)`` bool, vehicles to reset instead of step (next-step autoreset);
#: - ``next_double``, ``rng_states``: the C interface of the sub-envs' generators (one state address each).
#:
#: Every row of ``out`` is written; of ``final``, only the rows of episodes that ended.
vector_step_kernel = _make_vector_step_kernel(parallel=False)
#: :data:`vector_step_kernel` with the vehicles spread over Numba's threads; the same results bit for bit.
vector_step_kernel_parallel = _make_vector_step_kernel(parallel=True)
