"""An SB3 PPO run's policy as plain float32 arrays: what the C and ONNX exports of ``agents.export`` write.

:func:`load_policy` reads a run folder into an :class:`ExportedPolicy` (normalisation, layers, action bounds,
motor limits, actuator); :func:`reference_actions` is what the run's policy does in evaluation, and
:func:`record_observations` the observations an export is checked on. What the exports compute from the action
is the run's actuator's command table (:mod:`agents.export.command`; its names are re-exported here).
"""

from __future__ import annotations

import dataclasses
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agents.export.command import (  # noqa: F401 (the command's names, found here before they moved)
    COMMANDS,
    FLOAT32_RELATIVE_TOLERANCE,
    TIE_WIDTH_COUNTS,
    Command,
    command_of_action,
    command_table_of,
    command_tolerance,
)
from agents.export.errors import ExportError
from agents.heading_frame import HEADING_SIZE, HeadingBlocks, heading_extractor_class
from agents.policies import Controller
from quadcopter_env.layout import Layout
from quadcopter_env.physics.params import MOTOR_ORDER
from quadcopter_env.registration import DEFAULT_TASK

#: Activation modules the exports understand, by SB3/torch class name.
ACTIVATIONS = ("Tanh", "ReLU", "ELU")


#: What each observation block holds, by its name in :func:`quadcopter_env.layout.observation_layout` (the
#: measurement of every mode, the tracking task's blocks, the integral, the action history):
#: ``(meaning, unit, frame)``. A block of another task is described from its name (:func:`describe_block`).
OBSERVATION_BLOCKS: dict[str, tuple[str, str, str]] = {
    "euler_rad": ("roll a, pitch b, yaw c of R_NC = Rx(a) Ry(b) Rz(c)", "rad", "-"),
    "euler_rates_rad_s": ("Euler rates a_dot, b_dot, c_dot", "rad/s", "-"),
    "R_NC": ("rotation matrix R_NC, row-major", "-", "C to N"),
    "w_C_rad_s": ("body rates w_C", "rad/s", "C"),
    "accel_C_m_s2": ("accelerometer: specific force", "m/s^2", "C"),
    "gyro_C_rad_s": ("gyroscope: body rates", "rad/s", "C"),
    "position_error_m": ("position error p_N - p* to the reference", "m", "N"),
    "velocity_m_s": ("velocity v_N", "m/s", "N"),
    "position_error_integral_m_s": ("integral of the position error, each axis clipped", "m s", "N"),
    "action_history": ("the last actions, oldest first, 4 entries each", "-", "-"),
}
#: Units a block's name ends with (longest first), for a block :data:`OBSERVATION_BLOCKS` does not know.
UNIT_SUFFIXES: tuple[tuple[str, str], ...] = (
    ("_rad_s2", "rad/s^2"), ("_m_s2", "m/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s"), ("_rad", "rad"), ("_m", "m"),
)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class ObservationBlock:
    """One block of the observation as the exports document it.

    ========  ====================================================================
    field     meaning
    ========  ====================================================================
    name      the block's name in the observation layout
    start     its first entry (index in the observation)
    size      its entries
    meaning   what it holds
    unit      its unit (``-``: none)
    frame     its frame (N world, z up; C body; ``-``: none)
    ========  ====================================================================
    """

    name: str
    start: int
    size: int
    meaning: str
    unit: str
    frame: str

    @property
    def stop(self) -> int:
        return self.start + self.size

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def describe_block(name: str) -> tuple[str, str, str]:
    """``(meaning, unit, frame)`` of an observation block: :data:`OBSERVATION_BLOCKS`, else from its name (unit
    from its suffix, frame from a ``_N`` or ``_C`` part)."""
    if name in OBSERVATION_BLOCKS:
        return OBSERVATION_BLOCKS[name]
    unit = next((u for suffix, u in UNIT_SUFFIXES if name.endswith(suffix)), "-")
    parts = name.split("_")
    frame = "N" if "N" in parts else "C" if "C" in parts else "-"
    return name.replace("_", " "), unit, frame


def observation_blocks(layout: Layout) -> tuple[ObservationBlock, ...]:
    """The non-empty blocks of an observation ``layout``, in order, with their slices and descriptions."""
    out = []
    for name, width in layout.blocks:
        if width:
            meaning, unit, frame = describe_block(name)
            meaning = layout.descriptions.get(name, meaning)  # the layout's owner's words first
            out.append(
                ObservationBlock(name, layout.offset(name), width, meaning, unit, layout.frames.get(name, frame))
            )
    return tuple(out)


