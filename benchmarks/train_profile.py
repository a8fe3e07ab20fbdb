"""Where a recipe's training clock goes: ``agents.train`` timed part by part, in one run, beside the env alone.

``agents.train.train`` runs the recipe as it is (its PPO settings, callbacks, periodic evaluation and
checkpoints into a temporary folder) while the methods of the real SB3 and torch objects it builds are timed
by wrappers (class attributes patched for the run and restored after it): SB3's set-up of ``learn`` (the
first env reset), the native vector env's ``step_arrays`` (the compiled kernel), the SB3 adapter's
``step_async``/``step_wait``, ``VecMonitor`` and ``VecNormalize``, the policy's ``forward`` and
``predict_values`` in the rollouts, the ``RolloutBuffer`` (``add``, GAE in ``compute_returns_and_advantage``,
the minibatches of ``get``), the callbacks, the evaluation and checkpoints, SB3's logging, and in ``PPO.train``
the policy's ``evaluate_actions``, ``loss.backward()``, ``zero_grad`` with ``clip_grad_norm_`` and the
optimiser's step (torch's optimizer step hooks). Each part is its own time less the timed parts inside it, so
the parts and the remainder ("other": ``PPO.learn``'s own loop) add up to the whole, ``PPO.learn``'s wall
clock. The rest of the SB3 rollout loop (``collect_rollouts`` less its timed parts: tensors, action clipping,
the loop over sub-envs for timeouts) and of ``PPO.train`` (ratio, clipped losses, ``.item()``, KL) are rows of
their own. Inside an evaluation or a checkpoint nothing else is timed (its policy and env calls count to it).
The timers' own cost is estimated (a timed empty call against an untimed one, times the calls) and the
process's CPU time over ``PPO.learn`` printed beside its wall clock: on a shared machine it tells how much of a
core the run had.

After training, the env alone is stepped with the recipe's env keywords and ``n_envs`` and uniform random
actions of the same shape ``(n_envs, 4)`` (episodes end more often than under a trained policy), through the
native ``step_arrays`` and through the SB3 adapter's ``step``: its env-steps/s beside the whole loop's.

The sample passes per env step are counted from the rows of the observation batches that went through the
policy (each pass goes through the actor and the critic). The FLOP per env step count the multiply-adds of the
networks' linear layers (bias adds, activations, the loss and the optimiser are left out), 2 FLOP each: one
forward pass per env step in the rollouts, and per sample and epoch one forward and one backward pass, the
backward pass two multiply-adds per weight (the gradients of the layer's input and of its weights) except in
the first layer, whose input (the observation) needs no gradient.

    python benchmarks/train_profile.py            # configs/ppo_hover_cf2x.yaml, 262,144 env steps: about a minute
    python benchmarks/train_profile.py --config configs/ppo_hover.yaml --timesteps 65536
    python benchmarks/train_profile.py --set n_epochs=5 --json profile.json
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import itertools
import json
import sys
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any
from unittest import mock

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import load_average, machine
from throughput import machine_info, median, random_actions, timed

from agents.config import CONFIG_DIR, apply_overrides, load_config

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_RECIPE = CONFIG_DIR / "ppo_hover_cf2x.yaml"
DEFAULT_TIMESTEPS = 262_144
#: The parts of the clock: (key, group, what is timed). "other" (PPO.learn's own loop) is the remainder.
PARTS: tuple[tuple[str, str, str], ...] = (
    ("setup", "set-up", "`PPO._setup_learn` (the first env reset, logger, callback)"),
    ("kernel", "env step", "native vector env `step_arrays` (the compiled kernel call)"),
    ("adapter", "env step", "SB3 adapter `step_async`/`step_wait` around it (dones, infos)"),
    ("monitor", "env step", "`VecMonitor` (episode returns and lengths)"),
    ("rollout_forward", "policy forward in rollouts", "`policy.forward` (actions, values, log-probs)"),
    ("rollout_values", "policy forward in rollouts", "`predict_values` (last and timed-out observations)"),
    ("normalize", "rollout buffer and normalisation", "`VecNormalize` (reward scaling, running statistics)"),
    ("buffer_add", "rollout buffer and normalisation", "`RolloutBuffer.add` and `reset`"),
    ("gae", "rollout buffer and normalisation", "GAE: `compute_returns_and_advantage`"),
    ("minibatches", "rollout buffer and normalisation", "minibatches: `RolloutBuffer.get`"),
    ("rollout_loop", "SB3 rollout loop", "rest of `collect_rollouts` (tensors, clipping, timeout loop)"),
    ("info_buffer", "SB3 rollout loop", "`_update_info_buffer` (episode infos)"),
    ("evaluation", "callbacks and periodic evaluation", "periodic evaluation (`evaluate_controller`)"),
    ("checkpoint", "callbacks and periodic evaluation", "checkpoints (`TrainingMonitor.checkpoint`)"),
    ("callbacks", "callbacks and periodic evaluation", "callbacks otherwise (`TrainingMonitor`, `update_locals`)"),
    ("logging", "callbacks and periodic evaluation", "SB3 logging (`dump_logs`, progress.csv)"),
    ("update_forward", "update", "forward: `policy.evaluate_actions`"),
    ("update_loss", "update", "loss: rest of `PPO.train` (ratio, clipped losses, `.item()`, KL)"),
    ("backward", "update", "backward: `loss.backward()`"),
    ("grad_clip", "update", "optimiser: `zero_grad` and `clip_grad_norm_`"),
    ("optimizer_step", "update", "optimiser: `step` (Adam)"),
)
ROOT_KEY = "learn"
#: Parts whose calls carry an observation batch (``args[1]``): the rows are the samples passed.
SAMPLE_PARTS = ("rollout_forward", "rollout_values", "update_forward")
_END = object()


class Profile:
    """Exclusive times of nested timed calls: each call's time less that of the timed calls inside it.

    Only calls inside the root (``PPO.learn``) are timed; inside an opaque part (an evaluation, a checkpoint)
    nothing else is, so what it runs counts to it.
    """

    def __init__(self) -> None:
        keys = [key for key, _, _ in PARTS] + [ROOT_KEY]
        self.seconds = dict.fromkeys(keys, 0.0)
        self.calls = dict.fromkeys(keys, 0)
        self.samples = dict.fromkeys(SAMPLE_PARTS, 0)
        self._stack: list[list[Any]] = []  # [key, start, seconds of the timed calls inside, opaque, outermost]
        self._opaque = 0

    def begin(self, key: str, opaque: bool = False) -> None:
        outermost = all(frame[0] != key for frame in self._stack)  # a call, not an override's super() call
        self._stack.append([key, time.perf_counter(), 0.0, opaque, outermost])
        self._opaque += opaque

    def end(self) -> None:
        key, start, inside, opaque, outermost = self._stack.pop()
        elapsed = time.perf_counter() - start
        self._opaque -= opaque
        self.seconds[key] += elapsed - inside
        self.calls[key] += outermost
        if self._stack:
            self._stack[-1][2] += elapsed

    def timing(self) -> bool:
        return bool(self._stack) and not self._opaque

    def wrap(self, key: str, fn: Callable[..., Any], opaque: bool = False, root: bool = False) -> Callable[..., Any]:
        """``fn`` timed as part ``key``."""
        profile, counts = self, key in SAMPLE_PARTS

        @functools.wraps(fn)
        def timed_call(*args: Any, **kwargs: Any) -> Any:
            if not (root or profile.timing()):
                return fn(*args, **kwargs)
            if counts and all(frame[0] != key for frame in profile._stack):  # the outermost of nested overrides
                profile.samples[key] += int(args[1].shape[0])
            profile.begin(key, opaque)
            try:
                return fn(*args, **kwargs)
            finally:
                profile.end()

        return timed_call

    def wrap_generator(self, key: str, fn: Callable[..., Iterator[Any]]) -> Callable[..., Iterator[Any]]:
        """A generator function whose every ``next`` is timed as part ``key``."""
        profile = self

        @functools.wraps(fn)
        def timed_generator(*args: Any, **kwargs: Any) -> Iterator[Any]:
            inner = fn(*args, **kwargs)
            while True:
                if profile.timing():
                    profile.begin(key)
                    try:
                        item = next(inner, _END)
                    finally:
                        profile.end()
                else:
                    item = next(inner, _END)
                if item is _END:
                    return
                yield item

        return timed_generator

    def optimizer_hooks(self) -> tuple[Callable[..., None], Callable[..., None]]:
        """Pre- and post-step hooks that time an optimiser's ``step`` as part ``optimizer_step``."""

        def pre(optimizer: Any, args: Any, kwargs: Any) -> None:
            if self.timing():
                self.begin("optimizer_step")

        def post(optimizer: Any, args: Any, kwargs: Any) -> None:
            if self._stack and self._stack[-1][0] == "optimizer_step" and not self._opaque:
                self.end()

        return pre, post


