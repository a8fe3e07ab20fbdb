"""Policy export: the C header and the ONNX file act as SB3's deterministic predict; the C policy flies."""

from __future__ import annotations

import importlib.util
import re
import shutil
import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from run_helpers import untrained_run

from agents.config import CONFIG_DIR, apply_overrides, load_config
from agents.export import (
    C_FLAGS,
    COMMANDS,
    CPolicyController,
    ExportError,
    OnnxPolicyController,
    c_compiler,
    c_header,
    command_of_action,
    command_tolerance,
    load_policy,
    main,
    record_observations,
    reference_actions,
)
from agents.policies import MOTOR_ORDER, load_controller
from agents.train import train
from quadcopter_env.actuators import crazyflie_firmware as fw
from quadcopter_env.actuators import ctbr as actuator_ctbr
from quadcopter_env.engine.settings import EnvSettings
from quadcopter_env.layout import Layout, observation_layout
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.tasks.hover import motor_speeds_from_action

pytestmark = pytest.mark.skipif(c_compiler() is None, reason="the C export is compiled with gcc (or $CC)")

#: A few seconds of training: real run folders (model.zip, vecnormalize.pkl, config.yaml), barely trained.
TINY = [
    "n_envs=16",
    "n_steps=64",
    "batch_size=256",
    "n_epochs=2",
    "n_timesteps=1024",
    "eval_freq=1024",
    "eval_episodes=10",
    "stop_successes=10",
    "env.episode_seconds=5.0",
]
#: Policies the export must handle: both policy classes, every activation, several widths and depths, with
#: and without observation normalisation.
VARIANTS = {
    "hover_tanh": [],  # the shipped config's policy: HoverPolicy, tanh, pi [32, 32], no normalisation
    "mlp_relu_norm": [
        "policy=MlpPolicy",
        "policy_kwargs={activation_fn: relu, net_arch: [16]}",
        "normalize.norm_obs=true",
    ],
    "hover_elu_norm": [
        "policy_kwargs.activation_fn=elu",
        "policy_kwargs.net_arch={pi: [24, 16, 8], vf: [8]}",
        "normalize.norm_obs=true",
    ],
}
#: hover_tanh with the action biases moved by +-1.5 (saved as a run of its own): its actions hit both bounds.
SATURATED = "hover_tanh_saturated"
CRAZYFLIE = PRESETS["crazyflie"]
#: Motor speeds of the exports may differ from the float64 action map by float32 rounding (rad/s).
OMEGA_ATOL = 1e-6 * CRAZYFLIE.omega_max


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("runs")
    out = {}
    for name, extra in VARIANTS.items():
        config = apply_overrides(load_config(), [*TINY, *extra])
        out[name] = train(config, output_dir=root, run_name=name).run_dir
    from stable_baselines3 import PPO

    out[SATURATED] = shutil.copytree(out["hover_tanh"], root / SATURATED)
    model = PPO.load(out[SATURATED] / "model.zip", device="cpu")
    with torch.no_grad():
        model.policy.action_net.bias += torch.tensor([1.5, -1.5, 1.5, -1.5])
    model.save(out[SATURATED] / "model.zip")
    return out


@pytest.fixture(scope="module")
def observations(runs):
    """1,000 observations recorded from each run's own flights, and 200 far outside them (saturating)."""
    out = {}
    for name, run in runs.items():
        controller, env_kwargs = load_controller(run)
        recorded = record_observations(controller, env_kwargs, episodes=20, steps=50, seed=7)
        out[name] = (recorded, 30.0 * recorded[:200])
    return out


