"""The throughput benchmark's C limit integrates the library's model: the states of dynamics.rk4_step, bit for
bit (it is built without floating-point contraction, so it rounds as the env does)."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from benchmarks.throughput import C_SOURCE, CLimit, build_c_library
from quadcopter_env import dynamics
from quadcopter_env.params import PRESETS


@pytest.fixture(scope="module")
def c_limit(tmp_path_factory) -> CLimit:
    library, how = build_c_library(C_SOURCE, tmp_path_factory.mktemp("c_limit"))
    if library is None:
        pytest.skip(f"C limit not built: {how}")
    return CLimit(ctypes.CDLL(str(library)), how)


@pytest.mark.parametrize("substeps", [1, 4])
def test_c_limit_steps_the_states_of_rk4_step(c_limit, substeps):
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
        x = dynamics.rk4_step(x, omega, p, 0.01, substeps)
        c_limit.run(x_c, omega, 0.01 / substeps, substeps, 1)
    assert np.abs(x).max() > 1.0  # the flights went somewhere
    np.testing.assert_array_equal(x_c, x)


def test_c_limit_holds_the_motor_speeds_over_several_steps(c_limit):
    p, n = PRESETS["crazyflie"], 5
    x = dynamics.make_state(p_N=(0.0, 0.0, 1.0), euler=np.full((n, 3), 0.1), w_C=np.full((n, 3), 0.5))
    omega = np.linspace(0.9, 1.1, 4 * n).reshape(n, 4) * p.omega_hover
    x_c = x.copy()
    c_limit.run(x_c, omega, 0.0025, 4, 30)
    for _ in range(30):
        x = dynamics.rk4_step(x, omega, p, 0.01, 4)
    np.testing.assert_array_equal(x_c, x)


def test_no_compiler_is_one_clear_sentence(monkeypatch, tmp_path):
    monkeypatch.setenv("CC", "")
    monkeypatch.setattr("shutil.which", lambda name: None)
    library, how = build_c_library(C_SOURCE, tmp_path)
    assert library is None and how.startswith("no C compiler found")
