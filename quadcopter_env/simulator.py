"""The fused step of N vehicles: action map, RK4 substeps, observation, reward, termination, autoreset.

One compiled function of one vehicle (:func:`step_vehicle_s`) composes :mod:`quadcopter_env.dynamics` and
:mod:`quadcopter_env.tasks`. The single env steps it for its one vehicle (:func:`single_step_kernel`, its
inputs packed into few arguments; :func:`step_kernel` is the same over a batch); the vector env loops it over
N vehicles and adds step counters and autoreset (:func:`vector_step_kernel`, serial, or
:func:`vector_step_kernel_parallel`, one thread per core). Every env therefore steps the same code, and the
two vector kernels differ only in ``range`` against ``prange``: vehicles are independent, so their results
are bit for bit the same.

Autoreset draws each new start state inside the kernel from the sub-env's own ``np.random.Generator``,
through the bit generator's C interface (``bit_generator.ctypes``: ``next_double`` and ``state_address``,
NumPy's documented route for Numba; the kernels take the function's address as an integer,
:func:`next_double_address`). ``-1 + 2 * next_double()`` is exactly what ``rng.uniform(-1, 1)``
computes, so the draws equal those of N single envs, and each generator's state advances as theirs would.
The single env steps through the same interface with its own generator, so its realism draws (Gaussians
by Marsaglia's polar method on those doubles: :func:`gauss_pair_s`) are the same numbers too.

Each vehicle carries one float64 row ``vehicle[i]`` (columns ``V_*`` of :mod:`quadcopter_env.realism`):
its episode's packed model (the nominal ``params[i]``, or the draws of ``randomize``) with the ``P_*``
columns of :mod:`quadcopter_env.params`, then its motor speeds, disturbance and observation buffers. The
env-wide realism options are one packed array ``options`` (columns ``O_*``). With every option off the
step is the paper's, bit for bit as before the options existed.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any, NamedTuple

import numba
import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

from quadcopter_env.dynamics import advance_s, rk4_motor_s
from quadcopter_env.params import (
    COLUMNS,
    P_ARM,
    P_G,
    P_IXX,
    P_IYY,
    P_IZZ,
    P_K,
    P_KT,
    P_MASS,
    P_TAU_DOWN,
    P_TAU_UP,
    P_WMAX,
    P_WMIN,
)
from quadcopter_env.realism import (
    O_ACCEL_LSB,
    O_ACCEL_SIGMA,
    O_CONTROL_DT,
    O_DELAY,
    O_DISTURB,
    O_FLAGS_ANY,
    O_FORCE_SIGMA,
    O_GUST_DECAY,
    O_GUST_DRIVE,
    O_GUST_SIGMA,
    O_GYRO_LSB,
    O_GYRO_SIGMA,
    O_HISTORY,
    O_INTEGRAL_BOUND,
    O_MEASURE_SIZE,
    O_MODE,
    O_NOISE,
    O_NOISE_ORI,
    O_NOISE_POS,
    O_NOISE_RATE,
    O_NOISE_VEL,
    O_RANDOMIZE,
    O_RANGES,
    O_TORQUE_SIGMA,
    OPTIONS_SIZE,
    V_DIST,
    V_DIST_CONST,
    V_GUST,
    V_HIST_POS,
    V_HOVER_ACTION,
    V_INTEGRAL,
    V_MOTOR,
    V_OMEGA_HOVER,
    V_RING,
    V_RING_POS,
)
from quadcopter_env.rotations import euler_from_quat_s
from quadcopter_env.tasks import (
    REWARD_TERMS,
    motor_speed_s,
    observe_s,
    reward_s,
    start_state_s,
    termination_code_s,
    tilt_s,
)

_NUM_COLUMNS = len(COLUMNS)
_DEG_PER_RAD = 180.0 / math.pi  # as quadcopter_env.sensors


def next_double_address(bit_generator: np.random.BitGenerator) -> int:
    """The address of ``bit_generator``'s C ``next_double`` function, as the kernels take it."""
    return ctypes.cast(bit_generator.ctypes.next_double, ctypes.c_void_p).value


@intrinsic
def _call_next_double(typingctx: Any, function: Any, state: Any) -> Any:
    """``next_double(state)`` through the C function at the integer address ``function``.

    The kernels take the address as an integer rather than the ``ctypes`` function object: Numba unboxes
    that object through Python (``ctypes.cast``) on every call, about 6 us, more than a single env's step.
    """
    if not (isinstance(function, types.Integer) and isinstance(state, types.Integer)):
        return None

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        byte_pointer = ir.IntType(8).as_pointer()
        function_type = ir.FunctionType(ir.DoubleType(), [byte_pointer])
        callee = builder.inttoptr(args[0], function_type.as_pointer())
        return builder.call(callee, [builder.inttoptr(args[1], byte_pointer)])

    return types.float64(function, state), codegen


