"""Compile every Quadcopter-v0 kernel now (or load it from Numba's cache), so the first ``gym.make`` is fast.

    python -m quadcopter_env.first_use     # prints the seconds each env kind took

``make setup`` (the first step of ``make train`` and ``make test``) runs it.
"""

from __future__ import annotations

from quadcopter_env._first_use import compile_kernels


def main() -> None:
    for kind, seconds in compile_kernels().items():
        print(f"Quadcopter-v0 kernels of the {kind}: ready in {seconds:.1f} s")


if __name__ == "__main__":
    main()