@dataclasses.dataclass(frozen=True, eq=False)
class ExportedPolicy:
    """Everything an export needs, as float32 arrays: normalisation, layers, action bounds, motor limits.

    ``weights[k]`` is ``(out, in)`` and ``biases[k]`` ``(out,)``; the activation follows every layer but the
    last (the action mean). ``obs_mean``/``obs_std``/``clip_obs`` are None when training did not normalise
    observations.
    """

    source: str
    obs_size: int
    action_size: int
    activation: str  #: one of :data:`ACTIVATIONS`
    elu_alpha: float
    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    obs_mean: np.ndarray | None
    obs_std: np.ndarray | None
    clip_obs: float | None
    action_low: np.ndarray
    action_high: np.ndarray
    omega_min_rad_s: float
    omega_max_rad_s: float
    control_hz: float
    model: Any = dataclasses.field(repr=False)  #: the SB3 PPO model (for ONNX and the reference ``predict``)
    controller: Any = dataclasses.field(repr=False)  #: the run's :class:`~agents.policies.PPOController`
    env_kwargs: dict[str, Any] = dataclasses.field(repr=False, default_factory=dict)
    #: K > 0: the network's output is added to the mean of the observation's K-action history (its last 4 K
    #: entries), as ``HoverPolicy(residual_history=K)`` acts
    residual_history: int = 0
    #: the airframe layout of the run's model (``QuadParams.layout``): the motor each action entry drives
    layout: str = "plus"
    #: the run's actuator (its env's ``action`` keyword): its command table is what the exports compute
    actuator: str = "motor_speeds"
    #: the observation's blocks the first layer reads in the heading frame (:mod:`agents.heading_frame`), or None
    heading: HeadingBlocks | None = None
    #: the run's task (its env's ``task`` keyword) and the task keywords its config gives (the rest: defaults)
    task: str = DEFAULT_TASK
    task_kwargs: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: the observation's blocks (the run's ``EnvSettings.observation_layout``); None: the default Euler hover one
    observation: Layout | None = None
    #: the ``(4,)`` action the env fills the action history with at reset (the actuator's ``hover_action_s`` of
    #: the nominal model, float32, as the env stores it)
    hover_action: np.ndarray | None = None
    #: the env's ``action_history`` K: the observation ends with the last K actions
    action_history: int = 0
    #: the position error integral's clip bound (m s) and the radius within which it adds the error (m); None: off
    integral_bound_m_s: float | None = None
    integral_radius_m: float | None = None

    @property
    def observation_blocks(self) -> tuple[ObservationBlock, ...]:
        """The blocks of the observation the policy reads, in order (:func:`observation_blocks`)."""
        from quadcopter_env.layout import observation_layout

        return observation_blocks(self.observation or observation_layout())

    @property
    def input_size(self) -> int:
        """Entries the first layer reads: the observation, and ``cos psi, sin psi`` in the heading frame."""
        return self.obs_size + (HEADING_SIZE if self.heading is not None else 0)

    @property
    def motors(self) -> tuple[str, ...]:
        """The motor of each action entry, in order (:data:`~quadcopter_env.physics.params.MOTOR_ORDER` of
        :attr:`layout`)."""
        return MOTOR_ORDER[self.layout]

    @property
    def command(self) -> Command:
        """What the run's actuator takes from the action: its command table (:func:`command_table_of`)."""
        return command_table_of(self.actuator)

    @property
    def widths(self) -> tuple[int, ...]:
        """Sizes of the layers' outputs, hidden layers then the action."""
        return tuple(w.shape[0] for w in self.weights)

    @property
    def num_parameters(self) -> int:
        return sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True))


def check_run_folder(run_dir: str | Path) -> Path:
    """The run folder, or an :class:`ExportError` saying why it is not one (no files are read)."""
    run_dir = Path(run_dir)
    if not run_dir.exists():
        raise ExportError(f"run folder {run_dir} does not exist: train one with python -m agents.train")
    if not run_dir.is_dir():
        raise ExportError(f"{run_dir} is not a folder: give a run folder written by python -m agents.train")
    for name in ("model.zip", "config.yaml"):
        if not (run_dir / name).is_file():
            raise ExportError(f"{run_dir} is not a run folder of agents.train: it has no {name}")
    if not zipfile.is_zipfile(run_dir / "model.zip"):
        raise ExportError(f"{run_dir / 'model.zip'} is not a zip archive (truncated or corrupt): retrain the run")
    return run_dir