@njit(cache=True, inline="always")
def next_double_s(next_double: int, state: int) -> float:
    """A uniform double in [0, 1) from the generator whose state is at ``state`` (``next_double``: the
    address of its C function, :func:`next_double_address`): what ``rng.random()`` returns, bit for bit."""
    return _call_next_double(next_double, state)


@njit(cache=True, inline="always")
def gauss_pair_s(next_double: Any, state: Any) -> tuple[float, float]:
    """Two independent standard normal draws from the generator's doubles (Marsaglia's polar method)."""
    while True:
        u = 2.0 * next_double_s(next_double, state) - 1.0
        v = 2.0 * next_double_s(next_double, state) - 1.0
        s = u * u + v * v
        if 0.0 < s < 1.0:
            break
    f = math.sqrt(-2.0 * math.log(s) / s)
    return u * f, v * f


@njit(cache=True, inline="always")
def _quantized_s(value: float, lsb: float) -> float:
    """``value`` through an int16 register of ``lsb`` counts per unit: rounded (ties away from 0), clamped."""
    scaled = value * lsb
    t = math.trunc(scaled)
    counts = t + math.copysign(1.0, scaled) if abs(scaled - t) == 0.5 else np.rint(scaled)
    return min(32767.0, max(-32768.0, counts)) / lsb


@njit(cache=True, inline="always")
def measure_s(
    x: np.ndarray,
    target: np.ndarray,
    v: np.ndarray,
    options: np.ndarray,
    next_double: Any,
    rng_state: Any,
    out: np.ndarray,
) -> None:
    """Write one measurement of the true state ``x`` (mode and noise of ``options``) into ``out``."""
    mode, noisy = options[O_MODE], options[O_NOISE] != 0.0
    qw, qx, qy, qz = x[6], x[7], x[8], x[9]
    if mode == 0.0:
        observe_s(x, target, out)
        first, n_ori, n_rate = 6, 3, 3
    elif mode == 1.0:
        out[0] = 1.0 - 2.0 * (qy * qy + qz * qz)
        out[1] = 2.0 * (qx * qy - qw * qz)
        out[2] = 2.0 * (qx * qz + qw * qy)
        out[3] = 2.0 * (qx * qy + qw * qz)
        out[4] = 1.0 - 2.0 * (qx * qx + qz * qz)
        out[5] = 2.0 * (qy * qz - qw * qx)
        out[6] = 2.0 * (qx * qz - qw * qy)
        out[7] = 2.0 * (qy * qz + qw * qx)
        out[8] = 1.0 - 2.0 * (qx * qx + qy * qy)
        out[9], out[10], out[11] = x[10], x[11], x[12]
        for j in range(3):
            out[12 + j] = x[j] - target[j]
            out[15 + j] = x[3 + j]
        first, n_ori, n_rate = 12, 9, 3
    else:
        # Accelerometer: f_C = (0, 0, T/m) + R_NC^T F / m in this drag-free model; gyro: w_C. Both pass
        # the sensor's noise (g, dps) and int16 registers, reported in m/s^2 and rad/s.
        u = 0.0
        for j in range(4):
            w = min(v[P_WMAX], max(v[P_WMIN], v[V_MOTOR + j]))
            u += w * w
        m, g = v[P_MASS], v[P_G]
        fx, fy, fz = v[V_DIST] / m, v[V_DIST + 1] / m, v[V_DIST + 2] / m
        acc = (
            (1.0 - 2.0 * (qy * qy + qz * qz)) * fx + 2.0 * (qx * qy + qw * qz) * fy + 2.0 * (qx * qz - qw * qy) * fz,
            2.0 * (qx * qy - qw * qz) * fx + (1.0 - 2.0 * (qx * qx + qz * qz)) * fy + 2.0 * (qy * qz + qw * qx) * fz,
            v[P_K] * u / m
            + 2.0 * (qx * qz + qw * qy) * fx
            + 2.0 * (qy * qz - qw * qx) * fy
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * fz,
        )
        a_lsb, a_sigma = options[O_ACCEL_LSB], options[O_ACCEL_SIGMA]
        g_lsb, g_sigma = options[O_GYRO_LSB], options[O_GYRO_SIGMA]
        n0 = n1 = n2 = n3 = n4 = n5 = 0.0
        if a_sigma > 0.0 or g_sigma > 0.0:
            n0, n1 = gauss_pair_s(next_double, rng_state)
            n2, n3 = gauss_pair_s(next_double, rng_state)
            n4, n5 = gauss_pair_s(next_double, rng_state)
        out[0] = _quantized_s(acc[0] / g + a_sigma * n0, a_lsb) * g
        out[1] = _quantized_s(acc[1] / g + a_sigma * n1, a_lsb) * g
        out[2] = _quantized_s(acc[2] / g + a_sigma * n2, a_lsb) * g
        out[3] = _quantized_s(x[10] * _DEG_PER_RAD + g_sigma * n3, g_lsb) / _DEG_PER_RAD
        out[4] = _quantized_s(x[11] * _DEG_PER_RAD + g_sigma * n4, g_lsb) / _DEG_PER_RAD
        out[5] = _quantized_s(x[12] * _DEG_PER_RAD + g_sigma * n5, g_lsb) / _DEG_PER_RAD
        for j in range(3):
            out[6 + j] = x[j] - target[j]
            out[9 + j] = x[3 + j]
        first, n_ori, n_rate = 6, 0, 0
    if noisy:
        # Entry order: orientation, angular velocity, position, velocity (the layout of every mode), one
        # normal each, drawn in pairs.
        start = first - n_ori - n_rate
        spare = 0.0
        for j in range(start, first + 6):
            if (j - start) % 2 == 0:
                z, spare = gauss_pair_s(next_double, rng_state)
            else:
                z = spare
            if j < n_ori:
                sigma = options[O_NOISE_ORI]
            elif j < first:
                sigma = options[O_NOISE_RATE]
            elif j < first + 3:
                sigma = options[O_NOISE_POS]
            else:
                sigma = options[O_NOISE_VEL]
            out[j] += sigma * z


