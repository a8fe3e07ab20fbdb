"""The C99 export: a dependency-free header ``policy.h`` of an :class:`~agents.export_policy.ExportedPolicy`, and
:class:`CPolicyController`, which compiles a header with a small shim and flies it through ctypes."""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from agents.export_policy import COMMANDS, ExportedPolicy
from agents.heading_frame import DEGENERATE_NORM, HeadingBlocks
from agents.policies import LAYOUT_NAMES
from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.layout import ACTION_SIZE, action_history_slice

#: Flags the C header is checked with (the tests and :class:`CPolicyController` compile with them).
C_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")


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
    scratch = max(policy.input_size, *widths)
    arch = " -> ".join(str(n) for n in (policy.input_size, *widths))
    norm = policy.obs_mean is not None
    activation = _C_ACTIVATION[policy.activation].format(alpha=_c_float(policy.elu_alpha))
    command_arg = C_ARGUMENTS[policy.actuator]
    residual_doc = (
        f"\n * Residual: the action is the network's output plus the mean of the {policy.residual_history} actions"
        f" of the\n * observation's action history (its last {ACTION_SIZE * policy.residual_history} entries): keep"
        " feeding the history\n * as the env does."
        if policy.residual_history
        else ""
    )
    heading_doc = (
        "\n * Heading frame: the network reads the frame-N blocks turned to the vehicle's heading, and cos psi,"
        "\n * sin psi after the observation (agents/heading_frame.py), computed here from the observation."
        if policy.heading is not None
        else ""
    )
    command = policy.command
    parts = [
        f"""/* policy.h: the policy of {Path(policy.source).name} for {task_phrase(policy)}
 * (quadcopter_env, exported by python -m agents.export).
 *
{_interface_doc(policy)}
 *
{_observation_doc(policy)}
 *
 * Network: {arch}, {policy.activation.lower()} after each hidden layer.
 * Observation normalisation: {"the training statistics, in the header" if norm else "none"}.{residual_doc}{heading_doc}
 * Trained at {policy.control_hz:g} Hz. C99; no allocation ({scratch} floats of scratch on the stack); from libm only
 * tanhf, expf and sqrtf. Every function is static inline, so the header can be included where it is used.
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
{_command_defines(policy)}{_state_defines(policy)}"""
    ]
    if norm:
        parts.append(_c_array("quad_policy_obs_mean", policy.obs_mean))
        parts.append(_c_array("quad_policy_obs_std", policy.obs_std))
        parts.append(f"static const float quad_policy_clip_obs = {_c_float(policy.clip_obs)};")
    for k, (w, b) in enumerate(zip(policy.weights, policy.biases, strict=True)):
        parts.append(_c_array(f"quad_policy_w{k}", w))
        parts.append(_c_array(f"quad_policy_b{k}", b))
    parts.append(_c_array("quad_policy_hover_action", _hover_action(policy)))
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
    first = action_history_slice(n_obs, history).start
    if history:  # the history's mean, added to the network's output
        parts.append(
            f"""    float base[QUAD_POLICY_ACTION_SIZE];
    int i, j;
    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {{
        float sum = 0.0f;
        for (j = 0; j < {history}; j++) {{
            sum += obs[{first} + {ACTION_SIZE} * j + i];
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
    if policy.heading is not None:
        parts.append(_c_heading_frame(policy.heading, n_obs))
    n_in, src, dst = policy.input_size, "a", "b"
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

{_command_function(policy)}

static inline void quad_policy_step(const float obs[QUAD_POLICY_OBS_SIZE], float {command_arg}[QUAD_POLICY_ACTION_SIZE])
{{
    float action[QUAD_POLICY_ACTION_SIZE];
    quad_policy_action(obs, action);
    {command.c_function}(action, {command_arg});
}}

#endif /* QUAD_POLICY_H */
"""
    )
    return "\n".join(parts)


