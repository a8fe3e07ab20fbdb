"""The compiled step of one vehicle and the kernels that run it: one task and one actuator, composed.

:func:`step_vehicle_s` advances one vehicle by one control period: the actuator maps the action to motor
commands, the physics (:mod:`quadcopter_env.physics.dynamics`) takes the RK4 substeps with the actuator's hook before
each, the task sets its reference for the episode's time, the measurement (:mod:`quadcopter_env.sim.sensing`)
fills the observation, and the task ends and rewards the step. :func:`begin_vehicle_s` begins an episode.
The kernels run them: the single env's (:func:`single_step_kernel`, :func:`single_reset_kernel`) for its one
vehicle, the vector env's over N vehicles with step budgets and autoreset (:data:`vector_step_kernel`,
serial, and :data:`vector_step_kernel_parallel`, one thread per core; vehicles are independent, so their
results are bit for bit the same). Every env thus steps the same code.

A task and an actuator are modules with a compiled interface (:mod:`quadcopter_env.tasks.hover`,
:mod:`quadcopter_env.actuators.motor_speeds`). The functions here name them ``task`` and ``actuator``, module
globals that Numba resolves when it compiles. The kernels below compose the hover task and the motor-speed
actuator; :func:`compose` builds the same kernels for others, by binding those two names to other modules
(Numba caches each composition apart, keyed by its name). The components' functions, the integrators and the
measurement are called, not inlined: each compiles once per install and serves every composition, which then
compiles only the functions here (docs/performance.md).

Rows (:mod:`quadcopter_env.layout`): each vehicle carries one float64 row ``vehicle[i]`` (``V_*``: its
episode's model in the ``P_*`` columns, its motors, disturbance, step count, the task's and the actuator's
states and the observation's rings); the env-wide constants are one row (``C_*``: the integration, the step
budget, the realism options, then the task's and the actuator's rows). Randomness: :mod:`quadcopter_env.sim.draws`.
"""

from __future__ import annotations

import hashlib
import inspect
import types
from typing import Any, NamedTuple

import numba
import numpy as np
from numba import njit, prange
from numba.np.unsafe.ndarray import to_fixed_tuple

import quadcopter_env.actuators.motor_speeds as actuator
import quadcopter_env.tasks.hover as task
from quadcopter_env.layout import (
    C_H,
    C_MAX_STEPS,
    C_OPTIONS,
    C_PARAMS,
    C_SUBSTEPS,
    C_TASK,
    EULER_SIZE,
    O_CONTROL_DT,
    O_DISTURB,
    O_FLAGS_ANY,
    O_INTEGRAL_BOUND,
    O_MEASURE_SIZE,
    O_RANDOMIZE,
    O_TASK_OBSERVATION_SIZE,
    OPTIONS_SIZE,
    P_IXX,
    P_IYY,
    P_TAU_UP,
    PARAMS,
    STATE_SIZE,
    V_DIST,
    V_HOVER_ACTION,
    V_HOVER_ACTION_END,
    V_MOTOR,
    V_OMEGA_HOVER,
    V_STEPS,
    V_TASK,
    W_ACTION,
    W_CODE,
    W_OMEGA,
    W_REWARD,
    W_TERMS,
)
from quadcopter_env.physics.dynamics import (
    lag_begin_t,
    lag_constants_t,
    lag_speeds_t,
    lag_substep_t,
    rk4_plain_s,
    rk4_s,
    wrench_plain_s,
    wrench_s,
)
from quadcopter_env.physics.rotations import euler_from_quat_s
from quadcopter_env.sim.draws import next_double_address  # noqa: F401 (re-exported: the envs bind with it)
from quadcopter_env.sim.episode import draw_disturbance_s, draw_model_s, gust_step_s
from quadcopter_env.sim.sensing import integrate_error_s, observe_delayed_s, observe_s, push_history_s, tilt_s

_NUM_COLUMNS = PARAMS.size
_NUM_TERMS = task.NUM_TERMS  # a plain global: Numba takes it as a literal, as a tuple's length must be


