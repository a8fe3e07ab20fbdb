"""The training config of ``agents.train``, ``agents.sweep`` and the benchmarks: load it, check it, override it.

The training config (``configs/ppo_hover.yaml``) is this project's format: one flat mapping of SB3 PPO
arguments plus ``n_envs``, ``n_timesteps``, ``policy``, ``policy_kwargs``, ``normalize``, the evaluation keys,
and ``env``, the keyword arguments of ``gym.make("Quadcopter-v0")``. (rl-zoo3's files are keyed by env id and
name only SB3's policies; ``configs/rl_zoo3/`` has those.) A run folder's ``config.yaml`` is the same
mapping after command-line overrides, so it both documents and reproduces the run.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from agents.schedule import LearningRateSchedule
from quadcopter_env.physics.params import CONFIG_DIR, read_yaml_mapping

#: The shipped training config: what ``python -m agents.train`` uses by default.
DEFAULT_CONFIG = CONFIG_DIR / "ppo_hover.yaml"

#: Every key a training config may hold, with the type its value must have. Nested mappings
#: (``env``, ``policy_kwargs``, ``normalize``) are checked by the code that uses them.
CONFIG_TYPES: dict[str, type | tuple[type, ...]] = {
    "env_id": str,
    "env": dict,
    "seed": int,
    "n_envs": int,
    "n_timesteps": int,
    "policy": str,
    "policy_kwargs": dict,
    "normalize": dict,
    "n_steps": int,
    "batch_size": int,
    "n_epochs": int,
    "learning_rate": (int, float),
    "learning_rate_schedule": str,
    "gamma": (int, float),
    "gae_lambda": (int, float),
    "clip_range": (int, float),
    "ent_coef": (int, float),
    "vf_coef": (int, float),
    "max_grad_norm": (int, float),
    "eval_freq": int,
    "eval_episodes": int,
    "stop_successes": int,
    "mixed_starts": dict,
    "imports": list,
}
#: Keys of ``policy_kwargs`` and ``normalize`` (they become SB3 arguments, so typos must not pass silently).
POLICY_KWARGS = (
    "net_arch", "activation_fn", "log_std_init", "ortho_init", "initial_action", "shared_log_std", "residual_history",
    "heading_frame",
)  # fmt: skip
NORMALIZE_KWARGS = ("norm_obs", "norm_reward", "clip_obs", "clip_reward")
#: Ranges of the numeric values (SB3's meaning): (low, high, low inclusive, high inclusive).
CONFIG_RANGES: dict[str, tuple[float, float, bool, bool]] = {
    "learning_rate": (0.0, math.inf, False, False),
    "gamma": (0.0, 1.0, False, True),
    "gae_lambda": (0.0, 1.0, True, True),
    "clip_range": (0.0, math.inf, False, False),
    "ent_coef": (0.0, math.inf, True, False),
    "vf_coef": (0.0, math.inf, True, False),
    "max_grad_norm": (0.0, math.inf, False, False),
    "normalize.clip_obs": (0.0, math.inf, False, False),
    "normalize.clip_reward": (0.0, math.inf, False, False),
}
ACTIVATIONS = ("tanh", "relu", "elu")
POLICIES = ("HoverPolicy", "MlpPolicy")


# ----------------------------------------------------------------------------------------------------
# Training config


def load_config(path: str | Path = DEFAULT_CONFIG) -> dict[str, Any]:
    """Read and validate a training config (YAML); errors name the file and the bad key."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"training config {path} does not exist (the shipped one is {DEFAULT_CONFIG})")
    config = dict(read_yaml_mapping(path, "hyperparameters"))
    return validate_config(config, source=str(path))