def _c_heading_frame(heading: HeadingBlocks, n_obs: int) -> str:
    """C statements turning ``a`` (the observation) to the heading frame, ``cos psi, sin psi`` after it, as
    :func:`agents.heading_frame.to_heading_frame` does."""
    r = heading.rotation
    pairs = heading.pairs()
    turns = "\n".join(
        f"        a[{i}] = c * obs[{i}] + s * obs[{j}];\n        a[{j}] = -s * obs[{i}] + c * obs[{j}];"
        for i, j in pairs
    )
    return f"""    {{ /* the heading frame: psi, the twist of R_NC about n_z (0 upside down) */
        float c = obs[{r}] + obs[{r + 4}];
        float s = obs[{r + 3}] - obs[{r + 1}];
        float norm = sqrtf(c * c + s * s);
        if (norm < {_c_float(DEGENERATE_NORM)}) {{
            c = 1.0f;
            s = 0.0f;
        }} else {{
            c = c / norm;
            s = s / norm;
        }}
{turns}
        a[{n_obs}] = c;
        a[{n_obs + 1}] = s;
    }}"""


#: The C argument of each actuator's command (today's ``omega_rad_s`` for motor speeds).
C_ARGUMENTS = {"motor_speeds": "omega_rad_s", "pwm": "pwm_counts", "ctbr": "setpoint"}


def task_phrase(policy: ExportedPolicy) -> str:
    """The run's task as the header names it: ``task 'track' (reference='circle')``, its config's task keywords."""
    given = ", ".join(f"{k}={v!r}" for k, v in policy.task_kwargs.items())
    return f"task {policy.task!r} ({given or 'the task defaults'})"


def _hover_action(policy: ExportedPolicy) -> np.ndarray:
    if policy.hover_action is None:
        raise ValueError(f"{policy.source}: the exported policy has no hover action (build it with load_policy)")
    return np.asarray(policy.hover_action, dtype=np.float32)


def _observation_doc(policy: ExportedPolicy) -> str:
    """The header comment's lines on the observation: every block of the run's layout (entries, meaning, unit,
    frame), then the state the caller keeps for the action history and the position error integral."""
    blocks = policy.observation_blocks
    width = max(len(f"obs[{b.start}..{b.stop - 1}]") for b in blocks)
    lines = [f"Observation: {policy.obs_size} floats, these blocks in order (frame N: world, z up; C: body):"]
    for b in blocks:
        where = f"obs[{b.start}..{b.stop - 1}]"
        lines.append(f"  {where:<{width}}  {b.name} ({b.size}): {b.meaning}; {b.unit}; frame {b.frame}")
    names = {b.name: b for b in blocks}
    if "position_error_integral_m_s" in names:
        b, e = names["position_error_integral_m_s"], names["position_error_m"]
        radius = (
            ", but a call with |e| > QUAD_POLICY_INTEGRAL_RADIUS_M leaves I as it is"
            if policy.integral_radius_m is not None
            else ""
        )
        lines += [
            "  Integral: the caller keeps I, 0 at the first call; before each later call, per axis,",
            "  I = clip(I + e dt, -QUAD_POLICY_INTEGRAL_BOUND_M_S, QUAD_POLICY_INTEGRAL_BOUND_M_S) with e = "
            f"obs[{e.start}..{e.stop - 1}]",
            f"  and dt = 1 / QUAD_POLICY_CONTROL_HZ{radius}; the call feeds I as obs[{b.start}..{b.stop - 1}].",
        ]
    if "action_history" in names:
        b = names["action_history"]
        lines += [
            "  Action history: the last QUAD_POLICY_ACTION_HISTORY actions this policy returned, oldest first; at",
            f"  the start fill all of obs[{b.start}..{b.stop - 1}] with quad_policy_hover_action, the action the env"
            " fills it",
            "  with at reset (the actuator's hover action of the nominal model).",
        ]
    return "\n".join(f" * {line}".rstrip() for line in lines)


def _state_defines(policy: ExportedPolicy) -> str:
    """The macros of the run's task and of the state a caller keeps (action history, position error integral)."""
    lines = [f'#define QUAD_POLICY_TASK "{policy.task}"']
    if policy.action_history:
        lines.append(f"#define QUAD_POLICY_ACTION_HISTORY {policy.action_history}")
    if policy.integral_bound_m_s is not None:
        lines.append(f"#define QUAD_POLICY_INTEGRAL_BOUND_M_S {_c_float(policy.integral_bound_m_s)}")
    if policy.integral_radius_m is not None:
        lines.append(f"#define QUAD_POLICY_INTEGRAL_RADIUS_M {_c_float(policy.integral_radius_m)}")
    return "\n".join(lines) + "\n"