def _kernel(**options: Any) -> Any:
    """``njit`` for the step kernels, without Numba's reference counting (``_nrt=False``).

    Each array view and argument binding in the per-vehicle code otherwise costs an atomic increment and
    decrement that Numba does not prune here: about 30% of a vector step. Such a kernel cannot allocate, and
    these do not: every array is an argument, so each outlives the call.
    """
    return njit(cache=True, _nrt=False, **options)


# ----------------------------------------------------------------------------------------------------
# One vehicle.


@njit(cache=True, inline="always")
def _advance_s(
    x: np.ndarray, v: np.ndarray, cmd: np.ndarray, options: np.ndarray, h: float, substeps: int, act: tuple
) -> None:
    """``substeps`` RK4 steps of ``h`` s of the state ``x`` under the motor commands ``cmd`` (rad/s), the
    actuator's hook before each (``act``: its row and state); the motors follow with their lag, if any, and
    ``cmd`` ends as the motor speeds applied."""
    dist = v[V_DIST : V_DIST + 6]
    if v[P_TAU_UP] > 0.0:
        motor = v[V_MOTOR : V_MOTOR + 4]
        c = lag_constants_t(v, dist)
        lag = lag_begin_t(motor, cmd, v, h, c)
        for _ in range(substeps):
            if actuator.substep_s(act[0], act[1], v, x, cmd):
                motor[0], motor[1], motor[2], motor[3] = lag_speeds_t(lag)
                lag = lag_begin_t(motor, cmd, v, h, c)
            lag = lag_substep_t(x, c, lag, h)
        motor[0], motor[1], motor[2], motor[3] = lag_speeds_t(lag)
        for j in range(4):
            cmd[j] = motor[j]
        return
    # An axisymmetric, undisturbed vehicle (the paper's case) takes the plain equations, which skip the terms
    # that are zero for it.
    if options[O_DISTURB] == 0.0 and (v[P_IXX] == 0.0 or v[P_IXX] == v[P_IYY]):
        plain = wrench_plain_s(cmd, v)
        for _ in range(substeps):
            if actuator.substep_s(act[0], act[1], v, x, cmd):
                plain = wrench_plain_s(cmd, v)
            rk4_plain_s(x, plain, h, 1)
    else:
        general = wrench_s(cmd, v, dist)
        for _ in range(substeps):
            if actuator.substep_s(act[0], act[1], v, x, cmd):
                general = wrench_s(cmd, v, dist)
            rk4_s(x, general, h, 1)
    if options[O_FLAGS_ANY] != 0.0:  # the motor state (the IMU's thrust); untouched on the paper's path
        for j in range(4):
            v[V_MOTOR + j] = cmd[j]


@njit(cache=True, inline="always")
def _observe_s(
    x: np.ndarray, v: np.ndarray, a: np.ndarray, constants: np.ndarray, obs: np.ndarray, rng: tuple, start: bool
) -> float:
    """Write the observation of ``x`` into ``obs`` (at the start of an episode: fill its buffers); return the
    yaw (rad), for the reward.

    The blocks of :func:`quadcopter_env.layout.observation_layout`: the measurement (delayed, if so
    configured), the task's block, the position error integral and the action history, if on.
    """
    options = constants[C_OPTIONS : C_OPTIONS + OPTIONS_SIZE]
    task_row = constants[C_TASK : C_TASK + task.ROW_SIZE]
    reference = v[V_TASK : V_TASK + task.STATE_SIZE]
    size = int(options[O_TASK_OBSERVATION_SIZE])  # the task's block for its settings (its observation_layout)
    if options[O_FLAGS_ANY] == 0.0:
        yaw = observe_s(x, reference, obs)
        task.observation_s(task_row, reference, x, obs[EULER_SIZE : EULER_SIZE + size])
        return yaw
    ring = V_TASK + task.STATE_SIZE + actuator.STATE_SIZE
    observe_delayed_s(x, reference, v, options, rng[0], rng[1], obs, start, ring)
    at = int(options[O_MEASURE_SIZE])
    task.observation_s(task_row, reference, x, obs[at : at + size])
    at += size
    integrate_error_s(v, options, obs, start, at)
    at += 3 if options[O_INTEGRAL_BOUND] != 0.0 else 0
    push_history_s(v, options, obs, a, v[V_HOVER_ACTION:V_HOVER_ACTION_END], start, ring, at)
    return euler_from_quat_s(x[6], x[7], x[8], x[9])[2]


