"""The draws that begin a vehicle's episode and the gust that moves within it (model.md section 11).

Compiled functions of one vehicle row ``v`` (:data:`~quadcopter_env.layout.VEHICLE` columns) and the
env-wide options row (``O_*``), drawing from the vehicle's generator (:mod:`quadcopter_env.sim.draws`). Draw
order (the same in every env): the model's quantities in RANDOMIZABLE order, the constant force and torque,
the gust; the measurement noise follows in :mod:`quadcopter_env.sim.sensing`.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from quadcopter_env.layout import (
    O_DISTURB,
    O_FORCE_SIGMA,
    O_GUST_DECAY,
    O_GUST_DRIVE,
    O_GUST_SIGMA,
    O_RANGES,
    O_TORQUE_SIGMA,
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
    PARAMS,
    RANDOMIZABLE,
    V_DIST,
    V_DIST_CONST,
    V_GUST,
    V_OMEGA_HOVER,
)
from quadcopter_env.sim.draws import gauss_pair_s, next_double_s

_NUM_COLUMNS = PARAMS.size
_NUM_RANDOMIZABLE = len(RANDOMIZABLE)


@njit(cache=True, inline="always")
def _uniform_in_s(options: np.ndarray, j: int, next_double: Any, rng_state: Any) -> float:
    lo, hi = options[O_RANGES + 2 * j], options[O_RANGES + 2 * j + 1]
    return lo + (hi - lo) * next_double_s(next_double, rng_state)


@njit(cache=True, _nrt=False)
def draw_model_s(p: np.ndarray, v: np.ndarray, options: np.ndarray, next_double: Any, rng_state: Any) -> None:
    """Draw the episode's model into ``v`` from the nominal row ``p`` (``randomize``), with its hover speed."""
    for j in range(_NUM_COLUMNS):
        v[j] = p[j]
    scale, twr = 1.0, 0.0
    for j in range(_NUM_RANDOMIZABLE):
        if not math.isnan(options[O_RANGES + 2 * j]):
            value = _uniform_in_s(options, j, next_double, rng_state)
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
    v[V_OMEGA_HOVER] = 0.5 * math.sqrt(v[P_MASS] * v[P_G] / v[P_K])


@njit(cache=True, _nrt=False)
def draw_disturbance_s(v: np.ndarray, options: np.ndarray, next_double: Any, rng_state: Any) -> None:
    """Draw the episode's constant force and torque and the gust's start (its stationary distribution)."""
    if options[O_DISTURB] == 0.0:
        return
    sf, st, sg = options[O_FORCE_SIGMA], options[O_TORQUE_SIGMA], options[O_GUST_SIGMA]
    z0, z1 = gauss_pair_s(next_double, rng_state)
    z2, z3 = gauss_pair_s(next_double, rng_state)
    z4, z5 = gauss_pair_s(next_double, rng_state)
    v[V_DIST_CONST], v[V_DIST_CONST + 1], v[V_DIST_CONST + 2] = sf * z0, sf * z1, sf * z2
    v[V_DIST_CONST + 3], v[V_DIST_CONST + 4], v[V_DIST_CONST + 5] = st * z3, st * z4, st * z5
    g0 = g1 = g2 = 0.0
    if sg > 0.0:
        g0, g1 = gauss_pair_s(next_double, rng_state)
        g2, _ = gauss_pair_s(next_double, rng_state)
    v[V_GUST], v[V_GUST + 1], v[V_GUST + 2] = sg * g0, sg * g1, sg * g2
    for j in range(6):
        v[V_DIST + j] = v[V_DIST_CONST + j] + (v[V_GUST + j] if j < 3 else 0.0)


@njit(cache=True, inline="always")
def gust_step_s(v: np.ndarray, options: np.ndarray, next_double: Any, rng_state: Any) -> None:
    """Move the gust by one control period (the exact discretisation of its OU process, held over it)."""
    if options[O_DISTURB] == 0.0 or options[O_GUST_SIGMA] <= 0.0:
        return
    z0, z1 = gauss_pair_s(next_double, rng_state)
    z2, _ = gauss_pair_s(next_double, rng_state)
    decay, drive = options[O_GUST_DECAY], options[O_GUST_DRIVE]
    v[V_GUST] = v[V_GUST] * decay + drive * z0
    v[V_GUST + 1] = v[V_GUST + 1] * decay + drive * z1
    v[V_GUST + 2] = v[V_GUST + 2] * decay + drive * z2
    for j in range(3):
        v[V_DIST + j] = v[V_DIST_CONST + j] + v[V_GUST + j]