def compile_object(header, tmp_path, body: str, optimize: str = "-O0"):
    source = tmp_path / "use_policy.c"
    source.write_text(f'#include "{header.name}"\n\n{body}\n')
    obj = tmp_path / "use_policy.o"
    result = subprocess.run(
        [c_compiler(), *C_FLAGS, optimize, "-c", "-o", str(obj), str(source)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return obj


# ----------------------------------------------------------------------------------------------------
# The C header


@pytest.mark.parametrize("variant", [*VARIANTS, SATURATED])
def test_c_header_equals_predict_on_1000_recorded_observations(variant, runs, observations, tmp_path):
    summary = main([str(runs[variant]), "--format", "c", "--output", str(tmp_path), "--no-check"])
    header = tmp_path / "policy.h"
    assert summary["file"] == str(header)
    policy = load_policy(runs[variant])
    controller = CPolicyController(header)
    assert controller.obs_size == policy.obs_size == 12 and controller.action_size == 4
    recorded, far = observations[variant]
    assert recorded.shape == (1000, 12)
    for obs in (recorded, far):
        expected = reference_actions(policy, obs)
        actual = controller(obs)
        assert actual.dtype == np.float32 and actual.shape == expected.shape
        np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-5)
        omega = motor_speeds_from_action(expected, CRAZYFLIE)
        np.testing.assert_allclose(controller.motor_speeds(actual), omega, rtol=0, atol=OMEGA_ATOL)
    if variant == SATURATED:  # the clipping to the action space is exercised
        assert np.any(expected == 1.0) and np.any(expected == -1.0)


@pytest.mark.parametrize(
    ("variant", "libm"), [("hover_tanh", {"tanhf"}), ("mlp_relu_norm", set()), ("hover_elu_norm", {"expf"})]
)
def test_c_header_compiles_strictly_and_needs_nothing_but_tanhf_or_expf(variant, libm, runs, tmp_path):
    policy = load_policy(runs[variant])
    header = tmp_path / "policy.h"
    header.write_text(c_header(policy))
    text = header.read_text()
    assert "static const float quad_policy_w0[" in text and "malloc" not in text
    assert ("quad_policy_obs_mean" in text) == variant.endswith("_norm")
    # One function used, the rest unused: still no warning under -Wall -Wextra -Werror -pedantic.
    body = "void fly(const float *obs, float *omega) { quad_policy_step(obs, omega); }"
    obj = compile_object(header, tmp_path, body)
    undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout.split()
    assert {s for s in undefined if s != "U"} == libm
    compile_object(header, tmp_path, "int unused_header_only;", optimize="-O2")


def test_the_observation_size_is_the_models(tmp_path):
    """A policy for another observation size than the default's 12 (the rotation-matrix observation's 18); a
    config whose env gives another size than the model reads is refused, naming both."""

    class Env18(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (18,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(18, np.float32), {}

        def step(self, action):
            return np.zeros(18, np.float32), 0.0, False, False, {}

    from stable_baselines3 import PPO

    run = tmp_path / "run18"
    run.mkdir()
    model = PPO("MlpPolicy", Env18(), policy_kwargs={"net_arch": [20, 12]}, seed=3, device="cpu", n_steps=64)
    model.save(run / "model.zip")
    (run / "config.yaml").write_text(yaml.safe_dump({"env": {}}))
    refusal = "the model reads 18 observation entries, but the env of its config.yaml gives 12: the config does not"
    with pytest.raises(ExportError, match=re.escape(refusal)):
        load_policy(run)
    (run / "config.yaml").write_text(yaml.safe_dump({"env": {"observation": "rotation_matrix"}}))
    policy = load_policy(run)
    assert policy.obs_size == 18 and policy.widths == (20, 12, 4)
    (tmp_path / "policy.h").write_text(c_header(policy))
    controller = CPolicyController(tmp_path / "policy.h")
    obs = np.random.default_rng(0).normal(size=(500, 18)).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(controller(obs), np.clip(expected, -1, 1), rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 18\)"):
        controller(np.zeros((2, 12), np.float32))


# ----------------------------------------------------------------------------------------------------
# ONNX


@pytest.mark.parametrize("variant", [*VARIANTS, SATURATED])
def test_onnx_equals_predict_on_1000_recorded_observations(variant, runs, observations, tmp_path, capsys):
    main([str(runs[variant]), "--format", "onnx", "--output", str(tmp_path)])
    out = capsys.readouterr().out
    assert f"wrote {tmp_path / 'policy.onnx'}" in out and "largest action difference" in out
    import onnx

    graph = onnx.load(str(tmp_path / "policy.onnx")).graph
    assert [i.name for i in graph.input] == ["obs"]
    assert [o.name for o in graph.output] == ["action", "motor_speeds_rad_s"]
    policy = load_policy(runs[variant])
    session = OnnxPolicyController(tmp_path / "policy.onnx")
    for obs in observations[variant]:
        expected = reference_actions(policy, obs)
        action, omega = session.outputs(obs)
        np.testing.assert_allclose(action, expected, rtol=0, atol=1e-5)
        np.testing.assert_allclose(omega, motor_speeds_from_action(expected, CRAZYFLIE), rtol=0, atol=OMEGA_ATOL)
    assert session(observations[variant][0][:1]).shape == (1, 4)  # the batch size is free


def test_a_residual_history_policy_exports_as_predict_acts(tmp_path):
    """The exports add the mean of the observation's newest actions to the network's output, as the policy does."""
    torch.set_num_threads(1)
    extra = ["env.action_history=2", "policy_kwargs={net_arch: {pi: [16, 16], vf: [8]}, residual_history: 2}"]
    run = train(apply_overrides(load_config(), [*TINY, *extra]), output_dir=tmp_path, run_name="residual").run_dir
    with torch.no_grad():  # a trained-looking change: the network's output alone would not match
        model = load_controller(run)[0].model
        model.policy.action_net.bias += torch.tensor([0.1, -0.2, 0.3, -0.4])
        model.save(run / "model.zip")
    policy = load_policy(run)
    assert policy.residual_history == 2 and policy.obs_size == 12 + 4 * 2
    controller, env_kwargs = load_controller(run)
    recorded = record_observations(controller, env_kwargs, episodes=20, steps=50, seed=7)
    recorded[:, -8:] = np.random.default_rng(1).uniform(-1, 1, (1000, 8))  # the whole history, averaged
    expected = reference_actions(policy, recorded)
    history_mean = recorded[:, -8:].reshape(1000, 2, 4).mean(axis=1)
    assert np.max(np.abs(expected - np.clip(history_mean, -1, 1))) > 0.05  # the network's part is not zero
    (tmp_path / "c").mkdir()
    main([str(run), "--format", "c", "--output", str(tmp_path / "c"), "--no-check"])
    np.testing.assert_allclose(CPolicyController(tmp_path / "c" / "policy.h")(recorded), expected, rtol=0, atol=1e-5)
    main([str(run), "--format", "onnx", "--output", str(tmp_path / "onnx"), "--no-check"])
    action, _ = OnnxPolicyController(tmp_path / "onnx" / "policy.onnx").outputs(recorded)
    np.testing.assert_allclose(action, expected, rtol=0, atol=1e-5)


def test_a_heading_frame_policy_exports_as_predict_acts(tmp_path):
    """The exports turn the observation to the vehicle's heading before the first layer, as the policy's features
    extractor does, at every yaw (thrown starts: any heading, up to 90 degrees of tilt)."""
    torch.set_num_threads(1)
    config = apply_overrides(
        load_config(CONFIG_DIR / "ppo_hover_cf2x_ctbr.yaml"),
        [*ACTUATOR_TINY, "policy_kwargs.heading_frame=true", "env.max_tilt_rad=3.14159"],
    )
    run = train(config, output_dir=tmp_path, run_name="heading").run_dir
    policy = load_policy(run)
    assert policy.heading is not None and policy.input_size == policy.obs_size + 2
    controller, env_kwargs = load_controller(run)
    thrown = {**env_kwargs, "start_euler_rad": [1.5, 1.5, 3.14159], "start_body_rate_rad_s": 4.0}
    recorded = record_observations(controller, thrown, episodes=20, steps=50, seed=7)
    expected = reference_actions(policy, recorded)
    with torch.no_grad():  # the same layers on the observation as it is would act otherwise
        sb3 = policy.model.policy
        as_observed = torch.as_tensor(np.c_[recorded, np.ones((1000, 2), np.float32)])
        unturned = sb3.action_net(sb3.mlp_extractor.policy_net(as_observed))
        unturned = np.clip(unturned.numpy() + sb3.history_mean(torch.as_tensor(recorded)).numpy(), -1, 1)
    assert np.max(np.abs(unturned - expected)) > 1e-3
    header = tmp_path / "c" / "policy.h"
    main([str(run), "--format", "c", "--output", str(header.parent), "--no-check"])
    np.testing.assert_allclose(CPolicyController(header)(recorded), expected, rtol=0, atol=1e-5)
    obj = compile_object(header, header.parent, "void fly(const float *obs, float *s) { quad_policy_step(obs, s); }")
    undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout.split()
    assert {s for s in undefined if s != "U"} == {"tanhf", "sqrtf"}
    main([str(run), "--format", "onnx", "--output", str(tmp_path / "onnx"), "--no-check"])
    action, _ = OnnxPolicyController(tmp_path / "onnx" / "policy.onnx").outputs(recorded)
    np.testing.assert_allclose(action, expected, rtol=0, atol=1e-5)


# ----------------------------------------------------------------------------------------------------
# The command of the pwm and ctbr actuators

#: The fast cf2x recipe (rotation_matrix, 8 past actions, a residual policy), trained for one rollout of 1,024
#: steps per actuator; never evaluated.
ACTUATOR_TINY = ["n_envs=16", "n_steps=64", "batch_size=256", "n_epochs=2", "n_timesteps=1024", "eval_freq=1048576"]
ACTUATORS = ("pwm", "ctbr")


@pytest.fixture(scope="module")
def actuator_runs(tmp_path_factory):
    """Per actuator: its run folder, and 1,000 observations of its flights and 200 far outside them."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("actuators")
    out = {}
    for action in ACTUATORS:
        config = apply_overrides(
            load_config(CONFIG_DIR / "ppo_hover_cf2x_fast.yaml"), [*ACTUATOR_TINY, f"env.action={action}"]
        )
        run = train(config, output_dir=root, run_name=action).run_dir
        controller, env_kwargs = load_controller(run)
        recorded = record_observations(controller, env_kwargs, episodes=20, steps=50, seed=7)
        out[action] = (run, recorded, 30.0 * recorded[:200])
    return out


def env_command(action_name, actions):
    """The env's own map of float32 actions ``(n, 4)`` to the actuator's command, float64: the firmware
    transcription's ``command_counts_s`` for pwm, and the ctbr actuator's ``command_s`` (its state's thrust
    counts and setpoint, whose pitch is the firmware's -w_y) for ctbr."""
    out = np.empty(actions.shape)
    for k, a in enumerate(np.asarray(actions, dtype=np.float64)):
        if action_name == "pwm":
            out[k] = [fw.command_counts_s(min(1.0, max(-1.0, x))) for x in a]
        else:
            state, cmd = np.zeros(actuator_ctbr.STATE_SIZE), np.zeros(4)
            actuator_ctbr.command_s(actuator_ctbr.row(PRESETS["cf2x"]), state, np.zeros(0), a.copy(), cmd)
            thrust = state[actuator_ctbr.STATE["thrust_counts"]]
            roll, pitch, yaw = state[actuator_ctbr.STATE["rate_setpoint_dps"]]
            out[k] = [thrust[0], roll, -pitch, yaw]
    return out


def assert_command_within_rounding(policy, action, command):
    """``command`` is :func:`command_of_action` of ``action``, to float32 rounding (1 count only at ties)."""
    assert command.dtype == np.float32 and command.shape == action.shape
    expected = command_of_action(policy, action)
    error = np.abs(command.astype(np.float64) - expected)
    tolerance = command_tolerance(policy, action)
    assert np.all(error <= tolerance), np.max(error - tolerance)
    counts = COMMANDS[policy.actuator].counts
    assert np.all(command[:, counts] == np.round(command[:, counts]))  # whole counts
    assert np.all((command[:, counts] >= 0) & (command[:, counts] <= 65535))
    assert np.any(np.abs(command + 1.0 - expected) > tolerance)  # a command one count or unit off would fail


@pytest.mark.parametrize("action", ACTUATORS)
def test_the_header_of_a_pwm_or_ctbr_run_gives_predicts_action_and_its_command(action, actuator_runs, tmp_path, capsys):
    run, recorded, far = actuator_runs[action]
    summary = main([str(run), "--format", "c", "--output", str(tmp_path)])
    out = capsys.readouterr().out
    command = COMMANDS[action]
    assert summary["actuator"] == action and summary["command"] == command.name
    assert summary["checked"] and summary["max_abs_error"] < 1e-5 and summary["command_entries_out_of_bound"] == 0
    assert f"checked {command.name} against the env's action map: largest difference" in out
    assert "within float32 rounding" in out and f"command {command.name}: {command.summary}" in out
    header = tmp_path / "policy.h"
    text = header.read_text()
    comment = " ".join(text[: text.index("*/")].replace("*", " ").split())
    policy = load_policy(run)
    assert policy.actuator == action and policy.obs_size == 53
    controller = CPolicyController(header)
    assert controller.actuator == action
    with pytest.raises(ValueError, match=f"a policy for action='{action}', whose command is not motor speeds"):
        controller.motor_speeds(np.zeros((1, 4), np.float32))
    for obs in (recorded, far):
        expected = reference_actions(policy, obs)
        actual = controller(obs)
        np.testing.assert_allclose(actual, expected, rtol=0, atol=1e-5)
        assert_command_within_rounding(policy, actual, controller.command(actual))
    assert np.any(np.abs(expected) == 1.0)  # far from its flights the policy saturates: the clipping is exercised
    if action == "pwm":
        assert f"{command.c_function}(action, pwm_counts): the env's action map" in comment
        assert "motors in the action's order" in comment and "M1 front-right, M2 back-right" in comment
        assert "motorPowerSet.enable = 1" in comment
        assert f"actions drive motors {', '.join(policy.motors)}" in out
    else:
        assert "setpoint[1], [2], [3] the roll, pitch, yaw rates w_x = 720 a_1, w_y = 720 a_2, w_z = 400 a_3" in comment
        assert "(deg/s) of frame C (x forward, y left, z up" in comment
        assert "cf.commander.send_setpoint(setpoint[1], setpoint[2], -setpoint[3], int(setpoint[0]))" in comment
        assert "flightmode.stabModeRoll = 0 and flightmode.stabModePitch = 0" in comment
        assert "actions are thrust command, roll rate w_x, pitch rate w_y, yaw rate w_z" in out
    assert f'#define QUAD_POLICY_ACTUATOR "{action}"' in text and "quad_policy_motor_speeds" not in text
    body = "void fly(const float *obs, float *command) { quad_policy_step(obs, command); }"
    obj = compile_object(header, tmp_path, body)
    undefined = subprocess.run(["nm", "-u", str(obj)], capture_output=True, text=True, check=True).stdout.split()
    assert {s for s in undefined if s != "U"} == {"tanhf"}  # the counts need no floorf


@pytest.mark.parametrize("action", ACTUATORS)
def test_the_headers_command_is_the_envs_own_action_map(action, actuator_runs, tmp_path):
    """Actions over and beyond [-1, 1], and at the half counts where rounding turns: the header's command is the
    env's (the ctbr actuator's state after its command, the firmware transcription's counts for pwm)."""
    run = actuator_runs[action][0]
    (tmp_path / "policy.h").write_text(c_header(load_policy(run)))
    controller = CPolicyController(tmp_path / "policy.h")
    rng = np.random.default_rng(3)
    ties = (2.0 * (rng.integers(0, 65535, (200, 4)) + 0.5) / 65535.0 - 1.0).astype(np.float32)
    actions = np.concatenate(
        [rng.uniform(-1.3, 1.3, (4000, 4)).astype(np.float32), ties, np.array([[-1, 1, 0, -1], [1, -1, 1, 0]])]
    ).astype(np.float32)
    expected = env_command(action, actions)
    policy = load_policy(run)
    np.testing.assert_array_equal(command_of_action(policy, actions), expected)  # the reference is the env's map
    command = controller.command(actions)
    assert_command_within_rounding(policy, actions, command)
    counts = COMMANDS[action].counts
    uniform = slice(0, 4000)
    # The 1-count allowance is for the few actions at a half count, not a blanket; elsewhere float32 rounds alike.
    assert np.mean(command_tolerance(policy, actions[uniform])[:, counts] > 0) < 0.05
    assert np.mean(command[uniform][:, counts] != expected[uniform][:, counts]) < 0.01
    np.testing.assert_array_equal(command[-2:], env_command(action, actions[-2:]))
    if action == "ctbr":
        np.testing.assert_array_equal(command[-2:], [[0, 720, 0, -400], [65535, -720, 720, 0]])


@pytest.mark.parametrize("action", ACTUATORS)
def test_the_onnx_file_of_a_pwm_or_ctbr_run_gives_predicts_action_and_its_command(
    action, actuator_runs, tmp_path, capsys
):
    pytest.importorskip("onnxruntime")
    run, recorded, far = actuator_runs[action]
    summary = main([str(run), "--format", "onnx", "--output", str(tmp_path)])
    assert summary["checked"] and summary["command_entries_out_of_bound"] == 0
    assert f"checked {COMMANDS[action].name} against the env's action map" in capsys.readouterr().out
    import onnx

    graph = onnx.load(str(tmp_path / "policy.onnx")).graph
    assert [o.name for o in graph.output] == ["action", COMMANDS[action].name]
    policy = load_policy(run)
    session = OnnxPolicyController(tmp_path / "policy.onnx")
    assert session.command_name == COMMANDS[action].name
    for obs in (recorded, far):
        action_out, command = session.outputs(obs)
        np.testing.assert_allclose(action_out, reference_actions(policy, obs), rtol=0, atol=1e-5)
        assert_command_within_rounding(policy, action_out, command)
        tolerance = command_tolerance(policy, action_out)
        assert np.all(np.abs(command - env_command(action, action_out)) <= tolerance)


# ----------------------------------------------------------------------------------------------------
# The command line


def test_export_writes_into_the_run_folder_by_default_and_checks_itself(runs, capsys):
    summary = main([str(runs["hover_elu_norm"]), "--format", "c"])
    out = capsys.readouterr().out
    header = runs["hover_elu_norm"] / "policy.h"
    assert summary["file"] == str(header) and summary["bytes"] == header.stat().st_size
    assert summary["network"] == [12, 24, 16, 8, 4] and summary["normalized_obs"]
    assert summary["checked"] and summary["observations"] == 1000 and summary["max_abs_error"] < 1e-5
    assert "checked against SB3's predict on 1000 recorded observations" in out


@pytest.mark.parametrize(
    ("model", "motors"),
    [
        ("crazyflie", "'+' layout the policy was trained on, in this order: front, left, back, right."),
        (
            "cf2x",
            "X layout the policy was trained on, in this order: M1 front-right, M2 back-right, M3 back-left, "
            "M4 front-left.",
        ),
    ],
)
def test_the_header_names_the_motor_order_of_the_runs_own_airframe(model, motors, tmp_path, capsys):
    run = untrained_run(tmp_path / model, {"model": model, "episode_seconds": 5.0})
    summary = main([str(run), "--format", "c", "--no-check"])
    header = (run / "policy.h").read_text()
    comment = " ".join(header[: header.index("*/")].replace("*", " ").split())
    assert f"action float[QUAD_POLICY_ACTION_SIZE] in [-1, 1], one per motor of the {motors}" in comment
    order = MOTOR_ORDER[load_policy(run).layout]
    assert summary["motors"] == list(order) and motors.endswith(f"{', '.join(order)}.")
    assert f"actions drive motors {', '.join(order)}" in capsys.readouterr().out
    compile_object(run / "policy.h", run, "int main(void) { return 0; }")


def damaged_copies(run, tmp_path):
    """Run folders with one file damaged each (name -> folder)."""
    out = {}
    for name, damage in {
        "model_not_zip": lambda r: (r / "model.zip").write_bytes(b"not a zip"),
        "model_bad_zip": lambda r: zipfile.ZipFile(r / "model.zip", "w").writestr("data", "{"),
        "stats_garbage": lambda r: (r / "vecnormalize.pkl").write_bytes(b"\x80\x04garbage"),
        "config_garbage": lambda r: (r / "config.yaml").write_text("env: [unclosed"),
        "no_model": lambda r: (r / "model.zip").unlink(),
    }.items():
        copy = tmp_path / name
        shutil.copytree(run, copy)
        damage(copy)
        out[name] = copy
    return out


@pytest.mark.parametrize(
    ("case", "match"),
    [
        ("missing", r"run folder .*missing does not exist: train one with python -m agents\.train"),
        ("no_model", r"is not a run folder of agents\.train: it has no model\.zip"),
        ("model_not_zip", r"model\.zip is not a zip archive \(truncated or corrupt\): retrain the run"),
        ("model_bad_zip", r"cannot load the policy of .*: model\.zip, vecnormalize\.pkl or config\.yaml is damaged"),
        ("stats_garbage", r"cannot load the policy of .*: model\.zip, vecnormalize\.pkl or config\.yaml is damaged"),
        ("config_garbage", r"is damaged \(.*config.yaml is not valid YAML: while parsing a flow sequence"),
        ("output_is_file", r"output .* exists and is not a folder"),
        ("output_under_file", r"output .* cannot be made: .* is not a folder"),
    ],
)
def test_bad_runs_and_outputs_give_one_line_before_any_work(case, match, runs, tmp_path, capsys, monkeypatch):
    run = runs["mlp_relu_norm"]
    copies = damaged_copies(run, tmp_path)
    source = copies.get(case, tmp_path / "missing" if case == "missing" else run)
    output = tmp_path / "out"
    if case == "output_is_file":
        output.write_text("")
    elif case == "output_under_file":
        (tmp_path / "file").write_text("")
        output = tmp_path / "file" / "out"
    if case.startswith("output"):  # the output is checked before the policy is loaded
        monkeypatch.setattr("agents.export.load_policy", lambda *a: pytest.fail("loaded before checking the output"))
    with pytest.raises(SystemExit) as exit_info:
        main([str(source), "--format", "c", "--output", str(output)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("python -m agents.export: error: ")
    assert re.search(match, err), err
    assert case == "output_is_file" or not output.exists()  # nothing written


def test_a_bad_format_gives_one_line_naming_the_formats(runs, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main([str(runs["hover_tanh"]), "--format", "tflite", "--output", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err == "python -m agents.export: error: --format must be one of c, onnx, got 'tflite'\n"
    assert not (tmp_path / "out").exists()


def test_onnx_without_the_export_extra_names_the_extra(runs, tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "onnxruntime", None)  # import onnxruntime raises ImportError
    with pytest.raises(SystemExit):
        main([str(runs["hover_tanh"]), "--format", "onnx", "--output", str(tmp_path / "out")])
    assert "--format onnx needs onnxruntime: pip install 'quadcopter_env[export]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------------------------------
# What the caller keeps: the action history's fill, the position error integral; the observation's blocks


def header_comment(header) -> str:
    text = header.read_text()
    return text[: text.index("*/")]


@pytest.mark.parametrize(
    "env_kwargs",
    [
        {"action_history": 2, "episode_seconds": 5.0},
        {
            "model": "cf2x",
            "action": "ctbr",
            "action_history": 2,
            "position_error_integral": 0.5,
            "position_error_integral_radius_m": 0.25,
            "episode_seconds": 5.0,
        },
    ],
    ids=["motor_speeds", "ctbr"],
)
def test_the_exports_define_the_action_the_env_fills_the_history_with_at_reset(env_kwargs, tmp_path, capsys):
    run = untrained_run(tmp_path / "run", env_kwargs)
    summary = main([str(run), "--format", "c", "--no-check"])
    env = gym.make("Quadcopter-v0", **env_kwargs)
    obs, _ = env.reset(seed=5)
    env.close()
    layout = EnvSettings.from_kwargs(**env_kwargs).observation_layout
    history = obs[layout["action_history"]].reshape(env_kwargs["action_history"], 4)
    controller = CPolicyController(run / "policy.h")
    for action in history:  # every slot holds the hover action at reset
        np.testing.assert_array_equal(controller.hover_action, action)
    assert summary["hover_action"] == history[0].tolist() and summary["action_history"] == 2
    text = (run / "policy.h").read_text()
    comment = " ".join(header_comment(run / "policy.h").replace("*", " ").split())
    span = layout["action_history"]
    assert f"fill all of obs[{span.start}..{span.stop - 1}] with quad_policy_hover_action" in comment
    assert "#define QUAD_POLICY_ACTION_HISTORY 2" in text
    bound, radius = env_kwargs.get("position_error_integral"), env_kwargs.get("position_error_integral_radius_m")
    for name, value, doc in (("BOUND_M_S", bound, "clip(I + e dt"), ("RADIUS_M", radius, "|e| > QUAD_POLICY_INTEGRAL")):
        define = f"#define QUAD_POLICY_INTEGRAL_{name}"
        if value is None:
            assert define not in text and doc not in comment
        else:
            assert f"{define} {np.float32(value)}f" in text and doc in comment
    if importlib.util.find_spec("onnxruntime") is not None:  # the export extra: its metadata says the same
        main([str(run), "--format", "onnx", "--no-check", "--output", str(tmp_path / "onnx")])
        metadata = OnnxPolicyController(tmp_path / "onnx" / "policy.onnx").metadata
        np.testing.assert_array_equal(np.float32(metadata["hover_action"]), history[0])
        assert metadata["action_history"] == 2 and metadata["position_error_integral_m_s"] == bound
        assert metadata["position_error_integral_radius_m"] == radius
        assert [(b["name"], b["start"], b["size"]) for b in metadata["observation"]] == [
            (name, layout.offset(name), width) for name, width in layout.blocks if width
        ]


#: The unit and frame the header must give each block of a tracking run's observation.
TRACK_BLOCKS = {
    "euler_rad": ("rad", "-"),
    "euler_rates_rad_s": ("rad/s", "-"),
    "position_error_m": ("m", "N"),
    "velocity_m_s": ("m/s", "N"),
    "velocity_error_m_s": ("m/s", "N"),
    "reference_acceleration_m_s2": ("m/s^2", "N"),
    "position_error_integral_m_s": ("m s", "N"),
    "action_history": ("-", "-"),
}


def test_a_tracking_policys_header_names_its_task_and_every_block_of_its_observation(tmp_path, capsys):
    env_kwargs = {"model": "cf2x", "task": "track", "reference": "circle", "position_error_integral": 0.5,
                  "action_history": 1, "episode_seconds": 5.0}  # fmt: skip
    run = untrained_run(tmp_path / "track_run", env_kwargs)
    summary = main([str(run), "--format", "c", "--no-check"])
    comment = header_comment(run / "policy.h")
    assert comment.startswith("/* policy.h: the policy of track_run for task 'track' (reference='circle')\n")
    assert "hover policy" not in comment and summary["task"] == "track"
    layout = EnvSettings.from_kwargs(**env_kwargs).observation_layout
    blocks = [(name, width) for name, width in layout.blocks if width]
    assert {"velocity_error_m_s", "reference_acceleration_m_s2"} <= {name for name, _ in blocks}
    lines = [line.strip(" *") for line in comment.splitlines()]
    rows = [line for line in lines if re.match(r"obs\[\d+\.\.\d+\] ", line)]
    assert len(rows) == len(blocks) == len(TRACK_BLOCKS)
    for row, (name, width) in zip(rows, blocks, strict=True):
        span = layout[name]
        unit, frame = TRACK_BLOCKS[name]
        assert row.startswith(f"obs[{span.start}..{span.stop - 1}]") and f" {name} ({width}): " in row, row
        assert row.endswith(f"; {unit}; frame {frame}"), row
    assert f"Observation: {layout.size} floats, these blocks in order" in comment
    compile_object(run / "policy.h", run, "int main(void) { return 0; }")


def test_a_block_of_another_task_is_described_from_its_name():
    import hover_yaw_task

    from agents.export.policy import observation_blocks

    layout = observation_layout("euler", task=hover_yaw_task.OBSERVATION)
    block = observation_blocks(layout)[-1]
    assert (block.name, block.start, block.size) == ("yaw_error_rad", layout.offset("yaw_error_rad"), 1)
    assert (block.unit, block.frame) == ("rad", "-")
    named = observation_blocks(Layout("x", (("wind_N_m_s", 3), ("spin_C_rad_s", 3), ("empty", 0))))
    assert [(b.unit, b.frame) for b in named] == [("m/s", "N"), ("rad/s", "C")]


def test_a_lookahead_policys_exports_take_the_lookahead_points_and_act_as_predict(tmp_path, capsys):
    env_kwargs = {"model": "cf2x", "task": "track", "reference": "waypoints", "reference_lookahead": 2,
                  "reference_lookahead_spacing_s": 0.2, "episode_seconds": 5.0}  # fmt: skip
    run = untrained_run(tmp_path / "lookahead_run", env_kwargs)
    main([str(run), "--format", "c"])  # checks the header against predict on the run's own flights
    layout = EnvSettings.from_kwargs(**env_kwargs).observation_layout
    lines = [line.strip(" *") for line in header_comment(run / "policy.h").splitlines()]
    for k in (1, 2):
        span = layout[f"lookahead_{k}_m"]
        (row,) = [line for line in lines if line.startswith(f"obs[{span.start}..{span.stop - 1}] ")]
        assert f"lookahead_{k}_m (3): look-ahead point {k}: the reference position {0.2 * k:g} s ahead" in row, row
        assert row.endswith("; m; frame N"), row
    if importlib.util.find_spec("onnx") is not None and importlib.util.find_spec("onnxruntime") is not None:
        main([str(run), "--format", "onnx"])  # checks the graph against predict as well
