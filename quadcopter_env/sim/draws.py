"""Random draws inside the compiled step, from each sub-env's own ``np.random.Generator``.

The kernels draw through the bit generator's C interface (``bit_generator.ctypes``: ``next_double`` and
``state_address``, NumPy's documented route for Numba); they take the function's address as an integer
(:func:`next_double_address`). ``-1 + 2 * next_double()`` is exactly what ``rng.uniform(-1, 1)`` computes,
so the draws equal those of the generator's own methods, and its state advances as theirs would. Gaussians
come from Marsaglia's polar method on those doubles (:func:`gauss_pair_s`), the same numbers in every env.
"""

from __future__ import annotations

import ctypes
import math
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


def next_double_address(bit_generator: np.random.BitGenerator) -> int:
    """The address of ``bit_generator``'s C ``next_double`` function, as the kernels take it."""
    return ctypes.cast(bit_generator.ctypes.next_double, ctypes.c_void_p).value


@intrinsic
def _call_next_double(typingctx: Any, function: Any, state: Any) -> Any:
    """``next_double(state)`` through the C function at the integer address ``function``.

    The kernels take the address as an integer rather than the ``ctypes`` function object: Numba unboxes
    that object through Python (``ctypes.cast``) on every call, which costs more than a single env's step
    (docs/performance.md).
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