@njit(cache=True, inline="always")
def _observe_realism_s(
    x: np.ndarray,
    target: np.ndarray,
    v: np.ndarray,
    options: np.ndarray,
    next_double: Any,
    rng_state: Any,
    obs: np.ndarray,
    start: bool,
) -> None:
    """Measure, push the measurement into the delay ring, and write the delayed one into ``obs``.

    At the start of an episode (``start``) every ring slot holds the first measurement.
    """
    size, slots = int(options[O_MEASURE_SIZE]), int(options[O_DELAY]) + 1
    pos = 0 if start else (int(v[V_RING_POS]) + 1) % slots
    v[V_RING_POS] = pos
    newest = V_RING + pos * size
    measure_s(x, target, v, options, next_double, rng_state, v[newest : newest + size])
    if start:
        for slot in range(slots):
            for j in range(size):
                v[V_RING + slot * size + j] = v[newest + j]
    oldest = V_RING + ((pos + 1) % slots) * size
    for j in range(size):
        obs[j] = v[oldest + j]


@njit(cache=True, inline="always")
def _integrate_error_s(v: np.ndarray, options: np.ndarray, obs: np.ndarray, start: bool) -> None:
    """Add the observed position error times the control period to the vehicle's integral (each axis
    clipped to the bound: anti-windup; 0 at the start) and write it after the measurement in ``obs``.

    It integrates what the policy observes (after noise and delay, as a float32 observation), as a
    vehicle's firmware would from its state estimate.
    """
    bound = options[O_INTEGRAL_BOUND]
    if bound == 0.0:
        return
    size, dt = int(options[O_MEASURE_SIZE]), options[O_CONTROL_DT]
    for j in range(3):  # the position error is the measurement's entries size - 6 .. size - 4 in every mode
        total = 0.0 if start else min(bound, max(-bound, v[V_INTEGRAL + j] + obs[size - 6 + j] * dt))
        v[V_INTEGRAL + j] = total
        obs[size + j] = total


@njit(cache=True, inline="always")
def _push_history_s(
    v: np.ndarray, options: np.ndarray, obs: np.ndarray, a0: float, a1: float, a2: float, a3: float, start: bool
) -> None:
    """Push the action ``(a0..a3)`` into the history ring (at the start: fill it) and copy the history,
    oldest first, after the measurement (and the position error integral, if on) in ``obs``.

    The ring holds float32, as the observation does (two per float64 column of the row): the same values,
    half the memory, and the copy runs over two contiguous spans.
    """
    size, history = int(options[O_MEASURE_SIZE]), int(options[O_HISTORY])
    if history == 0:
        return
    ring = v.view(np.float32)
    hist = 2 * (V_RING + (int(options[O_DELAY]) + 1) * size)  # in float32 entries
    pos = 0 if start else (int(v[V_HIST_POS]) + 1) % history
    v[V_HIST_POS] = pos
    first, last = (0, history) if start else (pos, pos + 1)
    for k in range(first, last):
        slot = hist + 4 * k
        ring[slot], ring[slot + 1], ring[slot + 2], ring[slot + 3] = a0, a1, a2, a3
    split = hist + 4 * (pos + 1)
    end = hist + 4 * history
    out = size + (3 if options[O_INTEGRAL_BOUND] != 0.0 else 0)
    for j in range(split, end):  # the oldest actions, then the newest
        obs[out] = ring[j]
        out += 1
    for j in range(hist, split):
        obs[out] = ring[j]
        out += 1


