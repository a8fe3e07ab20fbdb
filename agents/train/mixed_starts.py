"""Training vehicles from two start distributions: one SB3 ``VecEnv`` over two native vector envs.

A config's ``mixed_starts`` moves a share of the ``n_envs`` training vehicles to other env keywords (the
thrown suite's starts, say) while the rest keep ``env``. The run's own env, its periodic and final
evaluation and its ``nominal`` suite stay ``env``::

    mixed_starts:
      share: 0.5                    # of n_envs, rounded; both parts keep at least one vehicle
      env: {start_body_rate_rad_s: 4.0, max_tilt_rad: 3.141592653589793}   # over env, for that share

=================  =============================================================================================
key                meaning
=================  =============================================================================================
``share``          fraction of the ``n_envs`` vehicles that fly ``env`` updated with ``mixed_starts.env``, in (0, 1)
``env``            env keywords over the run's ``env``; controller keywords (:func:`~agents.evaluate.suites.
                   controller_keywords`) and the task stay the run's, so both parts observe, act and are rewarded alike
=================  =============================================================================================

Sub-env ``i`` is seeded ``seed + i`` whichever part holds it, so a mixed run seeds its vehicles as an unmixed one.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvObs, VecEnvStepReturn

from agents.evaluate.suites import controller_keywords
from quadcopter_env.envs.env import EnvSettings
from quadcopter_env.envs.sb3 import QuadcopterSB3VecEnv, make_sb3_vec_env

KEYS = ("share", "env")


def check_mixed_starts(config: Mapping[str, Any], source: str = "config") -> None:
    """Refuse, in one line naming the key, a ``mixed_starts`` that is not a share and env keywords over ``env``."""
    if "mixed_starts" not in config:
        return
    mix = config["mixed_starts"]
    where = f"mixed_starts in {source}"
    if not isinstance(mix, Mapping) or set(mix) != set(KEYS):
        raise ValueError(f"{where} must be a mapping of exactly {', '.join(KEYS)}, got {mix!r}")
    share = mix["share"]
    if isinstance(share, bool) or not isinstance(share, (int, float)) or not 0 < share < 1:
        raise ValueError(f"mixed_starts.share in {source} must be a fraction of n_envs in (0, 1), got {share!r}")
    if not isinstance(mix["env"], Mapping) or not mix["env"]:
        raise ValueError(
            f"mixed_starts.env in {source} must be a non-empty mapping of env keywords, got {mix['env']!r}"
        )
    fixed = sorted(set(mix["env"]) & {*controller_keywords(), "task"})
    if fixed:
        raise ValueError(
            f"mixed_starts.env in {source} sets {', '.join(fixed)}, which both parts must share: set it in env instead"
        )
    sizes = part_sizes(config)
    if min(sizes) < 1:
        raise ValueError(f"mixed_starts.share in {source} leaves a part of the {config['n_envs']} envs empty: {sizes}")
    EnvSettings.from_kwargs(**part_env_kwargs(config)[1])


def part_sizes(config: Mapping[str, Any]) -> tuple[int, int]:
    """Vehicles of the run's own env and of the mixed-in starts."""
    n = int(config["n_envs"])
    mixed = round(n * float(config["mixed_starts"]["share"]))
    return n - mixed, mixed


def part_env_kwargs(config: Mapping[str, Any]) -> tuple[dict[str, Any], ...]:
    """The env keywords of each part: the run's ``env``, and (if mixed) it updated with ``mixed_starts.env``."""
    own = dict(config["env"])
    if "mixed_starts" not in config:
        return (own,)
    return own, {**own, **config["mixed_starts"]["env"]}


def make_training_vec_env(config: Mapping[str, Any], seed: int) -> VecEnv:
    """The training vehicles: one native vector env, or a :class:`ConcatVecEnv` of both parts."""
    if "mixed_starts" not in config:
        return make_sb3_vec_env(config["n_envs"], seed=seed, **config["env"])
    sizes = part_sizes(config)
    offsets = np.cumsum((0, *sizes[:-1]))
    parts = [
        make_sb3_vec_env(n, seed=seed + int(o), **kwargs)
        for n, o, kwargs in zip(sizes, offsets, part_env_kwargs(config), strict=True)
    ]
    return ConcatVecEnv(parts)


class ConcatVecEnv(VecEnv):
    """SB3's ``VecEnv`` over several :class:`QuadcopterSB3VecEnv` of one observation and action space, their
    sub-envs in order: actions are split between them and their results concatenated."""

    def __init__(self, parts: Sequence[QuadcopterSB3VecEnv]) -> None:
        first = parts[0]
        for part in parts[1:]:
            if part.observation_space != first.observation_space or part.action_space != first.action_space:
                raise ValueError("ConcatVecEnv: every part must have the same observation and action space")
        self.parts = list(parts)
        self._bounds = np.cumsum((0, *(p.num_envs for p in self.parts)))
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)
        self.metadata = first.metadata

    def _slices(self) -> list[slice]:
        return [slice(int(a), int(b)) for a, b in zip(self._bounds[:-1], self._bounds[1:], strict=True)]

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            return [None] * self.num_envs
        for part, s in zip(self.parts, self._slices(), strict=True):
            part.seed(seed + s.start)
        return [seed + i for i in range(self.num_envs)]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        for part in self.parts:
            part.set_options(options)

    def reset(self) -> VecEnvObs:
        return np.concatenate([part.reset() for part in self.parts])

    def step_async(self, actions: np.ndarray) -> None:
        for part, s in zip(self.parts, self._slices(), strict=True):
            part.step_async(actions[s])

    def step_wait(self) -> VecEnvStepReturn:
        results = [part.step_wait() for part in self.parts]
        obs, rewards, dones, infos = zip(*results, strict=True)
        return np.concatenate(obs), np.concatenate(rewards), np.concatenate(dones), [i for p in infos for i in p]

    def close(self) -> None:
        for part in self.parts:
            part.close()

    def _located(self, indices: VecEnvIndices) -> list[tuple[QuadcopterSB3VecEnv, int]]:
        rows = list(self._get_indices(indices))
        where = np.searchsorted(self._bounds, rows, side="right") - 1
        return [(self.parts[k], i - int(self._bounds[k])) for i, k in zip(rows, where, strict=True)]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [part.get_attr(attr_name, [i])[0] for part, i in self._located(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._require_all(indices, "set_attr")
        for part in self.parts:
            part.set_attr(attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any
    ) -> list[Any]:
        self._require_all(indices, "env_method")
        return [r for part in self.parts for r in part.env_method(method_name, *method_args, **method_kwargs)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [image for part in self.parts for image in part.get_images()]

    def _require_all(self, indices: VecEnvIndices, what: str) -> None:
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError(f"{what} acts on every part of the mixed training env: call it with indices=None")