@njit(cache=True, _nrt=False)
def begin_vehicle_s(
    x: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray, constants: np.ndarray, obs: np.ndarray, rng: tuple
) -> None:
    """Begin a vehicle's episode once its start state ``x`` is set: draw its model from the nominal row ``p``
    (``randomize``) and its disturbance, set its motors to the hover speed and its step count to 0, its
    reference to the task's at time 0, and write its first observation into ``obs``.

    ``a`` is the vehicle's action row (read by the action history only after the start); ``rng`` is
    ``(next_double, state)`` of its generator (:mod:`quadcopter_env.sim.draws`).
    """
    options = constants[C_OPTIONS : C_OPTIONS + OPTIONS_SIZE]
    if options[O_RANDOMIZE] != 0.0:
        draw_model_s(p, v, options, rng[0], rng[1])
    act_row = constants[C_TASK + task.ROW_SIZE : C_TASK + task.ROW_SIZE + actuator.ROW_SIZE]
    v_act = V_TASK + task.STATE_SIZE
    actuator.begin_s(act_row, v[v_act : v_act + actuator.STATE_SIZE], v)
    actuator.hover_action_s(act_row, v, v[V_OMEGA_HOVER], v[V_HOVER_ACTION:V_HOVER_ACTION_END])
    for j in range(4):
        v[V_MOTOR + j] = v[V_OMEGA_HOVER]
    v[V_STEPS] = 0.0
    draw_disturbance_s(v, options, rng[0], rng[1])
    task.reference_s(constants[C_TASK : C_TASK + task.ROW_SIZE], 0.0, v[V_TASK : V_TASK + task.STATE_SIZE])
    _observe_s(x, v, a, constants, obs, rng, True)


@njit(cache=True, _nrt=False)
def step_vehicle_s(
    x: np.ndarray,
    v: np.ndarray,
    a: np.ndarray,
    constants: np.ndarray,
    obs: np.ndarray,
    terms: np.ndarray,
    omega: np.ndarray,
    rng: tuple,
) -> tuple[float, int]:
    """Advance one vehicle by one control period in place; return its reward and termination code.

    ============  ==============================================================================
    argument      meaning
    ============  ==============================================================================
    ``x``         ``(13,)`` true state (:data:`~quadcopter_env.layout.STATE`), advanced in place
    ``v``         its vehicle row (:data:`~quadcopter_env.layout.VEHICLE` and after), updated
    ``a``         its finite action, clipped by the actuator in place
    ``constants`` the env's constants row (:data:`~quadcopter_env.layout.CONSTANTS` and after)
    ``obs``       written: the observation after the step (float32)
    ``terms``     written: the task's weighted reward terms
    ``omega``     written: the motor speeds applied at the end of the period (rad/s)
    ``rng``       ``(next_double, state)`` of the vehicle's generator (:mod:`quadcopter_env.sim.draws`)
    ============  ==============================================================================

    Draw order: the gust, then the measurement noise. The code is 0 while flying, else an index in the
    task's ``TERMINATION_REASONS``.
    """
    options = constants[C_OPTIONS : C_OPTIONS + OPTIONS_SIZE]
    task_row = constants[C_TASK : C_TASK + task.ROW_SIZE]
    a_row = constants[C_TASK + task.ROW_SIZE : C_TASK + task.ROW_SIZE + actuator.ROW_SIZE]
    v_act = V_TASK + task.STATE_SIZE
    a_state = v[v_act : v_act + actuator.STATE_SIZE]
    actuator.command_s(a_row, a_state, v, a, omega)
    gust_step_s(v, options, rng[0], rng[1])
    _advance_s(x, v, omega, options, constants[C_H], int(constants[C_SUBSTEPS]), (a_row, a_state))
    steps = v[V_STEPS] + 1.0
    v[V_STEPS] = steps
    reference = v[V_TASK : V_TASK + task.STATE_SIZE]
    task.reference_s(task_row, steps * options[O_CONTROL_DT], reference)
    yaw = _observe_s(x, v, a, constants, obs, rng, False)
    tilt = tilt_s(x)
    code = task.terminal_s(task_row, reference, x, tilt)
    hover = v[V_HOVER_ACTION:V_HOVER_ACTION_END]
    reward = task.reward_terms_s(task_row, reference, x, a, hover, code != 0, terms, yaw, tilt)
    return reward, code