def validate_config(config: Mapping[str, Any], source: str = "config") -> dict[str, Any]:
    """Check every key and value type of a training config; return a deep copy with ``env`` defaulted."""
    config = copy.deepcopy(dict(config))
    config.setdefault("env", {})
    for key, value in config.items():
        if key not in CONFIG_TYPES:
            raise ValueError(f"unknown key {key!r} in {source}; known keys: {', '.join(CONFIG_TYPES)}")
        expected = CONFIG_TYPES[key]
        if isinstance(value, bool) or not isinstance(value, expected):
            names = " or ".join(t.__name__ for t in (expected if isinstance(expected, tuple) else (expected,)))
            hint = " (write exponents with a dot, e.g. 2.0e-3, so YAML reads a float)" if _is_number(value) else ""
            raise ValueError(f"{key!r} in {source} must be {names}, got {value!r}{hint}")
    missing = [k for k in ("n_envs", "n_timesteps", "n_steps", "batch_size", "learning_rate") if k not in config]
    if missing:
        raise ValueError(f"{source} is missing the key(s) {', '.join(missing)}")
    if config.get("env_id", "Quadcopter-v0") != "Quadcopter-v0":
        raise ValueError(f"env_id in {source} must be 'Quadcopter-v0', got {config['env_id']!r}")
    for key in ("n_envs", "n_timesteps", "n_steps", "batch_size", "n_epochs", "eval_freq", "eval_episodes"):
        if key in config and config[key] < 1:
            raise ValueError(f"{key!r} in {source} must be a positive integer, got {config[key]!r}")
    if config["batch_size"] < 2:
        raise ValueError(f"'batch_size' in {source} must be at least 2 (SB3 normalises advantages over a batch)")
    _check_keys(config.get("policy_kwargs", {}), POLICY_KWARGS, f"policy_kwargs in {source}")
    _check_keys(config.get("normalize", {}), NORMALIZE_KWARGS, f"normalize in {source}")
    _check_ranges(config, source)
    _check_policy_kwargs(config.get("policy_kwargs", {}), source)
    for name in config.get("imports", []):
        if not isinstance(name, str) or not name:
            raise ValueError(f"imports in {source} must be module names (such as my_tasks.hover_yaw), got {name!r}")
    if "residual_history" in config.get("policy_kwargs", {}):
        _check_residual_history(config, source)
    if config.get("policy_kwargs", {}).get("heading_frame") and config["env"].get("observation") != "rotation_matrix":
        raise ValueError(
            f"policy_kwargs.heading_frame in {source} turns the observation's rotation matrix: "
            "set env.observation: rotation_matrix"
        )
    if config.get("policy_kwargs", {}).get("heading_frame") and config.get("normalize", {}).get("norm_obs", False):
        raise ValueError(
            f"policy_kwargs.heading_frame in {source} turns the raw observation: set normalize.norm_obs: false"
        )
    for key in ("norm_obs", "norm_reward"):
        value = config.get("normalize", {}).get(key, False)
        if not isinstance(value, bool):
            raise ValueError(f"normalize.{key} in {source} must be true or false, got {value!r}")
    if config.get("policy", "HoverPolicy") not in POLICIES:
        raise ValueError(f"policy in {source} must be one of {', '.join(POLICIES)}, got {config['policy']!r}")
    activation = config.get("policy_kwargs", {}).get("activation_fn", "tanh")
    if activation not in ACTIVATIONS:
        raise ValueError(f"policy_kwargs.activation_fn in {source} must be one of {', '.join(ACTIVATIONS)}")
    schedule = config.get("learning_rate_schedule", "constant")
    if schedule not in LearningRateSchedule.KINDS:
        raise ValueError(
            f"learning_rate_schedule in {source} must be one of {', '.join(LearningRateSchedule.KINDS)}, "
            f"got {schedule!r}"
        )
    return config


