"""The C99 export: a dependency-free header ``policy.h`` of an :class:`~agents.export.policy.ExportedPolicy`, and
:class:`CPolicyController`, which compiles a header with a small shim and flies it through ctypes.

The header's command map is generated from the run's actuator's command table
(:mod:`quadcopter_env.actuators.command`): no actuator is named here. (Some 500 lines: the header's one template
and the generators of its parts, which read each other.)"""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from agents.export.command import COMMANDS, _Tables
from agents.export.policy import ExportedPolicy
from agents.heading_frame import DEGENERATE_NORM, HeadingBlocks
from agents.policies import LAYOUT_NAMES
from quadcopter_env.actuators.command import MODEL_BOUNDS, CommandEntry, CommandTable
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
    command_arg = policy.command.c_argument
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


#: The C argument of each actuator's command (its table's ``c_argument``: ``omega_rad_s`` for motor speeds).
C_ARGUMENTS = _Tables(lambda table: table.c_argument)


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
    """The header comment's lines on the functions: the action, the command (units, order) and how to send it,
    the last from the command table's ``usage``."""
    command = policy.command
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
            f"  action  float[QUAD_POLICY_ACTION_SIZE] in [-1, 1]: {', '.join(command.meanings)}",
            f"          (the policy was trained on the {layout}: {', '.join(policy.motors)}).",
        ]
    order = (
        "M1..M4 are the action's order"
        if policy.layout == "x"
        else "the '+' motors to M1..M4 as docs/export.md's airframe paragraph says"
    )
    for line in command.usage:
        lines.append(line.format(function=command.c_function, arg=command.c_argument, order=order))
    for j, text in enumerate(command.entry_texts(policy.motors)):
        lines.append(f"  {command.c_argument}[{j}]: {text}")
    lines.append(f"quad_policy_step(obs, {command.c_argument}): both.")
    return "\n".join(f" * {line}".rstrip() for line in lines)


def _numeric_macros(command: CommandTable) -> dict[str, float]:
    """The table's ``#define QUAD_POLICY_<macro>`` of each entry's numeric ``high``, in entry order."""
    macros: dict[str, float] = {}
    for entry in command.entries:
        if entry.macro is not None:
            if entry.macro in macros and macros[entry.macro] != float(entry.high):
                raise ValueError(f"command table of {command.actuator!r}: macro {entry.macro} has two values")
            macros[entry.macro] = float(entry.high)
    return macros


def _command_defines(policy: ExportedPolicy) -> str:
    """The actuator's macros: its name, and the bounds its command table names."""
    lines = [f'#define QUAD_POLICY_ACTUATOR "{policy.actuator}"']
    for macro, value in _numeric_macros(policy.command).items():
        lines.append(f"#define QUAD_POLICY_{macro} {_c_float(value)}")
    return "\n".join(lines) + "\n"


def _c_bound(entry: CommandEntry, bound: float | str) -> str:
    """A bound in C: the model parameter's macro, the entry's macro (of ``high``) or a float literal."""
    if isinstance(bound, str):
        return MODEL_BOUNDS[bound][1]
    if entry.macro is not None and bound == entry.high:
        return f"QUAD_POLICY_{entry.macro}"
    return _c_float(bound)


def _c_entry(entry: CommandEntry, u: str) -> str:
    """The C expression of one command entry of the clipped action ``u`` (:mod:`quadcopter_env.actuators.command`).

    A count is ``floor(c + 0.5)`` by a cast, which truncates, so floor for the non-negative ``c``: no libm.
    """
    high = _c_bound(entry, entry.high)
    if entry.symmetric:
        value = f"{u} * {high}"
    elif not isinstance(entry.low, str) and entry.low == 0:
        value = f"({u} + 1.0f) * 0.5f * {high}"
    else:
        low = _c_bound(entry, entry.low)
        value = f"{low} + ({u} + 1.0f) * 0.5f * ({high} - {low})"
    return f"(float)(long)({value} + 0.5f)" if entry.counts else value


def _command_function(policy: ExportedPolicy) -> str:
    """The C map from the action to the actuator's command, entry by entry from its command table."""
    command = policy.command
    arg = command.c_argument
    signature = f"static inline void {command.c_function}(const float action[QUAD_POLICY_ACTION_SIZE],"
    signature += "\n" + " " * (len("static inline void ") + len(command.c_function) + 1)
    signature += f"float {arg}[QUAD_POLICY_ACTION_SIZE])"
    body = ["    float u;"]
    for j, entry in enumerate(command.entries):
        body.append(f"    u = quad_policy_clip(action[{j}], -1.0f, 1.0f);")
        body.append(f"    {arg}[{j}] = {_c_entry(entry, 'u')};")
    doc = "/* The command of each action entry, a clipped to [-1, 1]: low + (a + 1) / 2 (high - low) (high a on a\n"
    doc += (
        " * symmetric range), counts rounded half up (the env's action map; quadcopter_env/actuators/command.py). */\n"
    )
    return f"{doc}{signature}\n{{\n" + "\n".join(body) + "\n}"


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
    """The actuator a header's command is for (its command table: :data:`~agents.export.command.COMMANDS`), from
    its text; a header without ``QUAD_POLICY_ACTUATOR`` (written before every header had it) is a motor-speed one."""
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
    actuator (:attr:`actuator`, :data:`~agents.export.command.COMMANDS`).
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
        ctbr setpoint, as :attr:`actuator` takes (:data:`~agents.export.command.COMMANDS`)."""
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