# ----------------------------------------------------------------------------------------------------
# The single env: one vehicle, its inputs packed into few arguments (each one is unboxed on every call).


@njit(cache=True, inline="always")
def _single_result(code: int, truncated: bool, work: np.ndarray) -> tuple[Any, ...]:
    """``(code, truncated, reward, *terms)``: one flat tuple, which Numba boxes in one go."""
    return (code, truncated, work[W_REWARD]) + to_fixed_tuple(work[W_TERMS:], _NUM_TERMS)  # noqa: RUF005 (Numba)


@njit(cache=True, inline="always")
def _write_single_info(x: np.ndarray, work: np.ndarray, state_out: np.ndarray, omega_out: np.ndarray) -> None:
    for j in range(STATE_SIZE):
        state_out[j] = x[j]
    for j in range(4):
        omega_out[j] = work[W_OMEGA + j]


@_kernel()
def single_reset_kernel(
    draw: bool,
    x: np.ndarray,
    vehicle: np.ndarray,
    constants: np.ndarray,
    work: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
    obs: np.ndarray,
    state_out: np.ndarray,
    omega_out: np.ndarray,
) -> None:
    """Begin the single env's episode (:func:`begin_vehicle_s`): the arguments are those of
    :func:`single_step_kernel`.

    With ``draw``, first draw the episode from the generator (the task's ``initial_s``: its reference's draws
    into the task state, the start state into ``x``; what its settings' ``sample_start`` draws, bit for bit);
    else both hold it already. Zeroes the reward terms,
    sets the motor speeds to the hover speed, and writes the observation, state and motor speeds as a step
    does.
    """
    rng, v = (next_double, rng_states[0]), vehicle[0]
    if draw:
        task_row, task_state = constants[C_TASK : C_TASK + task.ROW_SIZE], v[V_TASK : V_TASK + task.STATE_SIZE]
        task.initial_s(task_row, next_double, rng_states[0], x[0], task_state)
    p = constants[C_PARAMS : C_PARAMS + _NUM_COLUMNS]
    begin_vehicle_s(x[0], p, v, work[W_ACTION : W_ACTION + 4], constants, obs, rng)
    for j in range(task.NUM_TERMS):
        work[W_TERMS + j] = 0.0
    for j in range(4):
        work[W_OMEGA + j] = v[V_MOTOR + j]
    _write_single_info(x[0], work, state_out, omega_out)


@_kernel()
def single_step_kernel(
    action: np.ndarray,
    x: np.ndarray,
    vehicle: np.ndarray,
    constants: np.ndarray,
    work: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
    obs: np.ndarray,
    state_out: np.ndarray,
    omega_out: np.ndarray,
) -> tuple[Any, ...]:
    """:func:`step_vehicle_s` of the single env's vehicle, called through :func:`compiled_entry`.

    ============  ==============================================================================
    argument      meaning
    ============  ==============================================================================
    ``action``    the caller's action, a 1-d float32 or float64 array of any strides, not modified
    ``x``         ``(1, 13)`` state, updated in place
    ``vehicle``   ``(1, W)`` vehicle row, updated in place
    ``constants`` the env's constants row (:data:`~quadcopter_env.layout.CONSTANTS` and after)
    ``work``      float64 (:data:`~quadcopter_env.layout.SINGLE_WORK` and the terms), written
    ``next_double``, ``rng_states``  the C interface of the env's generator
    ``obs``       ``(obs_size,)`` float32, written: the observation
    ``state_out`` ``(13,)`` float64, written: the state after the step
    ``omega_out`` ``(4,)`` float64, written: the motor speeds (rad/s)
    ============  ==============================================================================

    Returns ``(code, truncated, reward, *terms)``: the termination code (0 while flying), whether the
    episode's step budget ran out, the reward and the task's weighted reward terms; with nothing changed, the
    code is -2 if the action does not hold 4 numbers, -1 if one is not finite.
    """
    if action.shape[0] != 4:
        return _single_result(-2, False, work)
    for j in range(4):
        if not np.isfinite(action[j]):
            return _single_result(-1, False, work)
    for j in range(4):
        work[W_ACTION + j] = action[j]
    v = vehicle[0]
    reward, code = step_vehicle_s(
        x[0], v, work[W_ACTION : W_ACTION + 4], constants, obs, work[W_TERMS : W_TERMS + task.NUM_TERMS],
        work[W_OMEGA : W_OMEGA + 4], (next_double, rng_states[0]),
    )  # fmt: skip
    work[W_REWARD], work[W_CODE] = reward, code
    _write_single_info(x[0], work, state_out, omega_out)
    return _single_result(code, v[V_STEPS] >= constants[C_MAX_STEPS], work)


