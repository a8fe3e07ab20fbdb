"""The cf21 hover recipe (configs/ppo_hover_cf21.yaml), without training it: what it changes from the fast cf2x
recipe, that its env flies the identified vehicle and its spread, and that the commands of its header run.

Its training and the figures of its header are the README's ("The recipes on the identified Crazyflie 2.1").
"""

from __future__ import annotations

import shlex

import numpy as np
import pytest

import agents.train as train_cli
from agents.common import CONFIG_DIR, load_config, parse_env_overrides
from agents.evaluate import SUITES, parse_suites, suite_env_kwargs, suite_label
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.sim.realism import RANDOMIZE_PROFILES

NAME = "ppo_hover_cf21"
PATH = CONFIG_DIR / f"{NAME}.yaml"


def _header_commands(module: str) -> list[list[str]]:
    """The arguments of each ``python -m <module>`` line of the recipe's header comment."""
    commands = []
    for line in PATH.read_text().splitlines():
        if not line.startswith("#"):
            break
        words = shlex.split(line.lstrip("# ").split("(")[0])
        if words[:3] == ["python", "-m", module]:
            commands.append(words[3:])
    return commands


def test_the_cf21_recipe_is_the_fast_recipe_on_the_identified_vehicle_and_its_spread():
    recipe, fast = load_config(PATH), load_config(CONFIG_DIR / "ppo_hover_cf2x_fast.yaml")
    assert recipe["env"]["model"] == "cf21" and recipe["env"]["randomize"] == "cf21"
    changed_env = {k for k in {*recipe["env"], *fast["env"]} if recipe["env"].get(k) != fast["env"].get(k)}
    assert changed_env == {"model", "randomize"}
    changed = {k for k in {*recipe, *fast} if k != "env" and recipe.get(k) != fast.get(k)}
    assert changed == {"n_timesteps"}
    rollout = recipe["n_envs"] * recipe["n_steps"]
    assert recipe["n_timesteps"] % rollout == 0 and recipe["eval_freq"] % rollout == 0


def test_the_cf21_recipes_env_draws_cf21_vehicles_within_the_identified_range():
    env_kwargs = load_config(PATH)["env"]
    env = QuadcopterVectorEnv(16, **env_kwargs)
    obs, _ = env.reset(seed=list(range(16)))
    drawn = env.episode_params
    env.close()
    assert obs.shape == (16, 53)  # 18 + 8 x 4 actions + 3 of the position error integral
    np.testing.assert_allclose(drawn.mass, PRESETS["cf21"].mass, rtol=0, atol=1e-12)  # the mass is not drawn
    low, high = RANDOMIZE_PROFILES["cf21"]["motor_tau_down_s"]
    tau = np.asarray(drawn.motor_tau_down_s)
    assert np.all((tau >= low) & (tau <= high)) and np.ptp(tau) > 0.1 * (high - low)


def test_the_headers_training_command_parses_and_names_this_recipe():
    (argv,) = _header_commands("agents.train")
    args = train_cli.build_parser().parse_args(["0" if word == "N" else word for word in argv])  # N: the seed
    assert args.config == PATH.relative_to(CONFIG_DIR.parent) and args.seed == 0
    assert len(_header_commands("agents.evaluate")) == 3 and len(_header_commands("agents.export")) == 1


@pytest.mark.parametrize("argv", _header_commands("agents.evaluate"), ids=lambda a: " ".join(a[1:]))
def test_the_headers_evaluation_commands_fly_cf21(argv):
    """Each evaluation of the header flies model="cf21", randomised when it says so, under its own label."""
    suites = argv[argv.index("--suite") + 1].split(",") if "--suite" in argv else ["nominal"]
    (suite,), _ = parse_suites(suites)
    overrides = parse_env_overrides([argv[i + 1] for i, word in enumerate(argv) if word == "--set"])
    kwargs = {**suite_env_kwargs(suite, load_config(PATH)["env"]), **overrides}
    env = QuadcopterVectorEnv(8, **kwargs)
    env.reset(seed=list(range(8)))
    drawn = env.episode_params
    env.close()
    np.testing.assert_allclose(drawn.mass, PRESETS["cf21"].mass, rtol=0, atol=1e-12)
    k_force = np.broadcast_to(drawn.k_force, (8,))
    if kwargs.get("randomize") == "cf21":
        low, high = RANDOMIZE_PROFILES["cf21"]["k_force"]
        assert np.all((k_force >= low) & (k_force <= high)) and np.ptp(k_force) > 0
        assert suite_label(suite, overrides) != suite.name  # stored apart from the cf2x robust suite's entry
    else:
        assert suite is SUITES["nominal"] and np.all(k_force == PRESETS["cf21"].k_force)