def _interface_doc(policy: ExportedPolicy) -> str:
    """The header comment's lines on the functions: the action, the command (units, order) and how to send it."""
    command, arg = policy.command, C_ARGUMENTS[policy.actuator]
    layout = LAYOUT_NAMES[policy.layout]
    lines = [
        "quad_policy_action(obs, action): the deterministic action of the trained SB3 PPO policy",
        "  obs     float[QUAD_POLICY_OBS_SIZE], the env's observation (its blocks below; docs/export.md);",
    ]
    if command.per_motor:
        lines += [
            f"  action  float[QUAD_POLICY_ACTION_SIZE] in [-1, 1], one per motor of the {layout} the policy",
            f"          was trained on, in this order: {', '.join(policy.motors)}.",
        ]
    else:
        lines += [
            "  action  float[QUAD_POLICY_ACTION_SIZE] in [-1, 1]: collective thrust, roll rate, pitch rate, yaw rate",
            f"          (the policy was trained on the {layout}: {', '.join(policy.motors)}).",
        ]
    if policy.actuator == "motor_speeds":
        lines.append(f"{command.c_function}(action, {arg}): the env's action map to motor speeds (rad/s).")
    elif policy.actuator == "pwm":
        order = (
            "M1..M4 are the action's order"
            if policy.layout == "x"
            else "the '+' motors to M1..M4 as docs/export.md's airframe paragraph says"
        )
        lines += [
            f"{command.c_function}(action, {arg}): the env's action map (action=\"pwm\") to the firmware's 16-bit",
            f"  motor commands: {arg}[j] = floor((a_j + 1) / 2 * 65535 + 0.5), a clipped to [-1, 1], whole counts",
            "  0..65535 held in a float (exact; cast to uint16_t for the firmware), motors in the action's order.",
            "  With cflib (docs/export.md): params motorPowerSet.enable = 1, then each control period",
            f"  motorPowerSet.m1..m4 = (int){arg}[0..3] ({order});",
            "  this bypasses the firmware's controller.",
        ]
    else:
        lines += [
            f'{command.c_function}(action, {arg}): the env\'s action map (action="ctbr") to the rate-mode',
            f"  setpoint, a clipped to [-1, 1]: {arg}[0] the thrust command floor((a_0 + 1) / 2 * 65535 + 0.5),",
            f"  whole counts 0..65535 held in a float; {arg}[1], [2], [3] the roll, pitch, yaw rates w_x = 720 a_1,",
            "  w_y = 720 a_2, w_z = 400 a_3 (deg/s) of frame C (x forward, y left, z up: +w_y lowers the nose).",
            "  With cflib (docs/export.md): params flightmode.stabModeRoll = 0 and flightmode.stabModePitch = 0",
            "  (rate mode; yaw is in rate mode by default); cf.commander.send_setpoint(0, 0, 0, 0) once (thrust 0",
            "  unlocks the thrust), then each control period",
            f"  cf.commander.send_setpoint({arg}[1], {arg}[2], -{arg}[3], int({arg}[0])).",
            "  The firmware sends a thrust below 1000 as 0 and caps it at 60000; its yaw rate moves a yaw",
            "  setpoint that the attitude PID tracks (the env feeds the yaw rate to the rate PID).",
        ]
    lines.append(f"quad_policy_step(obs, {arg}): both.")
    return "\n".join(f" * {line}".rstrip() for line in lines)


def _command_defines(policy: ExportedPolicy) -> str:
    """The actuator's macros (none for motor speeds, whose header is as it always was)."""
    if policy.actuator == "motor_speeds":
        return ""
    lines = [f'#define QUAD_POLICY_ACTUATOR "{policy.actuator}"', "#define QUAD_POLICY_COUNTS_MAX 65535.0f"]
    if policy.actuator == "ctbr":
        for axis, rate in zip(("ROLL", "PITCH", "YAW"), fw.MAX_RATE_DPS, strict=True):
            lines.append(f"#define QUAD_POLICY_MAX_{axis}_RATE_DPS {_c_float(rate)}")
    return "\n".join(lines) + "\n"


