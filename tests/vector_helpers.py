"""Shared inputs of the vector-env and SB3-adapter tests."""

from __future__ import annotations

import numpy as np

from quadcopter_env.physics.params import PRESETS
from quadcopter_env.tasks.hover import hover_action

CF = PRESETS["crazyflie"]
HOVER_ACTION = hover_action(CF.omega_hover, CF.omega_min, CF.omega_max)
N = 5
# Short episodes and wild actions: both crashes (terminated) and time-outs (truncated) within 120 steps.
SHORT = {"episode_seconds": 0.2}


def wild_actions(steps: int, n: int = N, seed: int = 0) -> list[np.ndarray]:
    """Seeded actions far around hover, float32 ``(n, 4)`` per step."""
    rng = np.random.default_rng(seed)
    return [(HOVER_ACTION + 0.7 * rng.uniform(-1, 1, (n, 4))).astype(np.float32) for _ in range(steps)]
