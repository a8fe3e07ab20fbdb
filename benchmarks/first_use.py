"""Compile times from an empty kernel cache: what ``make setup`` compiles, then the first use of every shipped task
x action, each in a fresh Python process as a user meets it.

Every tree is measured with a kernel cache of its own (a new ``NUMBA_CACHE_DIR``; the tree's own cache is left
alone). In that cache, ``python -m quadcopter_env.first_use`` runs first (the compile step of ``make setup``);
then, for each composition, one process makes the single env and resets and steps it once, and another does the
same with ``gym.make_vec(..., num_envs=2)``. Each figure is that process's wall time, start-up and imports
included, with the number of compile notices it printed (the user is told once). ``--against REV`` measures a
checkout of an earlier commit the same way, in the same run (a temporary ``git worktree``), so the two columns
are comparable.

    python benchmarks/first_use.py                          # every shipped task x action, about 3 min here
    python benchmarks/first_use.py --against 5bf5b24 --compositions hover/motor_speeds track/ctbr land/pwm
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from machine import load_average, machine  # beside this script

import quadcopter_env  # noqa: F401 (registers the shipped tasks and actions)
from quadcopter_env import registration

ROOT = Path(__file__).resolve().parents[1]
NOTICE_START = "compiling Quadcopter-v0 kernels"
#: The shipped components, as registered; an action other than the default commands the Crazyflie's X airframe
#: (ctbr, pwm), so it flies ``model="cf2x"``.
TASKS, ACTIONS = tuple(registration.TASKS), tuple(registration.ACTUATORS)
USE = """
import sys, numpy as np, gymnasium as gym, quadcopter_env
task, action, kind = sys.argv[1:4]
kwargs = {"task": task, "action": action, **({} if action == "motor_speeds" else {"model": "cf2x"})}
if kind == "env":
    env = gym.make("Quadcopter-v0", **kwargs)
    env.reset(seed=0)
    env.step(np.zeros(4, dtype=np.float32))
else:
    env = gym.make_vec("Quadcopter-v0", num_envs=2, **kwargs)
    env.reset(seed=0)
    env.step(np.zeros((2, 4), dtype=np.float32))
env.close()
"""


def timed(tree: Path, cache: Path, argv: Sequence[str]) -> dict[str, Any]:
    """Run ``python argv`` in ``tree`` with the kernel cache ``cache``; its wall time (s) and compile notices."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(tree)}
    start = time.perf_counter()
    done = subprocess.run([sys.executable, *argv], cwd=tree, env=env, capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv[:3])} failed in {tree}:\n{done.stderr[-2000:]}")
    return {"seconds": round(seconds, 1), "notices": done.stderr.count(NOTICE_START)}


def measure(tree: Path, compositions: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """The set-up compile, then each composition's first single env and first vector env, in ``tree``."""
    with tempfile.TemporaryDirectory(prefix="kernels-") as cache:
        figures: dict[str, Any] = {"setup_compile": timed(tree, Path(cache), ["-m", "quadcopter_env.first_use"])}
        for task, action in compositions:
            for kind in ("env", "vector_env"):
                figures[f"{task}/{action} {kind}"] = timed(tree, Path(cache), ["-c", USE, task, action, kind])
        cached = ["-c", USE, "hover", "motor_speeds", "env"]
        figures["hover/motor_speeds env, cached"] = timed(tree, Path(cache), cached)
    return figures


def parse_args(argv: Sequence[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", metavar="REV", help="also measure this commit, in a temporary git worktree")
    parser.add_argument(
        "--compositions", nargs="+", metavar="TASK/ACTION", help="these only (default: every shipped task x action)"
    )
    parser.add_argument("--json", type=Path, default=None, help="also write every figure as JSON to this file")
    args = parser.parse_args(argv)
    pairs = args.compositions or [f"{t}/{a}" for t in TASKS for a in ACTIONS]
    args.pairs = [tuple(pair.split("/")) for pair in pairs]
    if any(len(p) != 2 or p[0] not in TASKS or p[1] not in ACTIONS for p in args.pairs):
        parser.error(f"--compositions takes TASK/ACTION with a task of {TASKS} and an action of {ACTIONS}")
    return args


def main(argv: Sequence[str] | None = None) -> None:
    args = parse_args(argv)
    load = load_average()
    columns = {"this tree": measure(ROOT, args.pairs)}
    if args.against:
        with tempfile.TemporaryDirectory(prefix="first-use-") as tmp:
            worktree = Path(tmp) / "tree"
            subprocess.run(["git", "worktree", "add", "--detach", str(worktree), args.against], cwd=ROOT, check=True,
                           capture_output=True)  # fmt: skip
            try:
                columns[args.against] = measure(worktree, args.pairs)
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=ROOT, check=False)
    info = machine(load)
    after = info["load_average_1min_after"]
    print(f"python benchmarks/first_use.py: {info['cpus']} cpus, load {load} before, {after} after")
    print()
    names = list(columns)
    print("| first use, empty kernel cache (s, compile notices) | " + " | ".join(names) + " |")
    print("|---|" + "---:|" * len(names))
    for figure in columns[names[0]]:
        cells = [f"{columns[n][figure]['seconds']} ({columns[n][figure]['notices']})" for n in names]
        print(f"| {figure} | " + " | ".join(cells) + " |")
    if args.json:
        args.json.write_text(json.dumps({"machine": info, "figures": columns}, indent=2) + "\n")


if __name__ == "__main__":
    main()