#: The counts of an action entry, ``floor(x + 0.5)`` of ``x`` in [0, 65535], without libm.
_C_COUNTS = """/* The 16-bit command of an action entry, in a float: floor((a + 1) / 2 * 65535 + 0.5), a clipped to
 * [-1, 1]. The cast truncates, which is floor for the non-negative sum. */
static inline float quad_policy_counts(float a)
{
    return (float)(long)((quad_policy_clip(a, -1.0f, 1.0f) + 1.0f) * 0.5f * QUAD_POLICY_COUNTS_MAX + 0.5f);
}

"""


def _command_function(policy: ExportedPolicy) -> str:
    """The C map from the action to the actuator's command (:data:`~agents.export_policy.COMMANDS`)."""
    command, arg = policy.command, C_ARGUMENTS[policy.actuator]
    signature = f"static inline void {command.c_function}(const float action[QUAD_POLICY_ACTION_SIZE],"
    signature += "\n" + " " * (len("static inline void ") + len(command.c_function) + 1)
    signature += f"float {arg}[QUAD_POLICY_ACTION_SIZE])"
    if policy.actuator == "motor_speeds":
        body = f"""    int i;
    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {{
        float u = quad_policy_clip(action[i], -1.0f, 1.0f);
        {arg}[i] = QUAD_POLICY_OMEGA_MIN_RAD_S
                         + (u + 1.0f) * 0.5f * (QUAD_POLICY_OMEGA_MAX_RAD_S - QUAD_POLICY_OMEGA_MIN_RAD_S);
    }}"""
    elif policy.actuator == "pwm":
        body = f"""    int i;
    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {{
        {arg}[i] = quad_policy_counts(action[i]);
    }}"""
    else:
        body = f"""    {arg}[0] = quad_policy_counts(action[0]);
    {arg}[1] = quad_policy_clip(action[1], -1.0f, 1.0f) * QUAD_POLICY_MAX_ROLL_RATE_DPS;
    {arg}[2] = quad_policy_clip(action[2], -1.0f, 1.0f) * QUAD_POLICY_MAX_PITCH_RATE_DPS;
    {arg}[3] = quad_policy_clip(action[3], -1.0f, 1.0f) * QUAD_POLICY_MAX_YAW_RATE_DPS;"""
    helper = "" if policy.actuator == "motor_speeds" else _C_COUNTS
    return f"{helper}{signature}\n{{\n{body}\n}}"


_SHIM = """#include "policy.h"

int quad_policy_shim_obs_size(void) { return QUAD_POLICY_OBS_SIZE; }
int quad_policy_shim_action_size(void) { return QUAD_POLICY_ACTION_SIZE; }

void quad_policy_shim_hover_action(float *out)
{
    int i;
    for (i = 0; i < QUAD_POLICY_ACTION_SIZE; i++) {
        out[i] = quad_policy_hover_action[i];
    }
}

void quad_policy_shim_actions(const float *obs, float *action, long n)
{
    long k;
    for (k = 0; k < n; k++) {
        quad_policy_action(obs + k * QUAD_POLICY_OBS_SIZE, action + k * QUAD_POLICY_ACTION_SIZE);
    }
}

void quad_policy_shim_command(const float *action, float *command, long n)
{
    long k;
    for (k = 0; k < n; k++) {
        COMMAND_FUNCTION(action + k * QUAD_POLICY_ACTION_SIZE, command + k * QUAD_POLICY_ACTION_SIZE);
    }
}
"""

#: The header's ``#define QUAD_POLICY_ACTUATOR "<name>"``; a header without it is a motor-speed policy's.
_ACTUATOR_DEFINE = re.compile(r'^#define QUAD_POLICY_ACTUATOR "(\w+)"$', re.MULTILINE)


def header_actuator(text: str) -> str:
    """The actuator a header's command is for (:data:`~agents.export_policy.COMMANDS`), from its text."""
    match = _ACTUATOR_DEFINE.search(text)
    actuator = match.group(1) if match else "motor_speeds"
    if actuator not in COMMANDS:
        raise ValueError(f"the header's QUAD_POLICY_ACTUATOR is {actuator!r}; known: {', '.join(COMMANDS)}")
    return actuator