@njit(cache=True, inline="always")
def _uniform_in_s(options: np.ndarray, j: int, next_double: Any, rng_state: Any) -> float:
    lo, hi = options[O_RANGES + 2 * j], options[O_RANGES + 2 * j + 1]
    return lo + (hi - lo) * next_double_s(next_double, rng_state)


@njit(cache=True, inline="always")
def begin_episode_s(
    i: int,
    x: np.ndarray,
    params: np.ndarray,
    vehicle: np.ndarray,
    options: np.ndarray,
    target: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
    obs: np.ndarray,
) -> None:
    """Start vehicle ``i``'s episode after its start state ``x[i]`` is set: draw its model (``randomize``)
    and disturbance, set its motors to the hover speed, write its first observation into ``obs[i]``.

    Draw order (the same in every env): the model's quantities in RANDOMIZABLE order, the constant force
    and torque, the gust, then the measurement noise.
    """
    v, p, rng = vehicle[i], params[i], rng_states[i]
    if options[O_RANDOMIZE] != 0.0:
        for j in range(_NUM_COLUMNS):
            v[j] = p[j]
        scale, twr = 1.0, 0.0
        for j in range(8):
            if not math.isnan(options[O_RANGES + 2 * j]):
                value = _uniform_in_s(options, j, next_double, rng)
                if j == 0:
                    v[P_MASS] = value
                elif j == 1:
                    scale = value
                elif j == 2:
                    v[P_ARM] = value
                elif j == 3:
                    v[P_K] = value
                elif j == 4:
                    v[P_KT] = value
                elif j == 5:
                    v[P_TAU_UP] = value
                elif j == 6:
                    v[P_TAU_DOWN] = value
                else:
                    twr = value
        if scale != 1.0:
            m, L = v[P_MASS], v[P_ARM]
            if v[P_IXX] == 0.0:
                v[P_IXX] = v[P_IYY] = 0.5 * m * L * L
                v[P_IZZ] = m * L * L
            v[P_IXX] *= scale
            v[P_IYY] *= scale
            v[P_IZZ] *= scale
        if twr > 0.0:
            v[P_WMAX] = math.sqrt(twr * v[P_MASS] * v[P_G] / (4.0 * v[P_K]))
        lo, hi = v[P_WMIN], v[P_WMAX]
        w_h = 0.5 * math.sqrt(v[P_MASS] * v[P_G] / v[P_K])
        v[V_OMEGA_HOVER] = w_h
        v[V_HOVER_ACTION] = 2.0 * (w_h - lo) / (hi - lo) - 1.0
    for j in range(4):
        v[V_MOTOR + j] = v[V_OMEGA_HOVER]
    if options[O_DISTURB] != 0.0:
        sf, st, sg = options[O_FORCE_SIGMA], options[O_TORQUE_SIGMA], options[O_GUST_SIGMA]
        z0, z1 = gauss_pair_s(next_double, rng)
        z2, z3 = gauss_pair_s(next_double, rng)
        z4, z5 = gauss_pair_s(next_double, rng)
        v[V_DIST_CONST], v[V_DIST_CONST + 1], v[V_DIST_CONST + 2] = sf * z0, sf * z1, sf * z2
        v[V_DIST_CONST + 3], v[V_DIST_CONST + 4], v[V_DIST_CONST + 5] = st * z3, st * z4, st * z5
        # The gust starts in its stationary distribution.
        g0 = g1 = g2 = 0.0
        if sg > 0.0:
            g0, g1 = gauss_pair_s(next_double, rng)
            g2, _ = gauss_pair_s(next_double, rng)
        v[V_GUST], v[V_GUST + 1], v[V_GUST + 2] = sg * g0, sg * g1, sg * g2
        for j in range(6):
            v[V_DIST + j] = v[V_DIST_CONST + j] + (v[V_GUST + j] if j < 3 else 0.0)
    if options[O_FLAGS_ANY] == 0.0:
        observe_s(x[i], target[i], obs[i])
    else:
        _observe_realism_s(x[i], target[i], v, options, next_double, rng, obs[i], True)
        _integrate_error_s(v, options, obs[i], True)
        a_h = v[V_HOVER_ACTION]  # the motors start at the hover speed: so does the action history
        _push_history_s(v, options, obs[i], a_h, a_h, a_h, a_h, True)


