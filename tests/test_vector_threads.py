"""parallel=True: the threaded kernel gives the serial results bit for bit, and runs only where it pays."""

from __future__ import annotations

import os
import subprocess
import sys

import numba
import pytest
from test_vector_env import assert_same
from vector_helpers import SHORT, wild_actions

from quadcopter_env.envs import vector_env
from quadcopter_env.envs.vector_env import PARALLEL_MIN_VEHICLES_PER_THREAD, FasterKernel, QuadcopterVectorEnv


def test_parallel_kernel_equals_the_serial_one(monkeypatch):
    n = 64
    if numba.get_num_threads() < 2:
        pytest.skip("Numba has one thread here: parallel=True always steps with the serial kernel")
    monkeypatch.setattr(vector_env, "PARALLEL_MIN_VEHICLES_PER_THREAD", 8)  # let 64 vehicles take the threads
    serial = QuadcopterVectorEnv(n, **SHORT)
    threaded = QuadcopterVectorEnv(n, parallel=True, **SHORT)
    threaded._kernels = FasterKernel(candidates=(1,))
    assert serial._kernels is None
    assert_same(serial.reset(seed=1), threaded.reset(seed=1))
    for actions in wild_actions(60, n=n, seed=2):
        assert_same(serial.step(actions), threaded.step(actions))
    assert threaded._kernels.calls == [0, 60]


def test_parallel_switching_kernels_equals_serial(monkeypatch):
    n = 64
    monkeypatch.setattr(vector_env, "PARALLEL_MIN_VEHICLES_PER_THREAD", 8)
    monkeypatch.setattr(FasterKernel, "RETRY_FIRST", 10**9)  # no trials: the test picks the kernel
    serial, parallel = QuadcopterVectorEnv(n, **SHORT), QuadcopterVectorEnv(n, parallel=True, **SHORT)
    if parallel._kernels is None:
        pytest.skip("Numba has one thread here: parallel=True always steps with the serial kernel")
    assert_same(serial.reset(seed=1), parallel.reset(seed=1))
    for k, actions in enumerate(wild_actions(60, n=n, seed=2)):
        parallel._kernels.current = (k // 3) % 2  # switch every 3 steps, mid-episode
        assert_same(serial.step(actions), parallel.step(actions))
    assert parallel._kernels.calls == [30, 30]


def test_parallel_uses_threads_only_for_batches_that_pay_for_them():
    threads = numba.get_num_threads()
    smallest = PARALLEL_MIN_VEHICLES_PER_THREAD * threads
    assert QuadcopterVectorEnv(smallest - 1, parallel=True)._kernels is None
    assert (QuadcopterVectorEnv(smallest, parallel=True)._kernels is not None) == (threads > 1)
    assert QuadcopterVectorEnv(smallest, parallel=False)._kernels is None


def steps_taken(choice: FasterKernel, seconds: tuple[float, float], steps: int) -> list[int]:
    """Which kernel ``choice`` steps with over ``steps`` steps when they take ``seconds`` each."""
    taken = []
    for _ in range(steps):
        kernel = choice.next()
        index = FasterKernel.KERNELS.index(kernel)
        taken.append(index)
        choice.record(seconds[index])
    return taken


def test_faster_kernel_keeps_the_faster_and_backs_off_from_the_slower():
    # Threads 4x slower: serial stays; the trials get rarer (waits 4, 8, ..., 1024, 1024): 10 in 4000 steps.
    taken = steps_taken(FasterKernel(), (1.0, 4.0), 4000)
    assert taken[0] == 0 and sum(taken) == 10
    # Threads 2x faster: the first trial wins and they stay, retrying serial with the same back-off.
    taken = steps_taken(FasterKernel(), (2.0, 1.0), 4000)
    assert taken[:3] == [0, 0, 0] and taken[3] == 1 and taken.count(0) == 3 + 10
    # The load changes: the choice follows.
    choice = FasterKernel()
    steps_taken(choice, (1.0, 4.0), 500)
    assert choice.current == 0
    steps_taken(choice, (4.0, 1.0), 2000)
    assert choice.current == 1
    # One forced kernel is always used.
    assert set(steps_taken(FasterKernel(candidates=(1,)), (1.0, 4.0), 50)) == {1}


# A fresh process each: Numba starts its threads once per process, and these check what it started them with.
THREADS_PROBE = """
import sys, os
if sys.argv[1] == "torch":
    import torch
    torch.ones(64, 64) @ torch.ones(64, 64)
import numba, numpy as np
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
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
