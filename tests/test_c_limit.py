"""The throughput benchmark's C limit integrates the library's model: the states of dynamics.rk4_step, to rounding.

The two are different compilers' code (GCC's and Numba's LLVM), so the tests ask what holds on every CPU: the
same states to :data:`ATOL`. Bit-identity does not hold everywhere: even with ``-ffp-contract=off``, GCC 12's
vectorizer for ``-march=znver1`` (a first-generation AMD EPYC) pairs ``alpha_x - gyro * wy * wz`` and
``alpha_y + gyro * wx * wz`` into one ``vfmsubadd132pd``, which rounds once where the env rounds twice (1 ulp in
10 of 416 values after 40 steps); for ``haswell`` to ``sapphirerapids`` and ``znver2`` to ``znver4`` it emits no
fused instruction (``objdump -d``). A wrong constant differs by far more:
a thrust coefficient off by one part in 1e9 moves these states by about 2e-8 (tested).
"""

from __future__ import annotations

import ctypes
import dataclasses

import numpy as np
import pytest

from benchmarks.throughput import C_SOURCE, CLimit, build_c_library
from quadcopter_env.physics import dynamics
from quadcopter_env.physics.params import PRESETS

#: Absolute state difference (m, m/s, quaternion, rad/s) the C limit may have after 40 control periods. Fully
#: contracted into FMA (``--c-flags '-O3 -march=native'``) it measured 1.4e-14; rounding alone stays below that.
ATOL = 1e-12


@pytest.fixture(scope="module")
def c_limit(tmp_path_factory) -> CLimit:
    library, how = build_c_library(C_SOURCE, tmp_path_factory.mktemp("c_limit"))
    if library is None:
        pytest.skip(f"C limit not built: {how}")
    return CLimit(ctypes.CDLL(str(library)), how)


def _fly_both(c_limit: CLimit, substeps: int, params=PRESETS["crazyflie"]) -> tuple[np.ndarray, np.ndarray]:
    """40 control periods of 32 random flights: ``(dynamics.rk4_step's states under params, the C limit's)``."""
    p, rng, n = PRESETS["crazyflie"], np.random.default_rng(3), 32
    x = dynamics.make_state(
        p_N=rng.uniform(-1.0, 1.0, (n, 3)),
        v_N=rng.uniform(-1.0, 1.0, (n, 3)),
        euler=rng.uniform(-0.6, 0.6, (n, 3)),
        w_C=rng.uniform(-5.0, 5.0, (n, 3)),
    )
    x_c = x.copy()
    for _ in range(40):
        # Beyond both motor limits too: both sides clip.
        omega = rng.uniform(-0.1 * p.omega_max, 1.1 * p.omega_max, (n, 4))
        x = dynamics.rk4_step(x, omega, params, 0.01, substeps)
        c_limit.run(x_c, omega, 0.01 / substeps, substeps, 1)
    return x, x_c


@pytest.mark.parametrize("substeps", [1, 4])
def test_c_limit_steps_the_states_of_rk4_step(c_limit, substeps):
    x, x_c = _fly_both(c_limit, substeps)
    assert np.abs(x).max() > 1.0  # the flights went somewhere
    np.testing.assert_allclose(x_c, x, rtol=0, atol=ATOL)


def test_the_tolerance_tells_a_model_one_part_in_a_billion_off(c_limit):
    p = PRESETS["crazyflie"]
    x, x_c = _fly_both(c_limit, 4, dataclasses.replace(p, k_force=p.k_force * (1.0 + 1e-9)))
    assert np.abs(x - x_c).max() > 1e3 * ATOL


def test_c_limit_holds_the_motor_speeds_over_several_steps(c_limit):
    p, n = PRESETS["crazyflie"], 5
    x = dynamics.make_state(p_N=(0.0, 0.0, 1.0), euler=np.full((n, 3), 0.1), w_C=np.full((n, 3), 0.5))
    omega = np.linspace(0.9, 1.1, 4 * n).reshape(n, 4) * p.omega_hover
    x_c = x.copy()
    c_limit.run(x_c, omega, 0.0025, 4, 30)
    for _ in range(30):
        x = dynamics.rk4_step(x, omega, p, 0.01, 4)
    np.testing.assert_allclose(x_c, x, rtol=0, atol=ATOL)


def test_no_compiler_is_one_clear_sentence(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "")
    monkeypatch.setattr("shutil.which", lambda name: None)
    library, how = build_c_library(C_SOURCE, tmp_path)
    assert library is None and how.startswith("no C compiler found")
