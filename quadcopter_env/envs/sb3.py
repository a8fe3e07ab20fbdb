"""Stable-Baselines3 ``VecEnv`` over :class:`~quadcopter_env.envs.vector_env.QuadcopterVectorEnv`.

SB3 cannot take a Gymnasium vector env, so this adapter speaks SB3's protocol directly over the native
batch, with no Python loop over sub-envs except building the ``infos`` list SB3 requires::

    from quadcopter_env.envs.sb3 import make_sb3_vec_env
    from stable_baselines3 import PPO

    env = make_sb3_vec_env(num_envs=256, seed=0)           # env keywords as for gym.make("Quadcopter-v0")
    model = PPO("MlpPolicy", env).learn(100_000)

It works under ``VecNormalize``, ``VecMonitor`` and the other ``VecEnvWrapper`` classes. This module imports
SB3; ``import quadcopter_env`` does not.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn
except ImportError as err:  # pragma: no cover - depends on the installed extras
    raise ImportError("quadcopter_env.envs.sb3 needs Stable-Baselines3: pip install 'quadcopter_env[train]'") from err

from gymnasium.vector import AutoresetMode

from quadcopter_env.envs.vector_env import QuadcopterVectorEnv


class QuadcopterSB3VecEnv(VecEnv):
    """SB3's ``VecEnv`` protocol over one :class:`QuadcopterVectorEnv` (same-step autoreset).

    ``QuadcopterSB3VecEnv(num_envs, seed, **env_kwargs)`` builds the vector env from the keywords of
    ``gym.make("Quadcopter-v0")`` (plus ``parallel``); :meth:`from_vector_env` wraps an existing one.

    ``step`` returns observations ``(N, 12)`` float32, rewards ``(N,)`` float32, dones ``(N,)`` and a list of N
    info dicts. A sub-env whose episode ended has ``infos[i]["terminal_observation"]`` (its last observation,
    shape ``(12,)``, the returned observation being the next episode's first), ``"TimeLimit.truncated"``
    (True only when time ran out without a crash, so SB3 bootstraps exactly those) and ``"termination"``
    (the reason, ``""`` for a time-out). The other entries are empty dicts reused from step to step (N new
    ones each step would be a noticeable part of a large batch's step: docs/performance.md); treat them as
    read-only. Per-term rewards, states and motor speeds are left out, as they would cost a dict per sub-env
    per step: step a :class:`QuadcopterVectorEnv` itself for them.

    The sub-envs are rows of one object, so ``get_attr`` returns the vector env's attribute for every
    index (tuples of one value per sub-env, such as ``np_random``, are split); ``set_attr`` and
    ``env_method`` act on the vector env once, for all sub-envs.
    """

    def __init__(self, num_envs: int, seed: int | None = None, **env_kwargs: Any) -> None:
        # SB3's protocol resets an ended episode within the step that ended it (the vector env's default is
        # Gymnasium's next-step mode).
        env_kwargs.setdefault("autoreset_mode", AutoresetMode.SAME_STEP)
        self._init(QuadcopterVectorEnv(num_envs, **env_kwargs), seed)

    @classmethod
    def from_vector_env(cls, vector_env: QuadcopterVectorEnv, seed: int | None = None) -> QuadcopterSB3VecEnv:
        """Wrap an existing vector env; it must use same-step autoreset (SB3's protocol)."""
        self = cls.__new__(cls)
        self._init(vector_env, seed)
        return self

    def _init(self, vector_env: QuadcopterVectorEnv, seed: int | None) -> None:
        if not isinstance(vector_env, QuadcopterVectorEnv):
            raise TypeError(f"expected a QuadcopterVectorEnv (unwrapped), got {type(vector_env).__name__}")
        if vector_env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(
                f"SB3 resets in the step that ends an episode: create the vector env with "
                f"autoreset_mode=AutoresetMode.SAME_STEP, not {vector_env.autoreset_mode}"
            )
        self.vector_env = vector_env
        super().__init__(vector_env.num_envs, vector_env.single_observation_space, vector_env.single_action_space)
        self.metadata = {**self.metadata, "autoreset_mode": AutoresetMode.SAME_STEP}
        self._actions: np.ndarray | None = None
        self._idle_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if seed is not None:
            self.seed(seed)

    # ------------------------------------------------------------------------------------------------
    # Stepping

    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options else {}
        if any(o != options for o in self._options):
            raise ValueError("set_options: every sub-env of the vector env takes the same reset options")
        obs, _ = self.vector_env.reset(seed=seeds, options=options or None)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async(actions)")
        out, rows, final = self.vector_env.step_arrays(self._actions)
        self._actions = None
        dones = out.terminated | out.truncated
        infos = self._idle_infos.copy()
        reasons = self.vector_env.settings.task_component.TERMINATION_REASONS
        for r, i in enumerate(rows.tolist()):
            infos[i] = {
                "terminal_observation": final.obs[r],
                "TimeLimit.truncated": bool(out.truncated[i] and not out.terminated[i]),
                "termination": reasons[final.termination[r]],
            }
        return out.obs, out.reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.vector_env.close()

    # ------------------------------------------------------------------------------------------------
    # Attributes and methods

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        value = getattr(self.vector_env, attr_name)
        rows = list(self._get_indices(indices))
        if isinstance(value, tuple) and len(value) == self.num_envs:
            return [value[i] for i in rows]
        return [value for _ in rows]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._require_all(indices, "set_attr")
        setattr(self.vector_env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        rows = self._require_all(indices, "env_method")
        result = getattr(self.vector_env, method_name)(*method_args, **method_kwargs)
        return [result for _ in rows]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        # The sub-envs are rows of the vector env, never gymnasium.Env objects inside wrappers.
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]

    def _require_all(self, indices: VecEnvIndices, what: str) -> list[int]:
        rows = list(self._get_indices(indices))
        if sorted(rows) != list(range(self.num_envs)):
            raise ValueError(
                f"{what} acts on the one vector env behind all {self.num_envs} sub-envs: "
                f"call it with indices=None, not {indices!r}"
            )
        return rows


def make_sb3_vec_env(num_envs: int, seed: int | None = None, **env_kwargs: Any) -> QuadcopterSB3VecEnv:
    """An SB3 ``VecEnv`` of ``num_envs`` Quadcopter-v0 sub-envs (keywords as for ``gym.make``), seeded
    ``seed, seed + 1, ...`` at the first reset."""
    return QuadcopterSB3VecEnv(num_envs, seed, **env_kwargs)
