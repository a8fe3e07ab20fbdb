"""Export a trained hover policy as a dependency-free C99 header or as ONNX, and fly the exported C policy.

    python -m agents.export runs/<run> --format c                  # writes runs/<run>/policy.h
    python -m agents.export runs/<run> --format onnx --output out  # writes out/policy.onnx

Both exports compute what the run's policy does when it is evaluated: the observation normalised with the
run's ``VecNormalize`` statistics (if training normalised observations), the actor network, its mean action
(the deterministic action; for a ``residual_history`` policy the network's output plus the mean of the
observation's action history) clipped to the action space as SB3's ``predict`` clips it, and the action map to
motor speeds (rad/s) from the run's model, ``omega = omega_min + (action + 1) / 2 (omega_max - omega_min)``,
motors in the order of the airframe the run was trained on (:data:`~agents.policies.MOTOR_ORDER`: front, left,
back, right on the '+' layout; M1 front-right, M2 back-right, M3 back-left, M4 front-left on the X layout of
``cf2x``), which the header names. The observation size is the model's. After writing, the command checks the
export against SB3's ``predict`` on observations recorded from the policy's own flights and prints the largest
difference (for C this needs a C compiler, ``gcc`` or ``$CC``).

**A run folder is code.** Loading one unpickles its ``vecnormalize.pkl`` and ``model.zip``, which runs whatever
its author put there, as running their script would: export only run folders you made or trust.

===============  ============================================================================================
format           file
===============  ============================================================================================
``c``            ``policy.h``: weights as ``static const float`` arrays, ``quad_policy_action(obs, action)``,
                 ``quad_policy_motor_speeds(action, omega_rad_s)``; C99, no allocation, only ``tanhf`` and
                 ``expf`` from libm (see docs/export.md for a Crazyflie firmware controller around it)
``onnx``         ``policy.onnx``: input ``obs`` ``(batch, obs_size)`` float32, outputs ``action``
                 ``(batch, 4)`` and ``motor_speeds_rad_s`` ``(batch, 4)``; made by ``torch.onnx.export`` and
                 needs the export extra (``pip install 'quadcopter_env[export]'``)
===============  ============================================================================================

:class:`CPolicyController` compiles a header with a small shim into a shared library and calls it through
ctypes, so the exported C policy flies in the env like any controller (``agents.evaluate``).
"""

from __future__ import annotations

import argparse
import copy
import ctypes
import dataclasses
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.policies import LAYOUT_NAMES, MOTOR_ORDER, TRUST_NOTICE, Controller

FORMATS = ("c", "onnx")
#: File written for each format, in the output folder.
FILE_NAMES = {"c": "policy.h", "onnx": "policy.onnx"}
#: Flags the C header is checked with (the tests and :class:`CPolicyController` compile with them).
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
#: ONNX opset of the export: the one the dynamo-based exporter builds in (torch 2.13), so no conversion runs.
ONNX_OPSET = 18
#: Activation modules the exports understand, by SB3/torch class name.
ACTIVATIONS = ("Tanh", "ReLU", "ELU")


class ExportError(ValueError):
    """A run folder, file, option or policy that cannot be exported; the message is one line with the fix."""


# ----------------------------------------------------------------------------------------------------
# The policy as plain arrays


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

    @property
    def motors(self) -> tuple[str, ...]:
        """The motor of each action entry, in order (:data:`~agents.policies.MOTOR_ORDER` of :attr:`layout`)."""
        return MOTOR_ORDER[self.layout]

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
    from quadcopter_env.env import EnvSettings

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
    omega_min, omega_max = np.asarray(settings.params.omega_min), np.asarray(settings.params.omega_max)
    if omega_min.ndim or omega_max.ndim:
        raise ExportError(f"{run_dir}: the model has per-vehicle motor limits; export needs one omega_min/omega_max")
    model = controller.model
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
    )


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
    if not isinstance(policy.pi_features_extractor, FlattenExtractor):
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
    from quadcopter_env.vector_env import QuadcopterVectorEnv

    env = QuadcopterVectorEnv(episodes, **dict(env_kwargs))
    obs, _ = env.reset(seed=seed)
    recorded = []
    for _ in range(steps):
        recorded.append(obs.copy())
        obs, *_ = env.step(np.asarray(controller(obs), dtype=np.float32))
    env.close()
    return np.concatenate(recorded).astype(np.float32)