@contextlib.contextmanager
def instrumented(profile: Profile, captured: dict[str, Any]) -> Iterator[None]:
    """Within the block, the training path's SB3 and torch methods are timed into ``profile``; ``captured``
    receives the model PPO.learn ran on and torch's thread count then."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.buffers import RolloutBuffer
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
    from torch.optim.optimizer import register_optimizer_step_post_hook, register_optimizer_step_pre_hook

    import agents.train.callbacks
    import agents.train.run
    from agents.hover_policy import hover_policy_class
    from quadcopter_env.envs.sb3 import QuadcopterSB3VecEnv
    from quadcopter_env.envs.vector_env import QuadcopterVectorEnv

    learn = profile.wrap(ROOT_KEY, PPO.learn, root=True)

    @functools.wraps(PPO.learn)
    def learn_and_capture(model: Any, *args: Any, **kwargs: Any) -> Any:
        captured["model"], captured["torch_threads"] = model, torch.get_num_threads()
        captured["timesteps_before"] = model.num_timesteps
        cpu = time.process_time()
        try:
            return learn(model, *args, **kwargs)
        finally:
            captured["cpu_seconds"] = time.process_time() - cpu

    targets: list[tuple[Any, str, str, dict[str, Any]]] = [
        (QuadcopterVectorEnv, "step_arrays", "kernel", {}),
        (QuadcopterSB3VecEnv, "step_async", "adapter", {}),
        (QuadcopterSB3VecEnv, "step_wait", "adapter", {}),
        (VecMonitor, "step_wait", "monitor", {}),
        (VecNormalize, "step_wait", "normalize", {}),
        (RolloutBuffer, "add", "buffer_add", {}),
        (RolloutBuffer, "reset", "buffer_add", {}),
        (RolloutBuffer, "compute_returns_and_advantage", "gae", {}),
        (PPO, "_setup_learn", "setup", {}),
        (PPO, "collect_rollouts", "rollout_loop", {}),
        (PPO, "_update_info_buffer", "info_buffer", {}),
        (PPO, "dump_logs", "logging", {}),
        (PPO, "train", "update_loss", {}),
        (agents.train.callbacks, "evaluate_controller", "evaluation", {"opaque": True}),
        (agents.train.callbacks.TrainingMonitor, "checkpoint", "checkpoint", {"opaque": True}),
        (torch.Tensor, "backward", "backward", {}),
        (torch.nn.utils, "clip_grad_norm_", "grad_clip", {}),
        (torch.optim.Optimizer, "zero_grad", "grad_clip", {}),
    ]
    for name in ("on_training_start", "on_rollout_start", "on_step", "update_locals", "on_rollout_end"):
        targets.append((BaseCallback, name, "callbacks", {}))
    for cls in (ActorCriticPolicy, hover_policy_class()):  # HoverPolicy overrides some of them
        for name, key in (("forward", "rollout_forward"), ("predict_values", "rollout_values"),
                          ("evaluate_actions", "update_forward")):  # fmt: skip
            if name in vars(cls):
                targets.append((cls, name, key, {}))
    with contextlib.ExitStack() as stack:
        for owner, name, key, options in targets:
            stack.enter_context(mock.patch.object(owner, name, profile.wrap(key, getattr(owner, name), **options)))
        minibatches = profile.wrap_generator("minibatches", RolloutBuffer.get)
        stack.enter_context(mock.patch.object(RolloutBuffer, "get", minibatches))
        stack.enter_context(mock.patch.object(PPO, "learn", learn_and_capture))
        pre, post = profile.optimizer_hooks()
        for handle in (
            register_optimizer_step_pre_hook(pre),
            register_optimizer_step_post_hook(post),
        ):
            stack.callback(handle.remove)
        yield


def timer_overhead_s(calls: int = 200_000) -> float:
    """Seconds a timed call costs beyond the call itself (the wrapper's bookkeeping), measured here."""
    profile = Profile()
    plain = lambda a, b: None  # noqa: E731
    wrapped = profile.wrap("callbacks", plain)
    profile.begin(ROOT_KEY)
    best = []
    for fn in (plain, wrapped, plain, wrapped):
        start = time.perf_counter()
        for _ in range(calls):
            fn(None, None)
        best.append((time.perf_counter() - start) / calls)
    profile.end()
    return max(0.0, min(best[1], best[3]) - min(best[0], best[2]))


# ----------------------------------------------------------------------------------------------------
# Sample passes and FLOP


def linear_macs(sizes: Sequence[int]) -> int:
    """Multiply-adds of one sample through the linear layers ``sizes[0] -> sizes[1] -> ...``."""
    return sum(a * b for a, b in itertools.pairwise(sizes))


def flop_per_env_step(actor: Sequence[int], critic: Sequence[int], n_epochs: int) -> dict[str, int]:
    """FLOP per env step of PPO with these networks' layer sizes (input, hidden..., output), as the module
    docstring counts them: 2 FLOP per multiply-add; one forward pass of actor and critic per env step in the
    rollouts; per epoch one forward and one backward pass, backward 2 multiply-adds per weight, less the
    first layers' gradient of the input."""
    forward = linear_macs(actor) + linear_macs(critic)
    backward = 2 * forward - actor[0] * actor[1] - critic[0] * critic[1]
    return {
        "forward_macs_per_sample": forward,
        "backward_macs_per_sample": backward,
        "rollout_flop": 2 * forward,
        "update_flop": 2 * n_epochs * (forward + backward),
        "total_flop": 2 * (forward + n_epochs * (forward + backward)),
    }


def layer_sizes(policy: Any) -> tuple[list[int], list[int]]:
    """The actor's and the critic's linear layer sizes (input, hidden..., output) of an SB3 actor-critic."""
    import torch

    def sizes(body: Any, head: Any) -> list[int]:
        layers = [m for m in body.modules() if isinstance(m, torch.nn.Linear)] + [head]
        for a, b in itertools.pairwise(layers):
            if a.out_features != b.in_features:
                raise ValueError(f"not a chain of linear layers: {a} then {b}")
        return [layers[0].in_features] + [m.out_features for m in layers]

    extractor = policy.mlp_extractor
    return sizes(extractor.policy_net, policy.action_net), sizes(extractor.value_net, policy.value_net)


# ----------------------------------------------------------------------------------------------------
# The env alone


def env_alone_rates(config: dict[str, Any], seconds: float = 1.0, repeats: int = 3) -> dict[str, float]:
    """env-steps/s of the recipe's env with its ``n_envs``, random actions ``(n_envs, 4)``: the native
    ``step_arrays`` and the SB3 adapter's ``step``, medians of ``repeats``."""
    from quadcopter_env.envs.sb3 import make_sb3_vec_env

    n = config["n_envs"]
    env = make_sb3_vec_env(n, seed=int(config.get("seed", 0)), **config["env"])
    env.reset()
    actions = random_actions(n)
    for batch in actions:  # past the first episodes' ends, as in throughput.make_vec
        env.step(batch)
    steps = {"native_step_arrays": env.vector_env.step_arrays, "sb3_adapter_step": env.step}
    figures: dict[str, list[float]] = {key: [] for key in steps}
    for _ in range(repeats):
        for key, step in steps.items():

            def run(calls: int, step: Callable[[Any], Any] = step) -> None:
                for i in range(calls):
                    step(actions[i % len(actions)])

            figures[key].append(timed(run, n, seconds))
    env.close()
    return {key: median(values) for key, values in figures.items()}


# ----------------------------------------------------------------------------------------------------
# The profile


def profile_training(config: dict[str, Any], env_seconds: float = 1.0, log: Any = sys.stderr) -> dict[str, Any]:
    """Train ``config`` once through ``agents.train.train`` with its parts timed; the figures (see the module
    docstring). ``train``'s own output goes to ``log``."""
    from agents.train import train

    profile, captured = Profile(), {}
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(log), instrumented(profile, captured):
        summary = train(config, output_dir=tmp, run_name="profile", config_name="train_profile")
    model = captured["model"]
    steps = model.num_timesteps - captured["timesteps_before"]
    whole = profile.seconds[ROOT_KEY] + sum(profile.seconds[key] for key, _, _ in PARTS)
    vector_steps = steps / config["n_envs"]
    parts = []
    for key, group, what in (*PARTS, ("other", "other", "remainder: `PPO.learn`'s own loop, progress")):
        seconds = profile.seconds[ROOT_KEY if key == "other" else key]
        calls = profile.calls[ROOT_KEY if key == "other" else key]
        parts.append({
            "key": key, "group": group, "what": what, "seconds": seconds, "share": seconds / whole,
            "ms_per_vector_step": 1e3 * seconds / vector_steps, "calls": calls,
        })  # fmt: skip
    groups = [p["group"] for p in parts]
    actor, critic = layer_sizes(model.policy)
    n_epochs = int(model.n_epochs)
    flop = flop_per_env_step(actor, critic, n_epochs)
    update_seconds = sum(p["seconds"] for p in parts if p["group"] == "update")
    overhead = timer_overhead_s() * sum(profile.calls.values())
    alone = env_alone_rates(config, seconds=env_seconds)
    return {
        "config": config,
        "env_steps": steps,
        "n_envs": config["n_envs"],
        "torch_threads": captured["torch_threads"],
        "whole_seconds": whole,
        "whole_cpu_seconds": captured["cpu_seconds"],  # the process's CPU time in PPO.learn: how much CPU it got
        "parts": parts,
        "groups": {g: sum(p["seconds"] for p in parts if p["group"] == g) for g in dict.fromkeys(groups)},
        "timer_overhead_seconds_estimate": overhead,
        "env_steps_per_s": {
            "whole_loop": steps / whole,
            "training_clock": summary.steps_per_second,  # agents.train's: without evaluations and checkpoints
            "env_in_training_kernel_only": steps / profile.seconds["kernel"],
            "env_alone_native_step_arrays": alone["native_step_arrays"],
            "env_alone_sb3_adapter_step": alone["sb3_adapter_step"],
        },
        "sample_passes_per_env_step": {
            "expected": {"rollout_forward": 1, "update_forward_and_backward": n_epochs},
            "measured": {key: profile.samples[key] / steps for key in SAMPLE_PARTS},
        },
        "networks": {"actor": actor, "critic": critic, "n_epochs": n_epochs},
        "flop_per_env_step": flop,
        "update_gflop_per_s": flop["update_flop"] * steps / update_seconds / 1e9 if update_seconds > 0 else None,
    }


def format_report(report: dict[str, Any], header: str) -> str:
    """The figures as Markdown: the clock's parts, the env-steps/s, the passes and FLOP."""
    n = report["n_envs"]
    title = f"part ({report['env_steps']:,} env steps, {n} envs)"
    lines = [header, "", f"| {title} | s | share | ms per {n}-env step | calls |", "|---|---:|---:|---:|---:|"]
    group = None
    for part in report["parts"]:
        if part["group"] != group and part["key"] != "other":
            group = part["group"]
            seconds = report["groups"][group]
            lines.append(f"| **{group}** | **{seconds:.2f}** | **{seconds / report['whole_seconds']:.1%}** | "
                         f"**{1e3 * seconds * n / report['env_steps']:.3f}** | |")  # fmt: skip
        lines.append(f"| {part['what']} | {part['seconds']:.2f} | {part['share']:.1%} | "
                     f"{part['ms_per_vector_step']:.3f} | {part['calls']:,} |")  # fmt: skip
    whole = report["whole_seconds"]
    per_step = 1e3 * whole * n / report["env_steps"]
    lines.append(f"| **whole: `PPO.learn`** | **{whole:.2f}** | **100%** | **{per_step:.3f}** | |")
    lines.append("")
    rates = report["env_steps_per_s"]
    lines += [
        "| loop | env-steps/s |",
        "|---|---:|",
        f"| whole training loop (`PPO.learn`, evaluation and checkpoints included) | {rates['whole_loop']:,.0f} |",
        f"| training clock of agents.train (evaluation and checkpoints excluded) | {rates['training_clock']:,.0f} |",
        f"| env in training: its `step_arrays` time only | {rates['env_in_training_kernel_only']:,.0f} |",
        f"| env alone: native `step_arrays`, {n} envs, random actions ({n}, 4) "
        f"| {rates['env_alone_native_step_arrays']:,.0f} |",
        f"| env alone: SB3 adapter `step` | {rates['env_alone_sb3_adapter_step']:,.0f} |",
        "",
    ]  # fmt: skip
    passes = report["sample_passes_per_env_step"]["measured"]
    net, flop = report["networks"], report["flop_per_env_step"]
    lines += [
        f"sample passes per env step (each through actor and critic): {net['n_epochs']} epochs x 1 forward and "
        f"backward in the update + 1 forward in the rollout = {net['n_epochs'] + 1}; measured "
        f"{passes['update_forward']:.3f} + {passes['rollout_forward']:.3f} (+ {passes['rollout_values']:.4f} "
        "critic-only passes of last and timed-out observations)",
        f"FLOP per env step: {flop['total_flop']:,} = 2 x ({flop['forward_macs_per_sample']:,} forward multiply-adds "
        f"x (1 + {net['n_epochs']}) + {flop['backward_macs_per_sample']:,} backward x {net['n_epochs']}); actor "
        f"{'-'.join(map(str, net['actor']))}, critic {'-'.join(map(str, net['critic']))} (linear layers' weights "
        "only; backward: input and weight gradients, no input gradient in the first layer)",
        f"update: {flop['update_flop'] * report['env_steps'] / 1e12:.3f} TFLOP in "
        f"{report['groups']['update']:.2f} s = {report['update_gflop_per_s']:.2f} GFLOP/s",
        f"timer bookkeeping (estimated, inside the parts): {report['timer_overhead_seconds_estimate']:.2f} s; "
        f"process CPU time in `PPO.learn`: {report['whole_cpu_seconds']:.2f} s "
        f"({report['whole_cpu_seconds'] / report['whole_seconds']:.0%} of its wall clock)",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", type=Path, default=DEFAULT_RECIPE, help="training recipe (default ppo_hover_cf2x)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a config value")
    parser.add_argument("--timesteps", type=int, default=DEFAULT_TIMESTEPS, help="env steps (default 262144)")
    parser.add_argument("--env-seconds", type=float, default=1.0, help="seconds of each timing of the env alone")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args(argv)

    config = apply_overrides(load_config(args.config), [*args.set, f"n_timesteps={args.timesteps}"])
    load_before = load_average()
    report = profile_training(config, env_seconds=args.env_seconds)
    path = args.config.resolve()
    config_name = path.relative_to(ROOT) if path.is_relative_to(ROOT) else args.config
    report["command"] = " ".join(["python benchmarks/train_profile.py", "--config", str(config_name),
                                  "--timesteps", str(args.timesteps), *(f"--set {s}" for s in args.set)])  # fmt: skip
    report["machine"] = {**machine(load_before), "cpu": machine_info()["cpu"], "torch_threads": report["torch_threads"]}
    m = report["machine"]
    header = (f"{report['command']}: {m['cpu']}, {m['cpus']} cpus, torch threads {m['torch_threads']}, load average "
              f"{m['load_average_1min_before']} before, {m['load_average_1min_after']} after; wall time")  # fmt: skip
    print(format_report(report, header))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2, default=str) + "\n")
        print(f"\nwrote {args.json}")
    return report


if __name__ == "__main__":
    main()
