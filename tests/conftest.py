"""Fixtures shared by test files: the cf2x recipe trained for a bounded budget (once per session)."""

from __future__ import annotations

import pytest

#: The bounded budget of the cf2x recipe in the tests (env steps).
CF2X_TEST_TIMESTEPS = 1_048_576


@pytest.fixture(scope="session")
def cf2x_recipe_run(tmp_path_factory):
    """``configs/ppo_hover_cf2x.yaml`` trained for :data:`CF2X_TEST_TIMESTEPS` steps, seed 0; its run folder."""
    torch = pytest.importorskip("torch")
    from agents.common import CONFIG_DIR, apply_overrides, load_config
    from agents.train import train

    torch.set_num_threads(1)
    config = apply_overrides(
        load_config(CONFIG_DIR / "ppo_hover_cf2x.yaml"),
        [f"n_timesteps={CF2X_TEST_TIMESTEPS}", f"eval_freq={CF2X_TEST_TIMESTEPS}"],
    )
    root = tmp_path_factory.mktemp("cf2x")
    summary = train(config, output_dir=root, run_name="ppo_hover_cf2x", config_name="ppo_hover_cf2x")
    return summary.run_dir


@pytest.fixture(scope="session")
def fast_recipe_summary(tmp_path_factory):
    """``configs/ppo_hover_cf2x_fast.yaml`` as its header runs it (seed 0, ``--stop-at-criterion``, its own
    budget); the training's summary (its ``run_dir`` is the run folder)."""
    torch = pytest.importorskip("torch")
    from agents.common import CONFIG_DIR, load_config
    from agents.train import train

    torch.set_num_threads(1)
    config = load_config(CONFIG_DIR / "ppo_hover_cf2x_fast.yaml")
    root = tmp_path_factory.mktemp("cf2x_fast")
    return train(config, output_dir=root, config_name="ppo_hover_cf2x_fast", stop_at_criterion=True)
