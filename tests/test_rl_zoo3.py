"""rl-zoo3 trains Quadcopter-v0 from configs/rl_zoo3/ppo.yml, and ``rl_zoo3.enjoy`` flies the result.

The README's command, for one rollout (4096 env steps), then the saved model and its normalisation statistics
loaded back by rl-zoo3's own player.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

# Looked up, not imported: importing rl_zoo3 replaces gymnasium's TimeLimit for the whole process (its
# gym_patches), which would change every later test's envs. It runs in subprocesses only.
if importlib.util.find_spec("rl_zoo3") is None:
    pytest.skip("rl_zoo3 is not installed (dev extra)", allow_module_level=True)

ROOT = Path(__file__).resolve().parents[1]


def zoo(*args: str, cwd: Path) -> str:
    done = subprocess.run(
        [sys.executable, "-m", *args], cwd=cwd, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, f"{' '.join(args)} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


def test_rl_zoo3_trains_with_the_shipped_hyperparameters_and_enjoy_replays_the_result(tmp_path):
    env = ["--env", "Quadcopter-v0", "--gym-packages", "quadcopter_env", "-f", str(tmp_path / "logs")]
    conf = str(ROOT / "configs" / "rl_zoo3" / "ppo.yml")
    out = zoo("rl_zoo3.train", "--algo", "ppo", *env, "-conf", conf, "-n", "4096", "--seed", "0", cwd=tmp_path)
    assert "Using 16 environments" in out
    run = tmp_path / "logs" / "ppo" / "Quadcopter-v0_1"
    assert (run / "Quadcopter-v0.zip").is_file() and (run / "Quadcopter-v0" / "vecnormalize.pkl").is_file()

    out = zoo("rl_zoo3.enjoy", "--algo", "ppo", *env, "--exp-id", "1", "-n", "300", "--no-render", cwd=tmp_path)
    assert "Episode Reward" in out and "Mean reward" in out