def c_compiler() -> str | None:
    """The C compiler to use: ``$CC``, else ``gcc``, else ``cc``; None if none is found."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return name
    return None


class CPolicyController:
    """An exported C header as a :class:`~quadcopter_env.control.lqr.Controller`, called through ctypes.

    The header is compiled with a small shim (:data:`C_FLAGS`, ``-O2``) into a shared library in a temporary
    folder, which is deleted once the library is loaded. Observations ``(..., obs_size)`` go in as float32,
    actions ``(..., 4)`` in [-1, 1] come out; :meth:`command` maps actions to the command of the header's
    actuator (:attr:`actuator`, :data:`~agents.export_policy.COMMANDS`).
    """

    def __init__(self, header: str | Path, cc: str | None = None) -> None:
        header = Path(header)
        if not header.is_file():
            raise FileNotFoundError(f"C policy header {header} does not exist: write it with python -m agents.export")
        cc = cc or c_compiler()
        if cc is None:
            raise RuntimeError("compiling the C policy needs a C compiler: install gcc or set CC")
        self.header = header
        #: the env's ``action`` keyword the header's command is for
        self.actuator = header_actuator(header.read_text())
        shim = _SHIM.replace("COMMAND_FUNCTION", COMMANDS[self.actuator].c_function)
        with tempfile.TemporaryDirectory(prefix="quad_policy_") as tmp:
            shutil.copyfile(header, Path(tmp) / "policy.h")
            (Path(tmp) / "shim.c").write_text(shim)
            library = Path(tmp) / "libquad_policy.so"
            command = [cc, *C_FLAGS, "-O2", "-fPIC", "-shared", "-o", str(library), "shim.c", "-lm"]
            result = subprocess.run(command, cwd=tmp, capture_output=True, text=True, check=False)
            if result.returncode != 0:
                raise RuntimeError(f"{' '.join(command)} failed on {header}:\n{result.stderr}")
            self._lib = ctypes.CDLL(str(library))  # stays mapped after the file is deleted
        floats = np.ctypeslib.ndpointer(dtype=np.float32, flags="C_CONTIGUOUS")
        for name, arg in (("quad_policy_shim_actions", floats), ("quad_policy_shim_command", floats)):
            function = getattr(self._lib, name)
            function.argtypes = [arg, floats, ctypes.c_long]
            function.restype = None
        self.obs_size = int(self._lib.quad_policy_shim_obs_size())
        self.action_size = int(self._lib.quad_policy_shim_action_size())
        self._lib.quad_policy_shim_hover_action.argtypes = [floats]
        self._lib.quad_policy_shim_hover_action.restype = None
        #: the header's ``quad_policy_hover_action``: what to fill the action history with at the start
        self.hover_action = np.empty(self.action_size, dtype=np.float32)
        self._lib.quad_policy_shim_hover_action(self.hover_action)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        if obs.shape[-1:] != (self.obs_size,):
            raise ValueError(f"observations must have shape (..., {self.obs_size}) for {self.header}, got {obs.shape}")
        flat = obs.reshape(-1, self.obs_size)
        action = np.empty((flat.shape[0], self.action_size), dtype=np.float32)
        self._lib.quad_policy_shim_actions(flat, action, flat.shape[0])
        return action.reshape(*obs.shape[:-1], self.action_size)

    def command(self, action: np.ndarray) -> np.ndarray:
        """The header's command (float32) of actions ``(..., 4)``: motor speeds (rad/s), PWM counts or the
        ctbr setpoint, as :attr:`actuator` takes (:data:`~agents.export_policy.COMMANDS`)."""
        action = np.ascontiguousarray(action, dtype=np.float32)
        if action.shape[-1:] != (self.action_size,):
            raise ValueError(f"actions must have shape (..., {self.action_size}) for {self.header}, got {action.shape}")
        flat = action.reshape(-1, self.action_size)
        command = np.empty_like(flat)
        self._lib.quad_policy_shim_command(flat, command, flat.shape[0])
        return command.reshape(action.shape)

    def motor_speeds(self, action: np.ndarray) -> np.ndarray:
        """Motor speeds (rad/s, float32) of actions, by the header's action map (a motor-speed policy's header)."""
        if self.actuator != "motor_speeds":
            raise ValueError(
                f"{self.header} is a policy for action={self.actuator!r}, whose command is not motor speeds: "
                "use command()"
            )
        return self.command(action)

    def __repr__(self) -> str:
        return f"CPolicyController({str(self.header)!r})"