def check_output_dir(output_dir: str | Path) -> Path:
    """The output folder, or an :class:`ExportError` if it (or the folder it would be made in) is not writable."""
    output_dir = Path(output_dir)
    if output_dir.exists():
        if not output_dir.is_dir():
            raise ExportError(f"output {output_dir} exists and is not a folder: give a folder with --output")
        target = output_dir
    else:
        target = output_dir.parent
        while not target.exists() and target != target.parent:
            target = target.parent
        if not target.is_dir():
            raise ExportError(f"output {output_dir} cannot be made: {target} is not a folder")
    if not os.access(target, os.W_OK | os.X_OK):
        raise ExportError(f"output {output_dir} is not writable ({target} denies writing): choose another --output")
    return output_dir


def load_policy(run_dir: str | Path) -> ExportedPolicy:
    """Read a run folder's policy, normalisation and motor limits into an :class:`ExportedPolicy`."""
    from agents.policies import load_controller
    from quadcopter_env.envs.env import EnvSettings

    run_dir = check_run_folder(run_dir)
    try:
        import stable_baselines3  # noqa: F401
    except ImportError as err:  # pragma: no cover - depends on the installed extras
        raise ExportError(
            "loading a trained policy needs the train extra: pip install 'quadcopter_env[train]'"
        ) from err
    try:
        controller, env_kwargs = load_controller(run_dir)
        if not isinstance(env_kwargs, dict):
            raise TypeError(f"config.yaml's env is {env_kwargs!r}, not a mapping")
    except Exception as err:  # a damaged file shows as any error of yaml, zipfile, pickle, torch or SB3
        raise ExportError(
            f"cannot load the policy of {run_dir}: model.zip, vecnormalize.pkl or config.yaml is damaged "
            f"({type(err).__name__}: {_first_line(err)}); retrain the run"
        ) from err
    try:
        settings = EnvSettings.from_kwargs(**env_kwargs)
    except (TypeError, ValueError) as err:
        raise ExportError(f"the env keywords in {run_dir / 'config.yaml'} are not valid: {_first_line(err)}") from err
    try:
        command_table_of(settings.actuator)
    except ExportError as err:
        raise ExportError(f"{run_dir}: {err}") from None
    omega_min, omega_max = np.asarray(settings.params.omega_min), np.asarray(settings.params.omega_max)
    if omega_min.ndim or omega_max.ndim:
        raise ExportError(f"{run_dir}: the model has per-vehicle motor limits; export needs one omega_min/omega_max")
    model = controller.model
    observation = settings.observation_layout
    if observation.size != int(model.observation_space.shape[0]):
        raise ExportError(
            f"{run_dir}: the model reads {model.observation_space.shape[0]} observation entries, but the env of its "
            f"config.yaml gives {observation.size}: the config does not belong to the model; retrain the run"
        )
    weights, biases, activation, alpha = _actor_layers(model.policy, run_dir)
    normalization = controller.obs_normalization
    if normalization is not None and getattr(model.policy, "residual_history", 0):
        raise ExportError(f"{run_dir}: a residual_history policy reads the raw observation; it cannot be normalised")
    obs_mean, obs_std, clip_obs = normalization if normalization is not None else (None, None, None)
    return ExportedPolicy(
        source=str(run_dir),
        obs_size=int(model.observation_space.shape[0]),
        action_size=int(model.action_space.shape[0]),
        activation=activation,
        elu_alpha=alpha,
        weights=weights,
        biases=biases,
        obs_mean=obs_mean,
        obs_std=obs_std,
        clip_obs=clip_obs,
        action_low=np.asarray(model.action_space.low, dtype=np.float32),
        action_high=np.asarray(model.action_space.high, dtype=np.float32),
        omega_min_rad_s=float(omega_min),
        omega_max_rad_s=float(omega_max),
        control_hz=float(settings.control_hz),
        model=model,
        controller=controller,
        env_kwargs=dict(env_kwargs),
        residual_history=int(getattr(model.policy, "residual_history", 0)),
        layout=str(settings.params.layout),
        actuator=settings.actuator,
        heading=_heading_blocks(model.policy),
        task=str(env_kwargs.get("task", DEFAULT_TASK)),
        task_kwargs={k: env_kwargs[k] for k in sorted(env_kwargs) if k in _task_fields(settings)},
        observation=observation,
        hover_action=settings.hover_action,
        action_history=settings.realism.action_history,
        integral_bound_m_s=settings.realism.position_error_integral,
        integral_radius_m=settings.realism.position_error_integral_radius_m,
    )


def _task_fields(settings: Any) -> set[str]:
    """The keywords of the run's task settings class (``reference``, ``period_s``, ...)."""
    return {f.name for f in dataclasses.fields(type(settings.task))}