@njit(cache=True)
def observe_kernel(x: np.ndarray, target: np.ndarray, obs: np.ndarray) -> None:
    """Euler observations ``(N, 12)`` of states ``(N, 13)``; the same function the step uses."""
    for i in range(x.shape[0]):
        observe_s(x[i], target[i], obs[i])


@_kernel()
def begin_episodes_kernel(
    draw: bool,
    rows: np.ndarray,
    params: np.ndarray,
    constants: np.ndarray,
    x: np.ndarray,
    vehicle: np.ndarray,
    action: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
    obs: np.ndarray,
) -> None:
    """Start new episodes of the vehicles ``rows`` (int indices): with ``draw``, first draw their episodes
    from their generators (the task's ``initial_s``: reference draws, start state), else they are set already;
    then begin them
    (:func:`begin_vehicle_s`)."""
    task_row = constants[C_TASK : C_TASK + task.ROW_SIZE]
    for r in range(rows.shape[0]):
        i = rows[r]
        if draw:
            task.initial_s(task_row, next_double, rng_states[i], x[i], vehicle[i, V_TASK : V_TASK + task.STATE_SIZE])
        begin_vehicle_s(x[i], params[i], vehicle[i], action[i], constants, obs[i], (next_double, rng_states[i]))


# ----------------------------------------------------------------------------------------------------
# The vector env: N vehicles with step budgets and autoreset.


class VectorModel(NamedTuple):
    """The read-only arrays of N vehicles that the vector kernels take (built once per env)."""

    params: np.ndarray  #: (N, C) nominal packed QuadParams rows (the start of each episode's model)
    constants: np.ndarray  #: the env's constants row (layout.CONSTANTS, then the task's and actuator's rows)


class VectorState(NamedTuple):
    """The mutable simulation state of N vehicles, updated in place by the vector kernels."""

    x: np.ndarray  #: (N, 13) float64 states
    vehicle: np.ndarray  #: (N, W) float64 vehicle rows (V_* columns: episode model, motors, step count, buffers)


class VectorStepOut(NamedTuple):
    """What one vector step writes for every vehicle, in new arrays each step (callers may keep them)."""

    obs: np.ndarray  #: (N, obs_size) float32 observations (after an autoreset: of the new episode)
    reward: np.ndarray  #: (N,) float64 rewards
    terminated: np.ndarray  #: (N,) bool, the physics failed on this step
    truncated: np.ndarray  #: (N,) bool, the step budget ran out on this step
    terms: np.ndarray  #: (N, K) float64 weighted reward terms (zeros after a reset)
    termination: np.ndarray  #: (N,) int8 termination codes (0 after a reset)
    state: np.ndarray  #: (N, 13) float64 states (after an autoreset: the new start state)
    omega: np.ndarray  #: (N, 4) float64 motor speeds at the end of the step (rad/s; the hover speed after a reset)


class VectorFinal(NamedTuple):
    """How episodes ended, before their same-step autoreset: one row per vehicle (kernel buffers, reused) or
    one row per ended episode (what the vector env returns)."""

    obs: np.ndarray  #: (., obs_size) float32 last observation
    terms: np.ndarray  #: (., K) weighted reward terms of the last step
    termination: np.ndarray  #: (.,) int8 termination code
    state: np.ndarray  #: (., 13) last state
    omega: np.ndarray  #: (., 4) motor speeds of the last step (rad/s)


