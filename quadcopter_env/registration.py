"""Every registration of the package, in one place: the env ids (run on ``import quadcopter_env``) and the
tasks the ``task`` keyword names."""

from __future__ import annotations

import types

import gymnasium as gym

ENV_IDS: tuple[str, ...] = ("Quadcopter-v0",)

#: The tasks by the name the env's ``task`` keyword takes: modules with the compiled task interface
#: (:mod:`quadcopter_env.tasks`; docs/extending.md).
TASKS: dict[str, types.ModuleType] = {}


def register_task(name: str, module: types.ModuleType) -> None:
    """Make the task ``module`` (its ``SETTINGS``, ``WEIGHTS`` and compiled interface) ``task=name``."""
    missing = [attr for attr in _TASK_INTERFACE if not hasattr(module, attr)]
    if missing:
        raise ValueError(f"task module {module.__name__} lacks {', '.join(missing)} (see docs/extending.md)")
    TASKS[name] = module


_TASK_INTERFACE = (
    "NAME", "SETTINGS", "WEIGHTS", "REWARD_TERMS", "NUM_TERMS", "TERMINATION_REASONS", "ROW_SIZE", "STATE_SIZE",
    "OBSERVATION", "OBSERVATION_SIZE", "row", "initial_s", "reference_s", "observation_s", "terminal_s",
    "reward_terms_s",
)  # fmt: skip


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