def _heading_blocks(policy: Any) -> HeadingBlocks | None:
    """The heading frame's blocks of a policy whose features extractor is :class:`HeadingFrameExtractor`."""
    extractor = policy.pi_features_extractor
    if isinstance(extractor, heading_extractor_class()):
        return HeadingBlocks(extractor.rotation, tuple(extractor.vectors))
    return None


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else "no message"


def _actor_layers(policy: Any, run_dir: Path) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...], str, float]:
    """Weights, biases and activation of the actor: flatten, ``policy_net`` (linear + activation), ``action_net``."""
    import gymnasium as gym
    import torch
    from stable_baselines3.common.distributions import DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.torch_layers import FlattenExtractor

    def unsupported(what: str) -> ExportError:
        return ExportError(f"cannot export the policy of {run_dir}: {what}; export supports SB3 PPO MLP policies")

    if not isinstance(policy, ActorCriticPolicy):
        raise unsupported(f"its policy is a {type(policy).__name__}, not an ActorCriticPolicy")
    if not isinstance(policy.observation_space, gym.spaces.Box) or len(policy.observation_space.shape) != 1:
        raise unsupported(f"its observation space is {policy.observation_space}, not a 1-D Box")
    if not isinstance(policy.action_space, gym.spaces.Box) or len(policy.action_space.shape) != 1:
        raise unsupported(f"its action space is {policy.action_space}, not a 1-D Box")
    if not isinstance(policy.action_dist, DiagGaussianDistribution) or policy.squash_output:
        raise unsupported(f"its action distribution is {type(policy.action_dist).__name__} (squashed or not Gaussian)")
    if not isinstance(policy.pi_features_extractor, (FlattenExtractor, heading_extractor_class())):
        raise unsupported(f"its features extractor is {type(policy.pi_features_extractor).__name__}")
    modules = [*policy.mlp_extractor.policy_net, policy.action_net]
    weights, biases, activations = [], [], set()
    for k, module in enumerate(modules):
        if isinstance(module, torch.nn.Linear):
            if k > 0 and isinstance(modules[k - 1], torch.nn.Linear):
                raise unsupported("two linear layers follow each other without an activation")
            weights.append(module.weight.detach().cpu().numpy().astype(np.float32))
            bias = module.bias
            biases.append(
                np.zeros(module.out_features, np.float32)
                if bias is None
                else bias.detach().cpu().numpy().astype(np.float32)
            )
        elif type(module).__name__ in ACTIVATIONS and k > 0 and isinstance(modules[k - 1], torch.nn.Linear):
            activations.add((type(module).__name__, float(getattr(module, "alpha", 1.0))))
        else:
            raise unsupported(f"its actor has a {type(module).__name__} layer where a linear layer or {ACTIVATIONS}")
    if len(activations) > 1:
        raise unsupported(f"its actor mixes activations {sorted(a for a, _ in activations)}")
    activation, alpha = activations.pop() if activations else ("Tanh", 1.0)  # no hidden layer: never used
    for w, b in zip(weights, biases, strict=True):
        if not (np.all(np.isfinite(w)) and np.all(np.isfinite(b))):
            raise ExportError(f"the policy of {run_dir} has NaN or infinite weights: retrain the run")
    return tuple(weights), tuple(biases), activation, alpha


def reference_actions(policy: ExportedPolicy, obs: np.ndarray) -> np.ndarray:
    """What the run's policy does in evaluation: SB3's deterministic ``predict`` on normalised observations."""
    return np.asarray(policy.controller(np.asarray(obs, dtype=np.float32)), dtype=np.float32)


def record_observations(
    controller: Controller, env_kwargs: Mapping[str, Any], episodes: int = 20, steps: int = 50, seed: int = 0
) -> np.ndarray:
    """``(episodes * steps, obs_size)`` float32 observations of ``episodes`` vehicles flown by ``controller``.

    Each vehicle flies its first ``steps`` control steps from the env's seeded start distribution, where the
    errors, and so the actions, are largest (an episode that ends is restarted).
    """
    from quadcopter_env.envs.vector_env import QuadcopterVectorEnv

    env = QuadcopterVectorEnv(episodes, **dict(env_kwargs))
    obs, _ = env.reset(seed=seed)
    recorded = []
    for _ in range(steps):
        recorded.append(obs.copy())
        obs, *_ = env.step(np.asarray(controller(obs), dtype=np.float32))
    env.close()
    return np.concatenate(recorded).astype(np.float32)
