"""The ONNX export: ``policy.onnx`` of an :class:`~agents.export.policy.ExportedPolicy` by ``torch.onnx.export``,
and :class:`OnnxPolicyController`, which runs it with onnxruntime. The graph's command is generated from the run's
actuator's command table (:mod:`quadcopter_env.actuators.command`): no actuator is named here."""

from __future__ import annotations

import copy
import logging
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from agents.export.command import model_bounds
from agents.export.errors import ExportError
from agents.export.policy import ExportedPolicy
from quadcopter_env.layout import ACTION_SIZE, action_history_slice

#: ONNX opset of the export: the one the dynamo-based exporter builds in (torch 2.13), so no conversion runs.
ONNX_OPSET = 18


def check_onnx_installed() -> None:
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
    """A ``torch.nn.Module`` ``obs -> (action, command)`` around copies of the SB3 actor's modules.

    The command is the run's actuator's command table (:mod:`quadcopter_env.actuators.command`), in float32 as
    the C header computes it, entry by entry: ``high u`` on a symmetric range, else ``low + (u + 1) / 2 (high -
    low)``, counts rounded half up.
    """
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
            self.residual_history = policy.residual_history
            table = policy.command
            low, high = (np.asarray(b, dtype=np.float32) for b in table.bounds(model_bounds(policy)))
            self.register_buffer("command_low", torch.as_tensor(low))
            self.register_buffer("command_high", torch.as_tensor(high))
            self.register_buffer("command_span", torch.as_tensor(high - low))  # float32, as the C header's
            self.register_buffer("symmetric", torch.tensor([e.symmetric for e in table.entries]))
            self.register_buffer("counts", torch.tensor([e.counts for e in table.entries]))

        def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
            x = obs
            if self.normalize:
                x = torch.clamp((x - self.obs_mean) / self.obs_std, -self.clip_obs, self.clip_obs)
            mean = self.action_net(self.policy_net(self.features(x)))
            if self.residual_history:  # as HoverPolicy.history_mean
                k = self.residual_history
                history = obs[:, action_history_slice(policy.obs_size, k)]
                mean = mean + history.reshape(-1, k, ACTION_SIZE).mean(dim=1)
            action = torch.minimum(torch.maximum(mean, self.action_low), self.action_high)
            u = torch.clamp(action, -1.0, 1.0)
            affine = self.command_low + (u + 1.0) * 0.5 * self.command_span
            command = torch.where(self.symmetric, u * self.command_high, affine)
            return action, torch.where(self.counts, torch.floor(command + 0.5), command)

    return DeployedPolicy().eval()


def write_onnx(policy: ExportedPolicy, path: str | Path) -> Path:
    """Export :func:`onnx_module` with ``torch.onnx.export`` (the dynamo-based exporter), batch size dynamic."""
    import torch

    check_onnx_installed()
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
            output_names=["action", policy.command.name],
            dynamic_shapes={"obs": {0: batch}},
            opset_version=ONNX_OPSET,
            dynamo=True,
            external_data=False,
            verbose=False,
        )
    exporter_log.setLevel(level)
    program.save(str(path))
    import onnx

    model = onnx.load(str(path))
    onnx.helper.set_model_props(model, onnx_metadata(policy))
    onnx.save(model, str(path))
    onnx.checker.check_model(str(path), full_check=True)
    return path


def onnx_metadata(policy: ExportedPolicy) -> dict[str, str]:
    """The file's metadata (``metadata_props``; onnxruntime: ``get_modelmeta().custom_metadata_map``), each value
    JSON, what the C header defines beside its functions:

    ====================================  ====================================================================
    key                                   value
    ====================================  ====================================================================
    ``task``                              the run's task (``"hover"``, ``"track"``, ...)
    ``task_kwargs``                       the task keywords of the run's config (the rest: the task defaults)
    ``observation``                       every block of the observation, in order: name, start, size,
                                          meaning, unit, frame
    ``hover_action``                      the 4 floats the env fills the action history with at reset
    ``action_history``                    K: the observation ends with the last K actions (0: none)
    ``position_error_integral_m_s``       the integral's clip bound (m s), null when the run has none
    ``position_error_integral_radius_m``  the distance within which it adds the error (m), null: always
    ====================================  ====================================================================
    """
    import json

    hover = np.asarray(policy.hover_action, dtype=np.float32)
    return {
        "task": json.dumps(policy.task),
        "task_kwargs": json.dumps(policy.task_kwargs),
        "observation": json.dumps([block.as_dict() for block in policy.observation_blocks]),
        "hover_action": json.dumps([float(v) for v in hover]),
        "action_history": json.dumps(policy.action_history),
        "position_error_integral_m_s": json.dumps(policy.integral_bound_m_s),
        "position_error_integral_radius_m": json.dumps(policy.integral_radius_m),
    }


class OnnxPolicyController:
    """An exported ``policy.onnx`` run by onnxruntime, as a controller (observations to actions).

    :attr:`command_name` is the file's second output (the command table's ``name``:
    ``motor_speeds_rad_s``, ``pwm_counts`` or ``ctbr_setpoint``).
    """

    def __init__(self, path: str | Path) -> None:
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        self.path = Path(path)
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.command_name = self.session.get_outputs()[1].name
        import json

        #: the file's metadata (:func:`onnx_metadata`), each value read back from its JSON
        self.metadata = {k: json.loads(v) for k, v in self.session.get_modelmeta().custom_metadata_map.items()}

    def outputs(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(action, command)`` for observations ``(n, obs_size)``; the command as :attr:`command_name` says."""
        action, command = self.session.run(None, {"obs": np.ascontiguousarray(obs, dtype=np.float32)})
        return action, command

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.outputs(obs)[0]
