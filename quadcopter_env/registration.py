"""Every ``gymnasium.register`` call of the package, in one place (run on ``import quadcopter_env``)."""

from __future__ import annotations

import gymnasium as gym

ENV_IDS: tuple[str, ...] = ("Quadcopter-v0",)


def register_envs() -> None:
    """Register ``Quadcopter-v0`` with both entry points; calling it again changes nothing."""
    if "Quadcopter-v0" in gym.registry:
        return
    gym.register(
        id="Quadcopter-v0",
        entry_point="quadcopter_env.env:QuadcopterEnv",
        vector_entry_point="quadcopter_env.vector_env:QuadcopterVectorEnv",
        # The env truncates itself after episode_seconds, so it needs no TimeLimit wrapper.
        max_episode_steps=None,
    )
