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


class SingleEnvs:
    """``n`` single envs stepped beside a vector env, as its next-step autoreset steps its sub-envs: after an
    episode's end the next step only resets (``check`` compares every row with the vector env's)."""

    def __init__(self, n: int, **kwargs) -> None:
        import gymnasium as gym

        self.envs = [gym.make("Quadcopter-v0", **kwargs) for _ in range(n)]
        self.pending = [False] * n

    def reset(self, seed: int) -> np.ndarray:
        """Each env reset with ``seed + i``, as the vector env's ``reset(seed=seed)``; their observations."""
        return np.stack([env.reset(seed=seed + i)[0] for i, env in enumerate(self.envs)])

    def check(self, actions: np.ndarray, obs, reward, terminated, truncated, infos) -> list[str]:
        """Step each env (or reset it, after an end) and assert its row equals the vector env's step; the
        termination reasons of the episodes that ended."""
        reasons = []
        for i, env in enumerate(self.envs):
            if self.pending[i]:
                expected, self.pending[i] = env.reset()[0], False
                np.testing.assert_array_equal(obs[i], expected)
                continue
            o, r, te, tr, info = env.step(actions[i])
            np.testing.assert_array_equal(obs[i], o)
            assert (reward[i], terminated[i], truncated[i]) == (r, te, tr)
            if te:
                assert infos["termination"][i] == info["termination"]
                reasons.append(info["termination"])
            self.pending[i] = te or tr
        return reasons
