"""The default physics stays bit for bit what it was: digests of long seeded runs of both envs.

Each digest hashes the exact bytes of states, observations, termination flags and motor speeds (not
rewards, whose weights may be retuned) over thousands of steps with seeded random actions, through many
autoresets. The vector env runs with its autoreset mode given explicitly, so a change of the default mode
does not change these runs. A failure means the default trajectories changed: if on purpose, say so in
the env's Version History and record the new digests (``python tests/test_regression.py`` prints them).
"""

from __future__ import annotations

import hashlib

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv

SINGLE_STEPS, VECTOR_STEPS, NUM_ENVS = 3000, 400, 8
# Short episodes and actions far around hover: crashes and time-outs, hence many autoresets.
EPISODE_SECONDS = 0.5

#: Digests recorded from the code before any realism option existed.
DIGESTS = {
    "single": "1481c64402ec2680460639c53833d0487f3ca8e6e31f15f2ce9163d3ebf99a1d",
    "vector_same_step": "72689407d2f847433185dd59907dd02e5f5babea467d8fdc5e41e0d281466677",
    "vector_next_step": "6cf28ac5bec48929dc87bd72fe4a9e7f856e52795a8c0afefff200680753e95f",
}


def _update(h: hashlib._Hash, *arrays: np.ndarray) -> None:
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())


def _actions(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    # Around the crazyflie's hover action 1/3, wide enough to crash within tens of steps now and then.
    return (1.0 / 3.0 + 0.5 * rng.uniform(-1.0, 1.0, shape)).astype(np.float32)


def single_digest() -> str:
    h = hashlib.sha256()
    env = gym.make("Quadcopter-v0", episode_seconds=EPISODE_SECONDS)
    rng = np.random.default_rng(2024)
    obs, info = env.reset(seed=11)
    _update(h, obs, info["state"], info["motor_speeds_rad_s"])
    for _ in range(SINGLE_STEPS):
        obs, _, terminated, truncated, info = env.step(_actions(rng, (4,)))
        _update(h, obs, info["state"], info["motor_speeds_rad_s"], np.array([terminated, truncated]))
        h.update(info["termination"].encode())
        if terminated or truncated:
            obs, info = env.reset()
            _update(h, obs, info["state"], info["motor_speeds_rad_s"])
    env.close()
    return h.hexdigest()


def vector_digest(mode: AutoresetMode) -> str:
    h = hashlib.sha256()
    envs = QuadcopterVectorEnv(NUM_ENVS, autoreset_mode=mode, episode_seconds=EPISODE_SECONDS)
    rng = np.random.default_rng(2025)
    obs, infos = envs.reset(seed=21)
    _update(h, obs, infos["state"], infos["motor_speeds_rad_s"])
    for _ in range(VECTOR_STEPS):
        obs, _, terminated, truncated, infos = envs.step(_actions(rng, (NUM_ENVS, 4)))
        _update(h, obs, infos["state"], infos["motor_speeds_rad_s"], terminated, truncated)
        h.update("|".join(infos["termination"].tolist()).encode())
        if "final_obs" in infos:
            rows = np.flatnonzero(infos["_final_obs"])
            _update(h, rows, np.stack(infos["final_obs"][rows]), infos["final_info"]["state"][rows])
            _update(h, infos["final_info"]["motor_speeds_rad_s"][rows])
    envs.close()
    return h.hexdigest()


def digests() -> dict[str, str]:
    return {
        "single": single_digest(),
        "vector_same_step": vector_digest(AutoresetMode.SAME_STEP),
        "vector_next_step": vector_digest(AutoresetMode.NEXT_STEP),
    }


@pytest.mark.parametrize("name", list(DIGESTS))
def test_default_trajectories_are_unchanged(name: str) -> None:
    runs = {
        "single": single_digest,
        "vector_same_step": lambda: vector_digest(AutoresetMode.SAME_STEP),
        "vector_next_step": lambda: vector_digest(AutoresetMode.NEXT_STEP),
    }
    assert runs[name]() == DIGESTS[name]


def test_the_runs_cross_many_autoresets() -> None:
    # The digests only guard autoresets if the runs contain many of both kinds of episode end.
    env = gym.make("Quadcopter-v0", episode_seconds=EPISODE_SECONDS)
    rng = np.random.default_rng(2024)
    env.reset(seed=11)
    ends = {"terminated": 0, "truncated": 0}
    for _ in range(SINGLE_STEPS):
        _, _, terminated, truncated, _ = env.step(_actions(rng, (4,)))
        if terminated or truncated:
            ends["terminated" if terminated else "truncated"] += 1
            env.reset()
    assert ends["terminated"] >= 10 and ends["truncated"] >= 3, ends


if __name__ == "__main__":
    for key, value in digests().items():
        print(f'    "{key}": "{value}",')