@njit(cache=True, inline="always")
def step_vehicle_s(
    i: int,
    x: np.ndarray,
    action: np.ndarray,
    vehicle: np.ndarray,
    options: np.ndarray,
    target: np.ndarray,
    h: float,
    substeps: int,
    weights: np.ndarray,
    limits: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
    obs: np.ndarray,
    terms: np.ndarray,
    reward: np.ndarray,
    termination: np.ndarray,
    omega: np.ndarray,
) -> None:
    """Advance vehicle ``i`` by one control period in place; the arguments are those of :func:`step_kernel`."""
    p, a, x_i, target_i, omega_i = vehicle[i], action[i], x[i], target[i], omega[i]
    for j in range(4):
        a[j] = min(1.0, max(-1.0, a[j]))
        omega_i[j] = motor_speed_s(a[j], p[P_WMIN], p[P_WMAX])
    if options[O_DISTURB] != 0.0 and options[O_GUST_SIGMA] > 0.0:
        # The gust: the exact discretisation of its OU process, held over the period.
        z0, z1 = gauss_pair_s(next_double, rng_states[i])
        z2, _ = gauss_pair_s(next_double, rng_states[i])
        decay, drive = options[O_GUST_DECAY], options[O_GUST_DRIVE]
        p[V_GUST] = p[V_GUST] * decay + drive * z0
        p[V_GUST + 1] = p[V_GUST + 1] * decay + drive * z1
        p[V_GUST + 2] = p[V_GUST + 2] * decay + drive * z2
        for j in range(3):
            p[V_DIST + j] = p[V_DIST_CONST + j] + p[V_GUST + j]
    dist = p[V_DIST : V_DIST + 6]
    if p[P_TAU_UP] > 0.0:
        motor = p[V_MOTOR : V_MOTOR + 4]
        rk4_motor_s(x_i, motor, omega_i, p, dist, h, substeps)
        for j in range(4):
            omega_i[j] = motor[j]
    else:
        advance_s(x_i, omega_i, p, dist, options[O_DISTURB] != 0.0, h, substeps)
        if options[O_FLAGS_ANY] != 0.0:  # the motor state (the IMU's thrust); untouched on the paper's path
            for j in range(4):
                p[V_MOTOR + j] = omega_i[j]
    if options[O_FLAGS_ANY] == 0.0:
        yaw = observe_s(x_i, target_i, obs[i])
    else:
        yaw = euler_from_quat_s(x_i[6], x_i[7], x_i[8], x_i[9])[2]
        _observe_realism_s(x_i, target_i, p, options, next_double, rng_states[i], obs[i], False)
        _integrate_error_s(p, options, obs[i], False)
        _push_history_s(p, options, obs[i], a[0], a[1], a[2], a[3], False)
    tilt = tilt_s(x_i)
    code = termination_code_s(x_i, target_i, limits, tilt)
    termination[i] = code
    reward[i] = reward_s(x_i, a, p[V_HOVER_ACTION], target_i, code != 0, weights, terms[i], yaw, tilt)