@njit(cache=True, inline="always")
def _copy_row(src: np.ndarray, dst: np.ndarray, i: int) -> None:
    # An explicit loop: a slice assignment may allocate a temporary to guard against overlap.
    for j in range(src.shape[1]):
        dst[i, j] = src[i, j]


def _make_vector_step_kernel(parallel: bool) -> Any:
    """Compile the vector step over ``range`` (serial) or ``prange`` (parallel); one body for both.

    What travels together is one tuple argument (named tuples: :class:`VectorModel`, :class:`VectorState`,
    :class:`VectorStepOut`, :class:`VectorFinal`), unpacked here; the envs call the machine code for their
    argument types directly (:func:`compiled_entry`), so a tuple costs no more to pass than its arrays.
    """
    loop = prange if parallel else range

    @_kernel(parallel=parallel)
    def vector_step(
        actions: np.ndarray,
        action: np.ndarray,
        model: VectorModel,
        state: VectorState,
        autoreset: tuple,
        generators: tuple,
        out: VectorStepOut,
        final: VectorFinal,
        ended_at: tuple,
    ) -> int:
        params, constants = model
        x, vehicle = state
        same_step, next_step, reset_first = autoreset
        next_double, rng_states = generators
        obs, reward, terminated, truncated, terms, termination, state_out, omega = out
        final_obs, final_terms, final_termination, final_state, final_omega = final
        ended_rows, ended_mask = ended_at
        for i in range(action.shape[0]):
            for j in range(4):
                a = actions[i, j]
                if not np.isfinite(a):
                    return -1 - i  # before any vehicle moves (``action`` is scratch)
                action[i, j] = a
        max_steps = constants[C_MAX_STEPS]
        task_row = constants[C_TASK : C_TASK + task.ROW_SIZE]
        for i in loop(action.shape[0]):
            reset = reset_first[i]
            v, rng = vehicle[i], (next_double, rng_states[i])
            if not reset:
                reward[i], termination[i] = step_vehicle_s(
                    x[i], v, action[i], constants, obs[i], terms[i], omega[i], rng
                )
                terminated[i] = termination[i] != 0
                truncated[i] = v[V_STEPS] >= max_steps
                end = terminated[i] or truncated[i]
                reset_first[i] = next_step and end
                if same_step and end:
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
                reset_first[i] = False
            if reset:
                # What the single env's reset reports: the new start, zero terms, hover speeds.
                task.initial_s(task_row, next_double, rng_states[i], x[i], v[V_TASK : V_TASK + task.STATE_SIZE])
                begin_vehicle_s(x[i], params[i], v, action[i], constants, obs[i], rng)
                for j in range(terms.shape[1]):
                    terms[i, j] = 0.0
                for j in range(4):
                    omega[i, j] = v[V_MOTOR + j]
                termination[i] = 0
            _copy_row(x, state_out, i)
        # Counted after the loop: a reduction over prange would allocate, which these kernels cannot.
        ended = 0
        for i in range(action.shape[0]):
            end = terminated[i] or truncated[i]
            ended_mask[i] = end
            if end:
                ended_rows[ended] = i
                ended += 1
        return ended

    return vector_step


#: Step N vehicles by one control period, counting steps and autoresetting ended episodes, in place.
#:
#: Called as ``vector_step_kernel(actions, action, model, state, (same_step, next_step, reset_first),
#: (next_double, rng_states), out, final, (ended_rows, ended_mask))`` with a :class:`VectorModel`, a
#: :class:`VectorState` (updated in place), a :class:`VectorStepOut` and a :class:`VectorFinal` of
#: ``(N, ...)`` buffers:
#:
#: - ``actions``: ``(N, 4)`` the caller's actions (float32 or float64, any strides), not modified;
#: - ``action``: ``(N, 4)`` float64, written: the actions, then clipped to [-1, 1];
#: - ``same_step``: reset an ended episode within the step that ended it (its ``final`` rows keep the end);
#: - ``next_step``: next-step autoreset: flag each ended episode in ``reset_first`` for the next call;
#: - ``reset_first``: ``(N,)`` bool, vehicles to reset instead of step (next-step autoreset), rewritten;
#: - ``next_double``, ``rng_states``: the C interface of the sub-envs' generators (one state address each);
#: - ``ended_rows``: ``(N,)`` int64, written: the indices of the sub-envs whose episode ended, ascending;
#: - ``ended_mask``: ``(N,)`` bool, written: which sub-envs' episode ended.
#:
#: An episode is truncated on its step that reaches the constants' ``max_steps``. Every row of ``out`` is
#: written; of ``final``, only the rows of episodes that ended. Returns how many episodes ended on this step
#: (none are counted for the sub-envs that only reset), or ``-1 - i`` with nothing changed if sub-env ``i`` is
#: the first whose action is not finite.
vector_step_kernel = _make_vector_step_kernel(parallel=False)
#: :data:`vector_step_kernel` with the vehicles spread over Numba's threads; the same results bit for bit.
vector_step_kernel_parallel = _make_vector_step_kernel(parallel=True)


