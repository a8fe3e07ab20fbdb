"""Run folders made in a second, without training: an untrained SB3 PPO saved in the layout of agents.policies;
where the notebooks' runs are."""

from __future__ import annotations

from pathlib import Path
from typing import Any

#: Where the notebooks (run in ``notebooks/``) write their runs: a test that flies a notebook's recipe trains it
#: there with :func:`agents.train.train_once`, so the two share one training.
NOTEBOOK_RUNS = Path(__file__).resolve().parents[1] / "notebooks" / "runs"


def untrained_run(folder: Path, env_kwargs: dict[str, Any], seed: int = 0) -> Path:
    """``folder`` as a run folder (``model.zip``, ``config.yaml``) of an untrained MlpPolicy for ``env_kwargs``."""
    import gymnasium as gym
    import torch
    import yaml
    from stable_baselines3 import PPO

    import quadcopter_env  # noqa: F401  (registers Quadcopter-v0)

    torch.set_num_threads(1)
    folder.mkdir(parents=True)
    env = gym.make("Quadcopter-v0", **env_kwargs)
    PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=seed, device="cpu").save(folder / "model.zip")
    env.close()
    (folder / "config.yaml").write_text(yaml.safe_dump({"env": env_kwargs}))
    return folder
