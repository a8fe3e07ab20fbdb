"""parallel=True: the threaded kernel gives the serial results bit for bit, and runs only where it pays."""

from __future__ import annotations

import os
import subprocess
import sys

import numba
import pytest
from test_vector_env import assert_same
from vector_helpers import SHORT, wild_actions

from quadcopter_env import vector_env
from quadcopter_env.vector_env import PARALLEL_MIN_VEHICLES_PER_THREAD, QuadcopterVectorEnv


def test_parallel_kernel_equals_the_serial_one(monkeypatch):
    n = 64
    if numba.get_num_threads() < 2:
        pytest.skip("Numba has one thread here: parallel=True always steps with the serial kernel")
    monkeypatch.setattr(vector_env, "PARALLEL_MIN_VEHICLES_PER_THREAD", 8)  # let 64 vehicles take the threads
    serial = QuadcopterVectorEnv(n, **SHORT)
    parallel = QuadcopterVectorEnv(n, parallel=True, **SHORT)
    assert parallel._threaded and not serial._threaded
    assert_same(serial.reset(seed=1), parallel.reset(seed=1))
    for actions in wild_actions(60, n=n, seed=2):
        assert_same(serial.step(actions), parallel.step(actions))


def test_parallel_uses_threads_only_for_batches_that_pay_for_them():
    threads = numba.get_num_threads()
    smallest = PARALLEL_MIN_VEHICLES_PER_THREAD * threads
    assert not QuadcopterVectorEnv(smallest - 1, parallel=True)._threaded
    assert QuadcopterVectorEnv(smallest, parallel=True)._threaded == (threads > 1)
    assert not QuadcopterVectorEnv(smallest, parallel=False)._threaded


# A fresh process each: Numba starts its threads once per process, and these check what it started them with.
THREADS_PROBE = """
import sys, os
if sys.argv[1] == "torch":
    import torch
    torch.ones(64, 64) @ torch.ones(64, 64)
import numba, numpy as np
from quadcopter_env.vector_env import QuadcopterVectorEnv
env = QuadcopterVectorEnv(2048, parallel=True)
env.reset(seed=0)
env.step(np.zeros((2048, 4), dtype=np.float32))
print(numba.threading_layer(), os.environ.get("OMP_WAIT_POLICY"))
"""


def threads_started_with(first: str, **env: str) -> list[str]:
    environ = {k: v for k, v in os.environ.items() if not k.startswith(("OMP_", "NUMBA_THREADING"))}
    result = subprocess.run(
        [sys.executable, "-c", THREADS_PROBE, first], env={**environ, **env}, capture_output=True, text=True,
        timeout=300, check=True,
    )  # fmt: skip
    return result.stdout.split()


@pytest.mark.skipif(sys.platform != "linux", reason="the OpenMP runtime check reads /proc/self/maps")
def test_numba_threads_sleep_while_they_wait():
    assert threads_started_with("numpy") == ["omp", "passive"]
    # PyTorch's OpenMP runtime, loaded first, read OMP_WAIT_POLICY already: Numba's workqueue goes first.
    assert threads_started_with("torch") == ["workqueue", "None"]
    # A user's choice stands.
    assert threads_started_with("torch", OMP_WAIT_POLICY="active") == ["omp", "active"]