def compiled_entry(kernel: Any, *args: Any) -> Any:
    """``kernel``'s machine code for arguments of the types of ``args`` (compiled or loaded from the cache),
    callable without Numba's dispatch.

    The dispatcher types every argument on each call and then picks the overload: 0.2 us of a single env's
    step of about 2 us. The envs call their kernels with arrays they own, whose types never change, so they
    resolve the overload once. Call the result only with arguments of exactly these types: it does not check.
    """
    return kernel.compile(tuple(numba.typeof(a) for a in args))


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
    vehicle: np.ndarray,
    options: np.ndarray,
    target: np.ndarray,
    h: float,
    substeps: int,
    weights: np.ndarray,
    limits: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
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
        vehicle: ``(N, W)`` vehicle rows (``V_*`` columns: the episode's packed model first), updated in place.
        options: the packed realism options (``O_*`` columns of :mod:`quadcopter_env.realism`).
        target: ``(N, 3)`` target positions (m, frame N).
        h: RK4 step (s); ``substeps * h`` is the control period.
        weights: reward weights, :data:`~quadcopter_env.tasks.REWARD_TERMS` order.
        limits: :meth:`~quadcopter_env.tasks.HoverTask.limits`.
        next_double, rng_states: the C interface of the vehicles' generators (one state address each).
        obs, terms, reward, termination, omega: outputs, ``(N, obs_size)``, ``(N, K)``, ``(N,)``, the
            termination code ``(N,)`` (0 while flying, :data:`~quadcopter_env.tasks.TERMINATION_REASONS`)
            and the motor speeds at the end of the period ``(N, 4)`` (rad/s).
    """
    for i in range(x.shape[0]):
        step_vehicle_s(
            i, x, action, vehicle, options, target, h, substeps, weights, limits, next_double, rng_states, obs,
            terms, reward, termination, omega,
        )  # fmt: skip


_NUM_TERMS = len(REWARD_TERMS)
#: Columns of the single env's packed constants (:func:`single_constants`): RK4 step (s), substeps, target
#: (m, N), termination limits, reward weights, the realism options (``O_*`` columns), the start ranges
#: (:meth:`~quadcopter_env.tasks.HoverTask.start_ranges`, 4 x 3), the nominal model (``P_*`` columns).
S_H, S_SUBSTEPS, S_TARGET, S_LIMITS, S_WEIGHTS = 0, 1, 2, 5, 10
S_OPTIONS = S_WEIGHTS + _NUM_TERMS
S_RANGES = S_OPTIONS + OPTIONS_SIZE
S_PARAMS = S_RANGES + 12
#: Columns of the single env's work row: the clipped action, the weighted reward terms, the reward, the
#: applied motor speeds (rad/s), the termination code, 12 uniform draws of a start state, the episode's step
#: count and its step budget (set by the env).
W_ACTION, W_TERMS = 0, 4
W_REWARD = W_TERMS + _NUM_TERMS
W_OMEGA = W_REWARD + 1
W_CODE = W_OMEGA + 4
W_UNIFORM = W_CODE + 1
W_STEPS = W_UNIFORM + 12
W_MAX_STEPS = W_STEPS + 1
WORK_SIZE = W_MAX_STEPS + 1


def single_constants(
    h: float,
    substeps: int,
    target: np.ndarray,
    limits: np.ndarray,
    weights: np.ndarray,
    options: np.ndarray,
    start_ranges: np.ndarray,
    params: np.ndarray,
) -> np.ndarray:
    """The single env's read-only kernel inputs as one float64 row (``S_*`` columns)."""
    parts = [[h, substeps], target, limits, weights, options, np.ravel(start_ranges), np.ravel(params)]
    return np.concatenate(parts).astype(np.float64)


# The single env's step kernel returns its scalars as one flat tuple, which Numba boxes in one go: the
# termination code, whether the step budget ran out, the reward, then the weighted reward terms in
# REWARD_TERMS order.
assert _NUM_TERMS == 8, "_single_result spells out one tuple entry per reward term"


@njit(cache=True, inline="always")
def _single_result(code: int, truncated: bool, work: np.ndarray) -> tuple[Any, ...]:  # int, bool, 9 floats
    t = work[W_TERMS:W_REWARD]
    return code, truncated, work[W_REWARD], t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7]


