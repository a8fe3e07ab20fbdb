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
from quadcopter_env.tasks import motor_speed_s, observe_s, reward_s, start_state_s, termination_code_s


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
    p = params[i]
    a = action[i]
    for j in range(4):
        a[j] = min(1.0, max(-1.0, a[j]))
        omega[i, j] = motor_speed_s(a[j], p[P_WMIN], p[P_WMAX])
    rk4_s(x[i], wrench_s(omega[i], p), h, substeps)
    observe_s(x[i], target[i], obs[i])
    code = termination_code_s(x[i], target[i], limits)
    termination[i] = code
    reward[i] = reward_s(x[i], a, hover_action[i], target[i], code != 0, weights, terms[i])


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
    """Everything one vector step returns, in freshly allocated arrays (callers may keep them)."""

    obs: np.ndarray  #: (N, 12) float32 observations (after an autoreset: of the new episode)
    reward: np.ndarray  #: (N,) float64 rewards
    terminated: np.ndarray  #: (N,) bool, the physics failed on this step
    truncated: np.ndarray  #: (N,) bool, the step budget ran out on this step
    terms: np.ndarray  #: (N, K) float64 weighted reward terms (zeros after a reset)
    termination: np.ndarray  #: (N,) int8 termination codes (0 after a reset)
    state: np.ndarray  #: (N, 13) float64 states (after an autoreset: the new start state)
    omega: np.ndarray  #: (N, 4) float64 motor speeds applied (rad/s; the hover speed after a reset)
    final_obs: np.ndarray  #: (N, 12) float32 observation an episode ended with; rows of ended envs only
    final_terms: np.ndarray  #: (N, K) like terms, at the end of the episode; rows of ended envs only
    final_termination: np.ndarray  #: (N,) int8, rows of ended envs only
    final_state: np.ndarray  #: (N, 13), rows of ended envs only
    final_omega: np.ndarray  #: (N, 4), rows of ended envs only


@njit(cache=True, inline="always")
def _copy_row(src: np.ndarray, dst: np.ndarray, i: int) -> None:
    # An explicit loop: a slice assignment may allocate a temporary to guard against overlap.
    for j in range(src.shape[1]):
        dst[i, j] = src[i, j]


@njit(cache=True, inline="always")
def draw_start_s(i: int, model: VectorModel, state: VectorState, next_double: Any, rng_states: np.ndarray) -> None:
    """Draw the start state of vehicle ``i`` from its own generator and zero its step counter."""
    u = state.uniform[i]
    for j in range(12):
        u[j] = -1.0 + 2.0 * next_double(rng_states[i])  # rng.uniform(-1.0, 1.0), bit for bit
    start_state_s(u, model.target[i], model.start_ranges, state.x[i])
    state.steps[i] = 0


@njit(cache=True, inline="always")
def reset_vehicle_s(
    i: int,
    model: VectorModel,
    state: VectorState,
    next_double: Any,
    rng_states: np.ndarray,
    out: VectorStepOut,
) -> None:
    """Start a new episode of vehicle ``i`` and write what a reset reports into its rows of ``out``."""
    draw_start_s(i, model, state, next_double, rng_states)
    observe_s(state.x[i], model.target[i], out.obs[i])
    for j in range(out.terms.shape[1]):
        out.terms[i, j] = 0.0
    for j in range(4):
        out.omega[i, j] = model.omega_hover[i]
    out.termination[i] = 0


def _make_vector_step_kernel(parallel: bool) -> Any:
    """Compile the vector step over ``range`` (serial) or ``prange`` (parallel); one body for both.

    The body sits in the loop itself: behind an inlined per-vehicle function taking the named tuples it ran
    about 40% slower.
    """
    loop = prange if parallel else range

    @njit(cache=True, parallel=parallel)
    def vector_step(
        model: VectorModel,
        state: VectorState,
        action: np.ndarray,
        h: float,
        substeps: int,
        max_steps: int,
        same_step: bool,
        reset_first: np.ndarray,
        next_double: Any,
        rng_states: np.ndarray,
        out: VectorStepOut,
    ) -> None:
        for i in loop(action.shape[0]):
            if reset_first[i]:
                # Next-step autoreset: the episode ended on the previous step, so this step only resets.
                reset_vehicle_s(i, model, state, next_double, rng_states, out)
                out.reward[i] = 0.0
                out.terminated[i] = False
                out.truncated[i] = False
            else:
                step_vehicle_s(
                    i, state.x, action, model.params, model.hover_action, model.target, h, substeps, model.weights,
                    model.limits, out.obs, out.terms, out.reward, out.termination, out.omega,
                )  # fmt: skip
                state.steps[i] += 1
                out.terminated[i] = out.termination[i] != 0
                out.truncated[i] = state.steps[i] >= max_steps
                if same_step and (out.terminated[i] or out.truncated[i]):
                    _copy_row(out.obs, out.final_obs, i)
                    _copy_row(out.terms, out.final_terms, i)
                    _copy_row(state.x, out.final_state, i)
                    _copy_row(out.omega, out.final_omega, i)
                    out.final_termination[i] = out.termination[i]
                    reset_vehicle_s(i, model, state, next_double, rng_states, out)
            _copy_row(state.x, out.state, i)

    return vector_step


#: Step N vehicles by one control period, counting steps and autoresetting ended episodes.
#:
#: ``vector_step_kernel(model, state, action, h, substeps, max_steps, same_step, reset_first, next_double,
#: rng_states, out)``:
#:
#: - ``model`` (:class:`VectorModel`): the vehicles' read-only arrays;
#: - ``state`` (:class:`VectorState`): states, step counters and work rows, updated in place;
#: - ``action``: ``(N, 4)`` finite actions, clipped to [-1, 1] in place;
#: - ``h``, ``substeps``: RK4 step (s) and steps per control period;
#: - ``max_steps``: the step budget; an episode is truncated on its ``max_steps``-th step;
#: - ``same_step``: reset an ended episode within the step that ended it (its ``final_*`` rows keep the end);
#: - ``reset_first``: ``(N,)`` bool, vehicles to reset instead of step (next-step autoreset);
#: - ``next_double``, ``rng_states``: the C interface of the sub-envs' generators (one state address each);
#: - ``out`` (:class:`VectorStepOut`): every row is written except the ``final_*`` rows of episodes that
#:   did not end.
vector_step_kernel = _make_vector_step_kernel(parallel=False)
#: :data:`vector_step_kernel` with the vehicles spread over Numba's threads; the same results bit for bit.
vector_step_kernel_parallel = _make_vector_step_kernel(parallel=True)


@njit(cache=True)
def draw_start_kernel(
    model: VectorModel, state: VectorState, rows: np.ndarray, next_double: Any, rng_states: np.ndarray
) -> None:
    """Draw start states of the vehicles ``rows`` (int indices) from their generators; zero their counters."""
    for r in range(rows.shape[0]):
        draw_start_s(rows[r], model, state, next_double, rng_states)
