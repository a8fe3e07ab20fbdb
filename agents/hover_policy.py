"""The policy class of the training configs (``policy: HoverPolicy``) and the SB3 policy arguments of a config.

``HoverPolicy`` is built on first use (:func:`hover_policy_class`), so that importing this module does not import
torch; a saved model refers to it as ``agents.hover_policy.HoverPolicy``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from quadcopter_env.layout import ACTION_SIZE, action_history_slice

_HOVER_POLICY: type | None = None


def hover_policy_class() -> type:
    """The ``HoverPolicy`` class, built on first use so that importing this module does not import torch.

    It is reachable as ``agents.hover_policy.HoverPolicy`` (a module ``__getattr__``), which is the name saved
    models refer to.
    """
    global _HOVER_POLICY
    if _HOVER_POLICY is None:
        _HOVER_POLICY = _define_hover_policy()
    return _HOVER_POLICY


def __getattr__(name: str) -> Any:
    if name == "HoverPolicy":
        return hover_policy_class()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _define_hover_policy() -> type:
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    class HoverPolicy(ActorCriticPolicy):
        """SB3's MLP actor-critic with two changes for motor-speed actions.

        ``initial_action``: the action network's bias starts at this action (the hover action), so the first
        policy hovers on average instead of commanding mid-range speeds and falling or climbing away.

        ``shared_log_std``: one exploration std for all four motors. Thrust grows with omega^2, so noise of
        unequal size on opposite motors has a non-zero mean torque; the stochastic policy would learn to
        cancel it, and the deterministic policy, which has no noise, would then fly off target.

        ``residual_history`` K > 0 (the env's ``action_history``): the action mean is the mean of the K
        actions of the observation's action history (its last ``4 K`` entries) plus the network's output.
        The policy commands a change of its recent command, so the command a vehicle needs (a randomised
        thrust-to-weight, a constant force or torque) is held by the history instead of by a steady error;
        the network also sees the history's level, which it needs to damp (the motor speeds and the
        acceleration are not observed), so the integral action is not pure: the rest point's error depends
        a little on the command. The action bias starts at zero (the env fills the history with the
        episode's hover action).
        """

        def __init__(
            self,
            *args: Any,
            initial_action: float | Sequence[float] | None = None,
            shared_log_std: bool = True,
            residual_history: int = 0,
            **kwargs: Any,
        ) -> None:
            self.initial_action = initial_action
            self.shared_log_std = shared_log_std
            self.residual_history = int(residual_history)
            super().__init__(*args, **kwargs)

        def _build(self, lr_schedule: Callable[[float], float]) -> None:
            super()._build(lr_schedule)
            if self.shared_log_std:
                self.log_std = torch.nn.Parameter(torch.full((1,), float(self.log_std_init)))
            if self.initial_action is not None:
                bias = self.action_net.bias
                with torch.no_grad():
                    bias.copy_(torch.as_tensor(np.broadcast_to(self.initial_action, bias.shape).copy()))
            # The parameters changed after super()._build made the optimizer: make it again.
            self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)

        def _get_constructor_parameters(self) -> dict[str, Any]:
            data = super()._get_constructor_parameters()
            data.update(initial_action=self.initial_action, shared_log_std=self.shared_log_std)
            if self.residual_history:
                data.update(residual_history=self.residual_history)
            return data

        def history_mean(self, obs: torch.Tensor) -> torch.Tensor:
            """The mean ``(n, 4)`` of the action history, the last ``4 K`` entries of ``obs`` ``(n, obs_size)``."""
            k = self.residual_history
            history = obs[..., action_history_slice(obs.shape[-1], k)]
            return history.float().reshape(*obs.shape[:-1], k, ACTION_SIZE).mean(dim=-2)

        # SB3's paths to the action distribution; with residual_history each adds the history's mean.
        def forward(self, obs: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, ...]:
            if not self.residual_history:
                return super().forward(obs, deterministic)
            latent_pi, latent_vf = self._latents(self.extract_features(obs))
            distribution = self._distribution(latent_pi, self.history_mean(obs))
            actions = distribution.get_actions(deterministic=deterministic)
            log_prob = distribution.log_prob(actions)
            return actions.reshape((-1, *self.action_space.shape)), self.value_net(latent_vf), log_prob

        def evaluate_actions(self, obs: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, ...]:
            if not self.residual_history:
                return super().evaluate_actions(obs, actions)
            latent_pi, latent_vf = self._latents(self.extract_features(obs))
            distribution = self._distribution(latent_pi, self.history_mean(obs))
            return self.value_net(latent_vf), distribution.log_prob(actions), distribution.entropy()

        def get_distribution(self, obs: torch.Tensor) -> Any:
            if not self.residual_history:
                return super().get_distribution(obs)
            features = super(ActorCriticPolicy, self).extract_features(obs, self.pi_features_extractor)
            return self._distribution(self.mlp_extractor.forward_actor(features), self.history_mean(obs))

        def _distribution(self, latent_pi: torch.Tensor, base: torch.Tensor) -> Any:
            return self.action_dist.proba_distribution(self.action_net(latent_pi) + base, self.log_std)

        def _latents(self, features: Any) -> tuple[torch.Tensor, torch.Tensor]:
            if self.share_features_extractor:
                return self.mlp_extractor(features)
            pi_features, vf_features = features
            return self.mlp_extractor.forward_actor(pi_features), self.mlp_extractor.forward_critic(vf_features)

    HoverPolicy.__qualname__ = "HoverPolicy"  # pickled by reference as agents.hover_policy.HoverPolicy
    return HoverPolicy


def heading_frame_arguments(env_kwargs: Mapping[str, Any]) -> dict[str, Any]:
    """SB3's features-extractor arguments of ``policy_kwargs.heading_frame`` for the env's observation layout."""
    from agents.heading_frame import HeadingBlocks, heading_extractor_class
    from quadcopter_env.envs.env import EnvSettings

    blocks = HeadingBlocks.of(EnvSettings.from_kwargs(**env_kwargs).observation_layout)
    return {"features_extractor_class": heading_extractor_class(), "features_extractor_kwargs": blocks.as_kwargs()}


def policy_arguments(config: Mapping[str, Any], hover_action: Any) -> tuple[type | str, dict[str, Any]]:
    """The SB3 policy (class or name) and its keyword arguments from a validated config."""
    import torch

    kwargs = dict(config.get("policy_kwargs", {}))
    kwargs["activation_fn"] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}[
        kwargs.get("activation_fn", "tanh")
    ]
    if kwargs.pop("heading_frame", False):
        kwargs.update(heading_frame_arguments(config["env"]))
    if config.get("policy", "HoverPolicy") == "MlpPolicy":
        for key in ("initial_action", "shared_log_std", "residual_history"):
            if key in kwargs:
                raise ValueError(f"policy_kwargs.{key} needs policy: HoverPolicy (MlpPolicy has no such option)")
        return "MlpPolicy", kwargs
    if kwargs.get("residual_history", 0):
        kwargs["initial_action"] = 0.0  # the change of the command, which starts at the hover action
    elif kwargs.get("initial_action", "hover") == "hover":
        kwargs["initial_action"] = np.asarray(hover_action, dtype=np.float64).tolist()  # one per action entry
    return hover_policy_class(), kwargs