@njit(cache=True, inline="always")
def _write_single_info(x: np.ndarray, omega: np.ndarray, state_out: np.ndarray, omega_out: np.ndarray) -> None:
    for j in range(13):
        state_out[j] = x[0, j]
    for j in range(4):
        omega_out[j] = omega[j]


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
    """Begin the single env's episode (:func:`begin_episode_s`): the arguments are those of
    :func:`single_step_kernel`.

    With ``draw``, first draw the start state into ``x`` from the generator, as
    :meth:`~quadcopter_env.tasks.HoverTask.sample_start` does (``rng.uniform(-1, 1, 12)`` is ``-1 + 2 *
    next_double()`` each, bit for bit); else ``x`` holds it already. Zeroes the reward terms, sets the motor
    speeds to the hover speed and the step count to 0, and writes the observation, state and motor speeds as
    a step does.
    """
    target = constants[None, S_TARGET : S_TARGET + 3]
    if draw:
        u = work[W_UNIFORM : W_UNIFORM + 12]
        for j in range(12):
            u[j] = -1.0 + 2.0 * next_double_s(next_double, rng_states[0])
        start_state_s(u, target[0], constants[S_RANGES:S_PARAMS].reshape((4, 3)), x[0])
    params = constants[None, S_PARAMS : S_PARAMS + _NUM_COLUMNS]
    begin_episode_s(
        0, x, params, vehicle, constants[S_OPTIONS:S_RANGES], target, next_double, rng_states,
        obs[None, :],
    )  # fmt: skip
    for j in range(_NUM_TERMS):
        work[W_TERMS + j] = 0.0
    for j in range(4):
        work[W_OMEGA + j] = vehicle[0, V_MOTOR + j]
    work[W_STEPS] = 0.0
    _write_single_info(x, work[W_OMEGA:W_CODE], state_out, omega_out)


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
) -> tuple[int, float, tuple[float, ...]]:
    """:func:`step_kernel` of one vehicle with its inputs packed into few arguments (each one is unboxed on
    every call), called through :func:`compiled_entry`.

    Args:
        action: the caller's action, a 1-d float32 or float64 array of any strides, not modified.
        x, vehicle: ``(1, 13)`` state and ``(1, W)`` vehicle row, updated in place.
        constants: :func:`single_constants`.
        work: ``(WORK_SIZE,)`` float64 (``W_*`` columns), written.
        next_double, rng_states: the C interface of the env's generator.
        obs: ``(obs_size,)`` float32, written: the observation.
        state_out, omega_out: ``(13,)`` and ``(4,)`` float64, written: the state after the step and the motor
            speeds (rad/s).

    Returns ``(code, truncated, reward, *terms)``: the termination code (0 while flying), whether the
    episode's step budget ran out (its steps count in ``work``), the reward and the 8 weighted reward terms
    (REWARD_TERMS order); with nothing changed, the code is -2 if the action does not hold 4 numbers, -1 if
    one is not finite.
    """
    if action.shape[0] != 4:
        return _single_result(-2, False, work)
    for j in range(4):
        if not np.isfinite(action[j]):
            return _single_result(-1, False, work)
    for j in range(4):
        work[W_ACTION + j] = action[j]
    # (1, k) views by indexing with None: a reshape calls one of Numba's helper functions, each time.
    target = constants[None, S_TARGET : S_TARGET + 3]
    step_vehicle_s(
        0, x, work[None, W_ACTION : W_ACTION + 4], vehicle, constants[S_OPTIONS:S_RANGES], target,
        constants[S_H], int(constants[S_SUBSTEPS]), constants[S_WEIGHTS:S_OPTIONS], constants[S_LIMITS:S_WEIGHTS],
        next_double, rng_states, obs[None, :], work[None, W_TERMS:W_REWARD],
        work[W_REWARD:W_OMEGA], work[W_CODE:W_UNIFORM], work[None, W_OMEGA:W_CODE],
    )  # fmt: skip
    _write_single_info(x, work[W_OMEGA:W_CODE], state_out, omega_out)
    work[W_STEPS] += 1.0
    return _single_result(int(work[W_CODE]), work[W_STEPS] >= work[W_MAX_STEPS], work)


@njit(cache=True)
def observe_kernel(x: np.ndarray, target: np.ndarray, obs: np.ndarray) -> None:
    """Euler observations ``(N, 12)`` of states ``(N, 13)``; the same function the step uses."""
    for i in range(x.shape[0]):
        observe_s(x[i], target[i], obs[i])


@njit(cache=True)
def begin_episode_kernel(
    rows: np.ndarray,
    x: np.ndarray,
    params: np.ndarray,
    vehicle: np.ndarray,
    options: np.ndarray,
    target: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
    obs: np.ndarray,
) -> None:
    """:func:`begin_episode_s` for the vehicles ``rows`` (int indices) whose start states are set."""
    for r in range(rows.shape[0]):
        begin_episode_s(rows[r], x, params, vehicle, options, target, next_double, rng_states, obs)


# ----------------------------------------------------------------------------------------------------
# The vector env: N vehicles with step counters and autoreset.


class VectorModel(NamedTuple):
    """The read-only arrays of N vehicles that the vector kernels take (built once per env)."""

    params: np.ndarray  #: (N, C) nominal packed QuadParams rows (the start of each episode's model)
    options: np.ndarray  #: packed realism options (O_* columns)
    target: np.ndarray  #: (N, 3) target positions (m, N)
    weights: np.ndarray  #: reward weights, REWARD_TERMS order
    limits: np.ndarray  #: HoverTask.limits()
    start_ranges: np.ndarray  #: (4, 3) HoverTask.start_ranges()


class VectorState(NamedTuple):
    """The mutable simulation state of N vehicles, updated in place by the vector kernels."""

    x: np.ndarray  #: (N, 13) float64 states
    steps: np.ndarray  #: (N,) int64 control steps since the episode began
    uniform: np.ndarray  #: (N, 12) float64 work rows for the start-state draws
    vehicle: np.ndarray  #: (N, W) float64 vehicle rows (V_* columns: episode model, motors, buffers)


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
        u[j] = -1.0 + 2.0 * next_double_s(next_double, rng_states[i])  # rng.uniform(-1.0, 1.0), bit for bit
    start_state_s(u, target[i], start_ranges, x[i])
    steps[i] = 0


