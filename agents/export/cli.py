"""Export a trained policy as a dependency-free C99 header or as ONNX, and fly the exported C policy.

    python -m agents.export runs/<run> --format c                  # writes runs/<run>/policy.h
    python -m agents.export runs/<run> --format onnx --output out  # writes out/policy.onnx

Both exports compute what the run's policy does when it is evaluated: the observation normalised with the
run's ``VecNormalize`` statistics (if training normalised observations), the actor network, its mean action
(the deterministic action; for a ``residual_history`` policy the network's output plus the mean of the
observation's action history) clipped to the action space as SB3's ``predict`` clips it, and the action map to
the command of the run's actuator (its env's ``action``), generated from the command table the actuator module
declares (``COMMAND``, :mod:`quadcopter_env.actuators.command`; an actuator without one is refused). Each
actuator module's ``COMMAND`` names its command and entries; docs/export.md tabulates the shipped ones.

Per-motor entries are in the order of the airframe the run was trained on (:data:`~agents.policies.MOTOR_ORDER`:
front, left, back, right on the '+' layout; M1 front-right, M2 back-right, M3 back-left, M4 front-left on the X
layout of ``cf2x``), which the header names. The observation size is the model's; the header's opening comment
names the run's task and every block of its observation layout (entries, meaning, unit, frame), and the header
defines what the caller's state starts from: ``quad_policy_hover_action`` (the action the env fills the action
history with at reset, the actuator's hover action of the nominal model), ``QUAD_POLICY_ACTION_HISTORY`` and the
position error integral's ``QUAD_POLICY_INTEGRAL_BOUND_M_S`` / ``QUAD_POLICY_INTEGRAL_RADIUS_M`` when the run
has them. The ONNX file carries the same in its metadata (:func:`~agents.export.onnx_export.onnx_metadata`).

After writing, the command checks the export against SB3's ``predict`` on observations recorded from the
policy's own flights and prints the largest action difference, and checks the export's command against
:func:`command_of_action` (for C this needs a C compiler, ``gcc`` or ``$CC``).

**A run folder is code.** Loading one unpickles its ``vecnormalize.pkl`` and ``model.zip``, which runs whatever
its author put there, as running their script would: export only run folders you made or trust.

===============  ============================================================================================
format           file
===============  ============================================================================================
``c``            ``policy.h``: weights as ``static const float`` arrays, ``quad_policy_action(obs, action)``,
                 the command (``quad_policy_motor_speeds(action, omega_rad_s)``,
                 ``quad_policy_pwm_counts(action, pwm_counts)`` or ``quad_policy_ctbr_setpoint(action,
                 setpoint)``), ``quad_policy_step(obs, command)``; C99, no allocation, only ``tanhf`` and
                 ``expf`` from libm (see docs/export.md for a Crazyflie firmware controller around it)
``onnx``         ``policy.onnx``: input ``obs`` ``(batch, obs_size)`` float32, outputs ``action``
                 ``(batch, 4)`` and the command ``(batch, 4)`` float32, named as above; made by
                 ``torch.onnx.export`` and needs the export extra (``pip install 'quadcopter_env[export]'``)
===============  ============================================================================================

:class:`CPolicyController` compiles a header with a small shim into a shared library and calls it through
ctypes, so the exported C policy flies in the env like any controller (``agents.evaluate``).

The parts, one module each: :mod:`agents.export.policy` (the run's policy as plain arrays, and the
observations the check records), :mod:`agents.export.command` (the command of the actuator's table, its float64
reference and tolerance), :mod:`agents.export.c_export` (the header and :class:`CPolicyController`),
:mod:`agents.export.onnx_export` (the ONNX file and :class:`OnnxPolicyController`); this module is the command.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.cli import OneLineParser
from agents.export.c_export import C_FLAGS, CPolicyController, c_compiler, c_header
from agents.export.command import COMMANDS, Command, command_of_action, command_table_of, command_tolerance
from agents.export.errors import ExportError
from agents.export.onnx_export import ONNX_OPSET, OnnxPolicyController, check_onnx_installed, onnx_module, write_onnx
from agents.export.policy import (
    ACTIVATIONS,
    ExportedPolicy,
    check_output_dir,
    check_run_folder,
    load_policy,
    record_observations,
    reference_actions,
)
from agents.policies import TRUST_NOTICE

__all__ = [
    "ACTIVATIONS",
    "COMMANDS",
    "C_FLAGS",
    "FILE_NAMES",
    "FORMATS",
    "ONNX_OPSET",
    "CPolicyController",
    "Command",
    "ExportError",
    "ExportedPolicy",
    "OnnxPolicyController",
    "c_compiler",
    "c_header",
    "check_export",
    "check_output_dir",
    "check_run_folder",
    "command_of_action",
    "command_table_of",
    "command_tolerance",
    "export",
    "load_policy",
    "main",
    "onnx_module",
    "record_observations",
    "reference_actions",
    "write_onnx",
]

FORMATS = ("c", "onnx")
#: File written for each format, in the output folder.
FILE_NAMES = {"c": "policy.h", "onnx": "policy.onnx"}


def export(run_dir: str | Path, fmt: str, output_dir: str | Path | None = None, check: bool = True) -> dict[str, Any]:
    """Export a run's policy; returns a summary (file, bytes, and the check against ``predict`` if made).

    Every argument is checked before anything is loaded or written.
    """
    if fmt not in FORMATS:
        raise ExportError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    run_dir = check_run_folder(run_dir)
    output_dir = check_output_dir(run_dir if output_dir is None else output_dir)
    if fmt == "onnx":
        check_onnx_installed()
    policy = load_policy(run_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    path = output_dir / FILE_NAMES[fmt]
    from agents.files import atomic_write, atomic_write_text

    if fmt == "c":
        atomic_write_text(path, c_header(policy))
    else:
        atomic_write(path, lambda tmp: write_onnx(policy, tmp))
    summary: dict[str, Any] = {
        "file": str(path),
        "bytes": path.stat().st_size,
        "obs_size": policy.obs_size,
        "network": [policy.input_size, *policy.widths],
        "heading_frame": policy.heading is not None,
        "activation": policy.activation,
        "normalized_obs": policy.obs_mean is not None,
        "parameters": policy.num_parameters,
        "motors": list(policy.motors),
        "actuator": policy.actuator,
        "command": policy.command.name,
        "command_entries": list(policy.command.entry_texts(policy.motors)),
        "task": policy.task,
        "observation": [block.as_dict() for block in policy.observation_blocks],
        "hover_action": [float(v) for v in policy.hover_action],
        "action_history": policy.action_history,
        "position_error_integral_m_s": policy.integral_bound_m_s,
        "position_error_integral_radius_m": policy.integral_radius_m,
    }
    if check:
        summary.update(check_export(policy, path, fmt))
    return summary


def check_export(policy: ExportedPolicy, path: Path, fmt: str, observations: int = 1000) -> dict[str, Any]:
    """The export's largest difference from ``predict`` on observations recorded from the policy's flights, and
    its command's from :func:`command_of_action` of its own actions.

    ================================  ==================================================================
    key                               value
    ================================  ==================================================================
    ``max_abs_error``                 largest action difference from ``predict``
    ``command_max_abs_error``         largest command difference per unit (``{"counts": 1.0, ...}``)
    ``command_entries_out_of_bound``  command entries farther than :func:`command_tolerance` (0: passes)
    ================================  ==================================================================
    """
    if fmt == "c" and c_compiler() is None:
        return {"checked": False, "reason": "no C compiler (gcc or $CC) to compile the header"}
    steps = 50
    obs = record_observations(policy.controller, policy.env_kwargs, episodes=max(1, observations // steps), steps=steps)
    expected = reference_actions(policy, obs)
    exported = CPolicyController(path) if fmt == "c" else OnnxPolicyController(path)
    if fmt == "c":
        actual = exported(obs)
        command = exported.command(actual)
    else:
        actual, command = exported.outputs(obs)
    error = np.abs(command.astype(np.float64) - command_of_action(policy, actual))
    units = np.array(policy.command.units)
    return {
        "checked": True,
        "observations": len(obs),
        "max_abs_error": float(np.abs(actual - expected).max()),
        "command_max_abs_error": {unit: float(error[:, units == unit].max()) for unit in dict.fromkeys(units)},
        "command_entries_out_of_bound": int(np.count_nonzero(error > command_tolerance(policy, actual))),
    }


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    """Run the command line; returns the export summary."""
    parser = OneLineParser(prog="python -m agents.export", description=__doc__.split("\n\n")[0], epilog=TRUST_NOTICE)
    parser.add_argument("run", type=Path, help="run folder written by python -m agents.train")
    # Not argparse choices: a bad format gets the same one-line error as every other bad argument.
    parser.add_argument("--format", "-f", required=True, metavar="{c,onnx}", help="c (a C99 header) or onnx")
    parser.add_argument("--output", "-o", type=Path, metavar="DIR", help="output folder (default: the run folder)")
    parser.add_argument("--no-check", action="store_true", help="skip the comparison with SB3's predict")
    args = parser.parse_args(argv)
    try:
        summary = export(args.run, args.format, args.output, check=not args.no_check)
    except ExportError as err:
        parser.fail(str(err))
    print(
        f"wrote {summary['file']} ({summary['bytes']:,} bytes): network "
        f"{' -> '.join(map(str, summary['network']))}, {summary['activation'].lower()}, "
        f"{summary['parameters']:,} parameters, observation normalisation "
        f"{'yes' if summary['normalized_obs'] else 'none'}; {_action_line(summary)}"
    )
    if summary.get("checked"):
        print(
            f"checked against SB3's predict on {summary['observations']} recorded observations: "
            f"largest action difference {summary['max_abs_error']:.2e}"
        )
        errors = ", ".join(f"{error:.2g} {unit}" for unit, error in summary["command_max_abs_error"].items())
        bad = summary["command_entries_out_of_bound"]
        print(
            f"checked {summary['command']} against the env's action map: largest difference {errors}, "
            + (f"{bad} entries beyond float32 rounding" if bad else "within float32 rounding"),
            file=sys.stderr if bad else sys.stdout,
        )
    elif "checked" in summary:
        print(f"not checked: {summary['reason']}", file=sys.stderr)
    return summary


def _action_line(summary: dict[str, Any]) -> str:
    """What the actions drive and which command the export computes from them."""
    command: Command = command_table_of(summary["actuator"])
    drives = (
        f"actions drive motors {', '.join(summary['motors'])}"
        if command.per_motor
        else f"actions are {', '.join(command.meanings)}"
    )
    return f"{drives}; command {command.name}: {command.summary}"
