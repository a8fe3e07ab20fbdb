"""The C99 export: a dependency-free header ``policy.h`` of an :class:`~agents.export_policy.ExportedPolicy`, and
:class:`CPolicyController`, which compiles a header with a small shim and flies it through ctypes."""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from agents.export_policy import ExportedPolicy
from agents.policies import LAYOUT_NAMES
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
    scratch = max(n_obs, *widths)
    arch = " -> ".join(str(n) for n in (n_obs, *widths))
    norm = policy.obs_mean is not None
    activation = _C_ACTIVATION[policy.activation].format(alpha=_c_float(policy.elu_alpha))
    residual_doc = (
        f"\n * Residual: the action is the network's output plus the mean of the {policy.residual_history} actions"
        f" of the\n * observation's action history (its last {ACTION_SIZE * policy.residual_history} entries): keep"
        " feeding the history\n * as the env does."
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