@njit(cache=True)
def draw_start_kernel(
    params: np.ndarray,
    options: np.ndarray,
    target: np.ndarray,
    weights: np.ndarray,
    limits: np.ndarray,
    start_ranges: np.ndarray,
    x: np.ndarray,
    steps: np.ndarray,
    uniform: np.ndarray,
    vehicle: np.ndarray,
    rows: np.ndarray,
    next_double: Any,
    rng_states: np.ndarray,
    obs: np.ndarray,
) -> None:
    """Start new episodes of the vehicles ``rows`` (int indices): draw their start states from their
    generators, zero their counters, begin their episodes (:func:`begin_episode_s`), observe into ``obs``.

    Called as ``draw_start_kernel(*model, *state, rows, next_double, rng_states, obs)``.
    """
    for r in range(rows.shape[0]):
        draw_start_s(rows[r], x, steps, uniform, target, start_ranges, next_double, rng_states)
        begin_episode_s(rows[r], x, params, vehicle, options, target, next_double, rng_states, obs)


def _make_vector_step_kernel(parallel: bool) -> Any:
    """Compile the vector step over ``range`` (serial) or ``prange`` (parallel); one body for both.

    The arguments are flat, since named tuples cost about 1 us each to unbox per call; the body sits in the
    loop itself, since behind an inlined per-vehicle function taking named tuples it measured 40% slower.
    """
    loop = prange if parallel else range

    @_kernel(parallel=parallel)
    def vector_step(
        actions: np.ndarray,
        params: np.ndarray,
        options: np.ndarray,
        target: np.ndarray,
        weights: np.ndarray,
        limits: np.ndarray,
        start_ranges: np.ndarray,
        x: np.ndarray,
        steps: np.ndarray,
        uniform: np.ndarray,
        vehicle: np.ndarray,
        action: np.ndarray,
        h: float,
        substeps: int,
        max_steps: int,
        same_step: bool,
        next_step: bool,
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
        ended_rows: np.ndarray,
        ended_mask: np.ndarray,
    ) -> int:
        for i in range(action.shape[0]):
            for j in range(4):
                a = actions[i, j]
                if not np.isfinite(a):
                    return -1 - i  # before any vehicle moves (``action`` is scratch)
                action[i, j] = a
        for i in loop(action.shape[0]):
            reset = reset_first[i]
            if not reset:
                step_vehicle_s(
                    i, x, action, vehicle, options, target, h, substeps, weights, limits, next_double, rng_states,
                    obs, terms, reward, termination, omega,
                )  # fmt: skip
                steps[i] += 1
                terminated[i] = termination[i] != 0
                truncated[i] = steps[i] >= max_steps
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
                draw_start_s(i, x, steps, uniform, target, start_ranges, next_double, rng_states)
                begin_episode_s(i, x, params, vehicle, options, target, next_double, rng_states, obs)
                for j in range(terms.shape[1]):
                    terms[i, j] = 0.0
                for j in range(4):
                    omega[i, j] = vehicle[i, V_MOTOR + j]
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
#: Called as ``vector_step_kernel(actions, *model, *state, action, h, substeps, max_steps, same_step, next_step,
#: reset_first, next_double, rng_states, *out, *final, ended_rows, ended_mask)`` with a :class:`VectorModel`,
#: a :class:`VectorState` (updated in place), a :class:`VectorStepOut` and a :class:`VectorFinal` of
#: ``(N, ...)`` buffers:
#:
#: - ``actions``: ``(N, 4)`` the caller's actions (float32 or float64, any strides), not modified;
#: - ``action``: ``(N, 4)`` float64, written: the actions, then clipped to [-1, 1];
#: - ``h``, ``substeps``: RK4 step (s) and steps per control period;
#: - ``max_steps``: the step budget; an episode is truncated on its ``max_steps``-th step;
#: - ``same_step``: reset an ended episode within the step that ended it (its ``final`` rows keep the end);
#: - ``next_step``: next-step autoreset: flag each ended episode in ``reset_first`` for the next call;
#: - ``reset_first``: ``(N,)`` bool, vehicles to reset instead of step (next-step autoreset), rewritten;
#: - ``next_double``, ``rng_states``: the C interface of the sub-envs' generators (one state address each).
#:
#: - ``ended_rows``: ``(N,)`` int64, written: the indices of the sub-envs whose episode ended, ascending;
#: - ``ended_mask``: ``(N,)`` bool, written: which sub-envs' episode ended.
#:
#: Every row of ``out`` is written; of ``final``, only the rows of episodes that ended. Returns how many
#: episodes ended on this step (none are counted for the sub-envs that only reset), or ``-1 - i`` with
#: nothing changed if sub-env ``i`` is the first whose action is not finite.
vector_step_kernel = _make_vector_step_kernel(parallel=False)
#: :data:`vector_step_kernel` with the vehicles spread over Numba's threads; the same results bit for bit.
vector_step_kernel_parallel = _make_vector_step_kernel(parallel=True)