# ----------------------------------------------------------------------------------------------------
# C


def _c_float(value: float) -> str:
    """The shortest decimal that reads back as the same float32, as a C float literal."""
    text = str(np.float32(value))
    if "e" not in text and "." not in text:
        text += ".0"
    return text + "f"


def _c_values(values: np.ndarray, indent: str, per_line: int = 8) -> str:
    items = [_c_float(v) for v in values]
    return ",\n".join(indent + ", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line))


def _c_array(name: str, values: np.ndarray) -> str:
    """A ``static const float`` array (1-D, or 2-D with one brace block per row)."""
    values = np.asarray(values, dtype=np.float32)
    if values.ndim == 2:
        rows = ",\n".join("    {\n" + _c_values(row, " " * 8) + "\n    }" for row in values)
        return f"static const float {name}[{values.shape[0]}][{values.shape[1]}] = {{\n{rows}\n}};"
    return f"static const float {name}[{len(values)}] = {{\n{_c_values(values, ' ' * 4)}\n}};"


_C_ACTIVATION = {
    "Tanh": "return tanhf(x);",
    "ReLU": "return x > 0.0f ? x : 0.0f;",
    "ELU": "return x > 0.0f ? x : {alpha} * (expf(x) - 1.0f);",
}


def c_header(policy: ExportedPolicy) -> str:
    """The policy as one C99 header (see the module docstring)."""
    n_obs, n_act = policy.obs_size, policy.action_size
    widths = policy.widths
    scratch = max(n_obs, *widths)
    arch = " -> ".join(str(n) for n in (n_obs, *widths))
    norm = policy.obs_mean is not None
    activation = _C_ACTIVATION[policy.activation].format(alpha=_c_float(policy.elu_alpha))
    residual_doc = (
        f"\n * Residual: the action is the network's output plus the mean of the {policy.residual_history} actions"
        f" of the\n * observation's action history (its last {4 * policy.residual_history} entries): keep feeding"
        " the history\n * as the env does."
        if policy.residual_history
        else ""
    )
    parts = [
        f"""/* policy.h: the hover policy of {Path(policy.source).name}
 * (quadcopter_env, exported by python -m agents.export).
 *
 * quad_policy_action(obs, action): the deterministic action of the trained SB3 PPO policy
 *   obs     float[QUAD_POLICY_OBS_SIZE], the env's observation (layout and units: docs/export.md);
 *   action  float[QUAD_POLICY_ACTION_SIZE] in [-1, 1], one per motor of the {LAYOUT_NAMES[policy.layout]} the policy
 *           was trained on, in this order: {", ".join(policy.motors)}.
 * quad_policy_motor_speeds(action, omega_rad_s): the env's action map to motor speeds (rad/s).
 * quad_policy_step(obs, omega_rad_s): both.
 *
 * Network: {arch}, {policy.activation.lower()} after each hidden layer.
 * Observation normalisation: {"the training statistics, in the header" if norm else "none"}.{residual_doc}
 * Trained at {policy.control_hz:g} Hz. C99; no allocation ({scratch} floats of scratch on the stack); from libm only
 * tanhf and expf. Every function is static inline, so the header can be included where it is used.
 */
#ifndef QUAD_POLICY_H
#define QUAD_POLICY_H

#include <math.h>

#define QUAD_POLICY_OBS_SIZE {n_obs}
#define QUAD_POLICY_ACTION_SIZE {n_act}
#define QUAD_POLICY_SCRATCH {scratch}
#define QUAD_POLICY_CONTROL_HZ {_c_float(policy.control_hz)}
#define QUAD_POLICY_OMEGA_MIN_RAD_S {_c_float(policy.omega_min_rad_s)}
#define QUAD_POLICY_OMEGA_MAX_RAD_S {_c_float(policy.omega_max_rad_s)}
"""
    ]
    if norm:
        parts.append(_c_array("quad_policy_obs_mean", policy.obs_mean))
        parts.append(_c_array("quad_policy_obs_std", policy.obs_std))
        parts.append(f"static const float quad_policy_clip_obs = {_c_float(policy.clip_obs)};")
    for k, (w, b) in enumerate(zip(policy.weights, policy.biases, strict=True)):
        parts.append(_c_array(f"quad_policy_w{k}", w))
        parts.append(_c_array(f"quad_policy_b{k}", b))
    parts.append(_c_array("quad_policy_action_low", policy.action_low))
    parts.append(_c_array("quad_policy_action_high", policy.action_high))
    parts.append(
        f"""
static inline float quad_policy_clip(float x, float lo, float hi)
{{
    return x < lo ? lo : (x > hi ? hi : x);
}}

static inline float quad_policy_activation(float x)
{{
    {activation}
}}

/* y = W x + b, W of shape (n_out, n_in), row-major. */
static inline void quad_policy_dense(const float *w, const float *b, int n_in, int n_out, const float *x, float *y)
{{
    int i, j;
    for (i = 0; i < n_out; i++) {{
        float sum = b[i];
        for (j = 0; j < n_in; j++) {{
            sum += w[i * n_in + j] * x[j];
        }}
        y[i] = sum;
    }}
}}

static inline void quad_policy_action(const float obs[QUAD_POLICY_OBS_SIZE], float action[QUAD_POLICY_ACTION_SIZE])
{{
    float a[QUAD_POLICY_SCRATCH];
    float b[QUAD_POLICY_SCRATCH];"""
    )
    history = policy.residual_history
    first = n_obs - 4 * history
    if history:  # the history's mean, added to the network's output
        parts.append(
            f"""    float base[QUAD_POLICY_ACTION_SIZE];
    int i, j;
    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {{
        float sum = 0.0f;
        for (j = 0; j < {history}; j++) {{
            sum += obs[{first} + 4 * j + i];
        }}
        base[i] = sum / {_c_float(float(history))};
    }}"""
        )
    else:
        parts.append("    int i;")
    parts.append("    for (i = 0; i < QUAD_POLICY_OBS_SIZE; i++) {")
    if norm:
        parts.append(
            "        a[i] = quad_policy_clip((obs[i] - quad_policy_obs_mean[i]) / quad_policy_obs_std[i],\n"
            "                                -quad_policy_clip_obs, quad_policy_clip_obs);\n    }"
        )
    else:
        parts.append("        a[i] = obs[i];\n    }")
    n_in, src, dst = n_obs, "a", "b"
    for k, n_out in enumerate(widths):
        parts.append(
            f"    quad_policy_dense(&quad_policy_w{k}[0][0], quad_policy_b{k}, {n_in}, {n_out}, {src}, {dst});"
        )
        if k < len(widths) - 1:
            parts.append(
                f"    for (i = 0; i < {n_out}; i++) {{\n        {dst}[i] = quad_policy_activation({dst}[i]);\n    }}"
            )
        n_in, src, dst = n_out, dst, src
    if history:
        parts.append(f"    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {{\n        {src}[i] += base[i];\n    }}")
    parts.append(
        f"""    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {{
        action[i] = quad_policy_clip({src}[i], quad_policy_action_low[i], quad_policy_action_high[i]);
    }}
}}

static inline void quad_policy_motor_speeds(const float action[QUAD_POLICY_ACTION_SIZE],
                                            float omega_rad_s[QUAD_POLICY_ACTION_SIZE])
{{
    int i;
    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {{
        float u = quad_policy_clip(action[i], -1.0f, 1.0f);
        omega_rad_s[i] = QUAD_POLICY_OMEGA_MIN_RAD_S
                         + (u + 1.0f) * 0.5f * (QUAD_POLICY_OMEGA_MAX_RAD_S - QUAD_POLICY_OMEGA_MIN_RAD_S);
    }}
}}

static inline void quad_policy_step(const float obs[QUAD_POLICY_OBS_SIZE], float omega_rad_s[QUAD_POLICY_ACTION_SIZE])
{{
    float action[QUAD_POLICY_ACTION_SIZE];
    quad_policy_action(obs, action);
    quad_policy_motor_speeds(action, omega_rad_s);
}}

#endif /* QUAD_POLICY_H */
"""
    )
    return "\n".join(parts)


_SHIM = """#include "policy.h"

int quad_policy_shim_obs_size(void) { return QUAD_POLICY_OBS_SIZE; }
int quad_policy_shim_action_size(void) { return QUAD_POLICY_ACTION_SIZE; }

void quad_policy_shim_actions(const float *obs, float *action, long n)
{
    long k;
    for (k = 0; k < n; k++) {
        quad_policy_action(obs + k * QUAD_POLICY_OBS_SIZE, action + k * QUAD_POLICY_ACTION_SIZE);
    }
}

void quad_policy_shim_motor_speeds(const float *action, float *omega_rad_s, long n)
{
    long k;
    for (k = 0; k < n; k++) {
        quad_policy_motor_speeds(action + k * QUAD_POLICY_ACTION_SIZE, omega_rad_s + k * QUAD_POLICY_ACTION_SIZE);
    }
}
"""


def c_compiler() -> str | None:
    """The C compiler to use: ``$CC``, else ``gcc``, else ``cc``; None if none is found."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return name
    return None


class CPolicyController:
    """An exported C header as a :class:`~quadcopter_env.controllers.Controller`, called through ctypes.

    The header is compiled with a small shim (:data:`C_FLAGS`, ``-O2``) into a shared library in a temporary
    folder, which is deleted once the library is loaded. Observations ``(..., obs_size)`` go in as float32,
    actions ``(..., 4)`` in [-1, 1] come out.
    """

    def __init__(self, header: str | Path, cc: str | None = None) -> None:
        header = Path(header)
        if not header.is_file():
            raise FileNotFoundError(f"C policy header {header} does not exist: write it with python -m agents.export")
        cc = cc or c_compiler()
        if cc is None:
            raise RuntimeError("compiling the C policy needs a C compiler: install gcc or set CC")
        self.header = header
        with tempfile.TemporaryDirectory(prefix="quad_policy_") as tmp:
            shutil.copyfile(header, Path(tmp) / "policy.h")
            (Path(tmp) / "shim.c").write_text(_SHIM)
            library = Path(tmp) / "libquad_policy.so"
            command = [cc, *C_FLAGS, "-O2", "-fPIC", "-shared", "-o", str(library), "shim.c", "-lm"]
            result = subprocess.run(command, cwd=tmp, capture_output=True, text=True, check=False)
            if result.returncode != 0:
                raise RuntimeError(f"{' '.join(command)} failed on {header}:\n{result.stderr}")
            self._lib = ctypes.CDLL(str(library))  # stays mapped after the file is deleted
        floats = np.ctypeslib.ndpointer(dtype=np.float32, flags="C_CONTIGUOUS")
        for name, arg in (("quad_policy_shim_actions", floats), ("quad_policy_shim_motor_speeds", floats)):
            function = getattr(self._lib, name)
            function.argtypes = [arg, floats, ctypes.c_long]
            function.restype = None
        self.obs_size = int(self._lib.quad_policy_shim_obs_size())
        self.action_size = int(self._lib.quad_policy_shim_action_size())

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        if obs.shape[-1:] != (self.obs_size,):
            raise ValueError(f"observations must have shape (..., {self.obs_size}) for {self.header}, got {obs.shape}")
        flat = obs.reshape(-1, self.obs_size)
        action = np.empty((flat.shape[0], self.action_size), dtype=np.float32)
        self._lib.quad_policy_shim_actions(flat, action, flat.shape[0])
        return action.reshape(*obs.shape[:-1], self.action_size)

    def motor_speeds(self, action: np.ndarray) -> np.ndarray:
        """Motor speeds (rad/s, float32) of actions, by the header's action map."""
        action = np.ascontiguousarray(action, dtype=np.float32)
        flat = action.reshape(-1, self.action_size)
        omega = np.empty_like(flat)
        self._lib.quad_policy_shim_motor_speeds(flat, omega, flat.shape[0])
        return omega.reshape(action.shape)

    def __repr__(self) -> str:
        return f"CPolicyController({str(self.header)!r})"


# ----------------------------------------------------------------------------------------------------
# ONNX


def _check_onnx_installed() -> None:
    missing = []
    for name in ("onnx", "onnxscript", "onnxruntime"):
        try:
            __import__(name)
        except ImportError:
            missing.append(name)
    if missing:
        raise ExportError(
            f"--format onnx needs {', '.join(missing)}: pip install 'quadcopter_env[export]' (or make setup)"
        )


def onnx_module(policy: ExportedPolicy) -> Any:
    """A ``torch.nn.Module`` ``obs -> (action, motor_speeds_rad_s)`` around copies of the SB3 actor's modules."""
    import torch

    class DeployedPolicy(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            sb3 = policy.model.policy
            self.features = copy.deepcopy(sb3.pi_features_extractor).cpu()
            self.policy_net = copy.deepcopy(sb3.mlp_extractor.policy_net).cpu()
            self.action_net = copy.deepcopy(sb3.action_net).cpu()
            self.normalize = policy.obs_mean is not None
            if self.normalize:
                self.register_buffer("obs_mean", torch.as_tensor(policy.obs_mean))
                self.register_buffer("obs_std", torch.as_tensor(policy.obs_std))
                self.clip_obs = float(policy.clip_obs)
            self.register_buffer("action_low", torch.as_tensor(policy.action_low))
            self.register_buffer("action_high", torch.as_tensor(policy.action_high))
            self.omega_min = float(np.float32(policy.omega_min_rad_s))
            self.omega_span = float(np.float32(policy.omega_max_rad_s) - np.float32(policy.omega_min_rad_s))
            self.residual_history = policy.residual_history

        def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            x = obs
            if self.normalize:
                x = torch.clamp((x - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)
            mean = self.action_net(self.policy_net(self.features(x)))
            if self.residual_history:  # as HoverPolicy.history_mean
                k = self.residual_history
                mean = mean + obs[:, policy.obs_size - 4 * k :].reshape(-1, k, 4).mean(dim=1)
            action = torch.minimum(torch.maximum(mean, self.action_low), self.action_high)
            u = torch.clamp(action, -1.0, 1.0)
            return action, self.omega_min + (u + 1.0) * 0.5 * self.omega_span

    return DeployedPolicy().eval()


def write_onnx(policy: ExportedPolicy, path: str | Path) -> Path:
    """Export :func:`onnx_module` with ``torch.onnx.export`` (the dynamo-based exporter), batch size dynamic."""
    import torch

    _check_onnx_installed()
    path = Path(path)
    module = onnx_module(policy)
    example = torch.zeros((2, policy.obs_size), dtype=torch.float32)
    batch = torch.export.Dim("batch")
    # The exporter logs that torchvision's operators are skipped and warns about its own internals: quiet them.
    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        program = torch.onnx.export(
            module,
            (example,),
            input_names=["obs"],
            output_names=["action", "motor_speeds_rad_s"],
            dynamic_shapes={"obs": {0: batch}},
            opset_version=ONNX_OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    exporter_log.setLevel(level)
    program.save(str(path))
    import onnx

    onnx.checker.check_model(str(path), full_check=True)
    return path


class OnnxPolicyController:
    """An exported ``policy.onnx`` run by onnxruntime, as a controller (observations to actions)."""

    def __init__(self, path: str | Path) -> None:
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self.path = Path(path)
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def outputs(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(action, motor_speeds_rad_s)`` for observations ``(n, obs_size)``."""
        action, omega = self.session.run(None, {"obs": np.ascontiguousarray(obs, dtype=np.float32)})
        return action, omega

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.outputs(obs)[0]


# ----------------------------------------------------------------------------------------------------
# Export


def export(run_dir: str | Path, fmt: str, output_dir: str | Path | None = None, check: bool = True) -> dict[str, Any]:
    """Export a run's policy; returns a summary (file, bytes, and the check against ``predict`` if made).

    Every argument is checked before anything is loaded or written.
    """
    if fmt not in FORMATS:
        raise ExportError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    run_dir = check_run_folder(run_dir)
    output_dir = check_output_dir(run_dir if output_dir is None else output_dir)
    if fmt == "onnx":
        _check_onnx_installed()
    policy = load_policy(run_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / FILE_NAMES[fmt]
    from agents.common import atomic_write, atomic_write_text

    if fmt == "c":
        atomic_write_text(path, c_header(policy))
    else:
        atomic_write(path, lambda tmp: write_onnx(policy, tmp))
    summary: dict[str, Any] = {
        "file": str(path),
        "bytes": path.stat().st_size,
        "obs_size": policy.obs_size,
        "network": [policy.obs_size, *policy.widths],
        "activation": policy.activation,
        "normalized_obs": policy.obs_mean is not None,
        "parameters": policy.num_parameters,
        "motors": list(policy.motors),
    }
    if check:
        summary.update(check_export(policy, path, fmt))
    return summary


def check_export(policy: ExportedPolicy, path: Path, fmt: str, observations: int = 1000) -> dict[str, Any]:
    """The export's largest difference from ``predict`` on observations recorded from the policy's flights."""
    if fmt == "c" and c_compiler() is None:
        return {"checked": False, "reason": "no C compiler (gcc or $CC) to compile the header"}
    steps = 50
    obs = record_observations(policy.controller, policy.env_kwargs, episodes=max(1, observations // steps), steps=steps)
    expected = reference_actions(policy, obs)
    exported = CPolicyController(path) if fmt == "c" else OnnxPolicyController(path)
    actual = exported(obs)
    return {"checked": True, "observations": len(obs), "max_abs_error": float(np.abs(actual - expected).max())}


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the command line; returns the export summary."""
    parser = argparse.ArgumentParser(
        prog="python -m agents.export", description=__doc__.split("\n\n")[0], epilog=TRUST_NOTICE
    )
    parser.add_argument("run", type=Path, help="run folder written by python -m agents.train")
    # Not argparse choices: a bad format gets the same one-line error as every other bad argument.
    parser.add_argument("--format", "-f", required=True, metavar="{c,onnx}", help="c (a C99 header) or onnx")
    parser.add_argument("--output", "-o", type=Path, metavar="DIR", help="output folder (default: the run folder)")
    parser.add_argument("--no-check", action="store_true", help="skip the comparison with SB3's predict")
    args = parser.parse_args(argv)
    try:
        summary = export(args.run, args.format, args.output, check=not args.no_check)
    except ExportError as err:
        parser.exit(2, f"{parser.prog}: error: {err}\n")
    print(
        f"wrote {summary['file']} ({summary['bytes']:,} bytes): network "
        f"{' -> '.join(map(str, summary['network']))}, {summary['activation'].lower()}, "
        f"{summary['parameters']:,} parameters, observation normalisation "
        f"{'yes' if summary['normalized_obs'] else 'none'}; actions drive motors {', '.join(summary['motors'])}"
    )
    if summary.get("checked"):
        print(
            f"checked against SB3's predict on {summary['observations']} recorded observations: "
            f"largest action difference {summary['max_abs_error']:.2e}"
        )
    elif "checked" in summary:
        print(f"not checked: {summary['reason']}", file=sys.stderr)
    return summary


if __name__ == "__main__":
    main()
