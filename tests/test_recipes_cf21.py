"""The cf21 hover recipes (configs/ppo_hover_cf21.yaml, configs/ppo_hover_cf21_ctbr.yaml), without training them:
what each changes from the cf2x recipe it derives from, that its env flies the identified vehicle and its spread,
and that the commands of its header run.

Their trainings and the figures of their headers are the README's ("The hover recipes on the identified
Crazyflie 2.1").
"""

from __future__ import annotations

import shlex

import numpy as np
import pytest

import agents.train as train_cli
from agents.config import CONFIG_DIR, load_config, parse_env_overrides
from agents.evaluate import SUITES, parse_suites, suite_env_kwargs, suite_label
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.sim.realism import RANDOMIZE_PROFILES

#: Each recipe: the cf2x recipe it derives from, the env keywords and the other keys it changes.
RECIPES = {
    "ppo_hover_cf21": ("ppo_hover_cf2x_fast", {"model", "randomize"}, {"n_timesteps"}),
    "ppo_hover_cf21_ctbr": (
        "ppo_hover_cf2x_ctbr",
        {"model", "randomize", "position_error_integral_radius_m"},
        {"n_timesteps"},
    ),
}


def _header_commands(name: str, module: str) -> list[list[str]]:
    """The arguments of each ``python -m <module>`` line of the recipe's header comment."""
    commands = []
    for line in (CONFIG_DIR / f"{name}.yaml").read_text().splitlines():
        if not line.startswith("#"):
            break
        command = line.lstrip("# ").split("(")[0]  # a parenthesis starts the line's comment
        if command.startswith(f"python -m {module} "):
            commands.append(shlex.split(command)[3:])
    return commands


def _drawn(kwargs, n: int = 16):
    """The parameters of ``n`` episodes of the env ``kwargs`` builds (seeds 0 to n - 1), and its observations."""
    env = QuadcopterVectorEnv(n, **kwargs)
    obs, _ = env.reset(seed=list(range(n)))
    drawn = env.episode_params
    env.close()
    return drawn, obs


@pytest.mark.parametrize("name", RECIPES)
def test_a_cf21_recipe_is_its_cf2x_recipe_on_the_identified_vehicle_and_its_spread(name):
    base, env_keys, keys = RECIPES[name]
    recipe, cf2x = load_config(CONFIG_DIR / f"{name}.yaml"), load_config(CONFIG_DIR / f"{base}.yaml")
    assert recipe["env"]["model"] == "cf21" and recipe["env"]["randomize"] == "cf21"
    assert {k for k in {*recipe["env"], *cf2x["env"]} if recipe["env"].get(k) != cf2x["env"].get(k)} == env_keys
    assert {k for k in {*recipe, *cf2x} if k != "env" and recipe.get(k) != cf2x.get(k)} == keys
    rollout = recipe["n_envs"] * recipe["n_steps"]
    assert recipe["n_timesteps"] % rollout == 0 and recipe["eval_freq"] % rollout == 0


@pytest.mark.parametrize("name", RECIPES)
def test_a_cf21_recipes_env_draws_cf21_vehicles_within_the_identified_range(name):
    drawn, obs = _drawn(load_config(CONFIG_DIR / f"{name}.yaml")["env"])
    assert obs.shape == (16, 53)  # 18 + 8 x 4 actions + 3 of the position error integral
    np.testing.assert_allclose(drawn.mass, PRESETS["cf21"].mass, rtol=0, atol=1e-12)  # the mass is not drawn
    low, high = RANDOMIZE_PROFILES["cf21"]["motor_tau_down_s"]
    tau = np.asarray(drawn.motor_tau_down_s)
    assert np.all((tau >= low) & (tau <= high)) and np.ptp(tau) > 0.1 * (high - low)


@pytest.mark.parametrize("name", RECIPES)
def test_a_cf21_recipes_header_trains_it_and_evaluates_and_exports_it(name):
    (argv,) = _header_commands(name, "agents.train")
    args = train_cli.build_parser().parse_args(["0" if word == "N" else word for word in argv])  # N: the seed
    assert args.config == (CONFIG_DIR / f"{name}.yaml").relative_to(CONFIG_DIR.parent) and args.seed == 0
    assert len(_header_commands(name, "agents.evaluate")) == 3 and len(_header_commands(name, "agents.export")) == 1


@pytest.mark.parametrize(
    ("name", "argv"),
    [(name, argv) for name in RECIPES for argv in _header_commands(name, "agents.evaluate")],
    ids=lambda value: value if isinstance(value, str) else " ".join(value[1:]),
)
def test_a_cf21_recipes_header_evaluations_fly_cf21(name, argv):
    """Each evaluation of the header flies model="cf21", randomised when it says so, under its own label."""
    suites = argv[argv.index("--suite") + 1].split(",") if "--suite" in argv else ["nominal"]
    (suite,), _ = parse_suites(suites)
    overrides = parse_env_overrides([argv[i + 1] for i, word in enumerate(argv) if word == "--set"])
    kwargs = {**suite_env_kwargs(suite, load_config(CONFIG_DIR / f"{name}.yaml")["env"]), **overrides}
    drawn, _ = _drawn(kwargs, 8)
    np.testing.assert_allclose(drawn.mass, PRESETS["cf21"].mass, rtol=0, atol=1e-12)
    k_force = np.broadcast_to(drawn.k_force, (8,))
    if kwargs.get("randomize") == "cf21":
        low, high = RANDOMIZE_PROFILES["cf21"]["k_force"]
        assert np.all((k_force >= low) & (k_force <= high)) and np.ptp(k_force) > 0
        assert suite_label(suite, overrides) != suite.name  # stored apart from the cf2x robust suite's entry
    else:
        assert suite is SUITES["nominal"] and np.all(k_force == PRESETS["cf21"].k_force)