# ----------------------------------------------------------------------------------------------------
# Composition: the same kernels for another task or actuator.


class Kernels(NamedTuple):
    """The compiled functions the envs call, for one task and one actuator."""

    single_step: Any
    single_reset: Any
    vector_step: Any
    vector_step_parallel: Any
    begin_episodes: Any


#: The functions that name ``task`` or ``actuator`` (or one that does), in the order they are rebuilt.
_COMPOSED = ("_advance_s", "_observe_s", "begin_vehicle_s", "step_vehicle_s", "_single_result")
_DEFAULT = Kernels(
    single_step_kernel, single_reset_kernel, vector_step_kernel, vector_step_kernel_parallel, begin_episodes_kernel
)
_COMPOSITIONS: dict[tuple[Any, Any], Kernels] = {(task, actuator): _DEFAULT}


def compose(task_module: types.ModuleType, actuator_module: types.ModuleType) -> Kernels:
    """The kernels of ``task_module`` and ``actuator_module`` (the hover task and the motor-speed actuator:
    the module's own kernels), built once per process, compiled on first use and cached by Numba.

    Each function is rebuilt from its code with ``task`` and ``actuator`` bound to the two modules; its
    qualified name carries the components' names and a hash of their sources, so that each composition has
    its own cache entries and an edited component compiles afresh.
    """
    key = (task_module, actuator_module)
    kernels = _COMPOSITIONS.get(key)
    if kernels is None:
        digest = hashlib.sha256()
        for module in key:
            digest.update(inspect.getsource(module).encode())
        tag = f"{task_module.NAME}_{actuator_module.NAME}_{digest.hexdigest()[:12]}"
        bindings: dict[str, Any] = {
            "task": task_module,
            "actuator": actuator_module,
            "_NUM_TERMS": task_module.NUM_TERMS,
        }
        for name in _COMPOSED:
            bindings[name] = _rebuilt(globals()[name], tag, bindings)
        kernels = _COMPOSITIONS[key] = Kernels(*(_rebuilt(k, tag, bindings) for k in _DEFAULT))
    return kernels


def _rebuilt(dispatcher: Any, tag: str, bindings: dict[str, Any]) -> Any:
    """``dispatcher``'s function with the globals ``bindings`` replaced, compiled with its options."""
    f = dispatcher.py_func
    g = types.FunctionType(f.__code__, {**f.__globals__, **bindings}, f.__name__, f.__defaults__, f.__closure__)
    g.__qualname__, g.__module__, g.__doc__ = f"{f.__qualname__}__{tag}", f.__module__, f.__doc__
    options = {k: v for k, v in dispatcher.targetoptions.items() if k in ("inline", "_nrt", "parallel")}
    return njit(cache=True, **options)(g)


def compiled_entry(kernel: Any, *args: Any) -> Any:
    """``kernel``'s machine code for arguments of the types of ``args`` (compiled or loaded from the cache),
    callable without Numba's dispatch.

    The dispatcher types every argument on each call and then picks the overload, a cost a single env's step
    feels (docs/performance.md). The envs call their kernels with arrays they own, whose types never change, so
    they resolve the overload once. Call the result only with arguments of exactly these types: it does not
    check.
    """
    return kernel.compile(tuple(numba.typeof(a) for a in args))