def _check_ranges(config: Mapping[str, Any], source: str) -> None:
    for dotted, (low, high, low_in, high_in) in CONFIG_RANGES.items():
        *parent, key = dotted.split(".")
        node = config.get(parent[0], {}) if parent else config
        if key not in node:
            continue
        value = node[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{dotted!r} in {source} must be a finite number, got {value!r}")
        above = value >= low if low_in else value > low
        below = value <= high if high_in else value < high
        if not (above and below):
            interval = f"{'[' if low_in else '('}{low:g}, {high:g}{']' if high_in else ')'}"
            raise ValueError(f"{dotted!r} in {source} must lie in {interval}, got {value!r}")


def _check_policy_kwargs(kwargs: Mapping[str, Any], source: str) -> None:
    where = f"policy_kwargs.%s in {source}"
    if "log_std_init" in kwargs:
        value = kwargs["log_std_init"]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"{where % 'log_std_init'} must be a finite number (log of the std), got {value!r}")
    for key in ("ortho_init", "shared_log_std", "heading_frame"):
        if key in kwargs and not isinstance(kwargs[key], bool):
            raise ValueError(f"{where % key} must be true or false, got {kwargs[key]!r}")
    if "net_arch" in kwargs:
        arch = kwargs["net_arch"]
        layers = [arch.get("pi"), arch.get("vf")] if isinstance(arch, Mapping) else [arch]
        if isinstance(arch, Mapping) and set(arch) != {"pi", "vf"}:
            layers = [None]
        for sizes in layers:
            if not (isinstance(sizes, list) and all(isinstance(n, int) and not isinstance(n, bool) and n > 0
                                                    for n in sizes)):  # fmt: skip
                raise ValueError(
                    f"{where % 'net_arch'} must be a list of positive layer sizes or {{pi: [...], vf: [...]}}, "
                    f"got {arch!r}"
                )
    if "initial_action" in kwargs:
        value = kwargs["initial_action"]
        values = value if isinstance(value, list) else [value]
        numbers = all(isinstance(v, (int, float)) and not isinstance(v, bool) and -1 <= v <= 1 for v in values)
        if value != "hover" and not (numbers and len(values) in (1, 4)):
            raise ValueError(f"{where % 'initial_action'} must be 'hover', or 1 or 4 actions in [-1, 1], got {value!r}")


def _check_residual_history(config: Mapping[str, Any], source: str) -> None:
    """``residual_history`` K is the raw observation's whole action history: the env must append K actions."""
    value = config["policy_kwargs"]["residual_history"]
    where = f"policy_kwargs.residual_history in {source}"
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{where} must be a count of actions >= 0, got {value!r}")
    history = config.get("env", {}).get("action_history", 0)
    if value and value != history:
        raise ValueError(f"{where} is {value}, but env.action_history is {history}: set both to the same count")
    if value and config.get("normalize", {}).get("norm_obs", False):
        raise ValueError(f"{where} reads the actions from the raw observation: set normalize.norm_obs: false")
    if value and "initial_action" in config["policy_kwargs"]:
        raise ValueError(f"{where} starts from the history's hover action: leave out policy_kwargs.initial_action")


def _is_number(text: Any) -> bool:
    """Whether ``text`` is a string that Python reads as a number (YAML 1.1 reads ``5e-3`` as a string)."""
    try:
        float(text)
    except (TypeError, ValueError):
        return False
    return isinstance(text, str)


def _check_keys(mapping: Any, known: Sequence[str], where: str) -> None:
    if not isinstance(mapping, Mapping):
        raise ValueError(f"{where} must be a mapping, got {mapping!r}")
    unknown = sorted(set(mapping) - set(known))
    if unknown:
        raise ValueError(f"unknown key(s) {unknown} in {where}; known keys: {', '.join(known)}")


def parse_env_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs as env keywords, each value read as YAML (numbers, lists, strings)."""
    kwargs = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set takes KEY=VALUE (an env keyword, e.g. episode_seconds=5.0), got {item!r}")
        kwargs[key] = yaml.safe_load(value)
    return kwargs


def apply_overrides(config: Mapping[str, Any], items: Sequence[str], source: str = "--set") -> dict[str, Any]:
    """Apply ``KEY=VALUE`` overrides (dotted keys reach into mappings, values are read as YAML), then validate.

    ``n_envs=256``, ``policy_kwargs.log_std_init=-2.0``, ``env.episode_seconds=5.0``, ``env={}``.
    """
    config = copy.deepcopy(dict(config))
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{source} takes KEY=VALUE, e.g. n_envs=256 or env.episode_seconds=5.0; got {item!r}")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError as err:
            raise ValueError(f"{source} {item!r}: the value is not valid YAML ({err})") from err
        try:
            set_dotted_key(config, key, value)
        except ValueError as err:
            raise ValueError(f"{source} {item!r}: {err}") from None
    return validate_config(config, source=f"the config after {source} overrides")


def set_dotted_key(config: dict[str, Any], key: str, value: Any) -> None:
    """Set ``key`` of ``config`` in place, a dotted key reaching into mappings (``policy_kwargs.log_std_init``;
    missing ones are made); ``ValueError`` if a part of the way is not a mapping."""
    *parents, leaf = key.split(".")
    node = config
    for part in parents:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ValueError(f"{part!r} is not a mapping, so it has no key {leaf!r}")
        node = child
    node[leaf] = value
