"""The default reward: every step alive pays more than a crash, and returns rise from crashing to hovering."""

from __future__ import annotations

import numpy as np

from benchmarks.reward_returns import controllers, fly
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics.rotations import quat_from_euler
from quadcopter_env.tasks.hover import HoverTask, RewardWeights, reward_s, tilt_s


def random_states(rng: np.random.Generator, n: int, task: HoverTask) -> np.ndarray:
    """States up to three flight volumes away, with speeds and body rates far past anything flown."""
    x = np.empty((n, 13))
    x[:, :3] = task.target_N + rng.uniform(-3, 3, (n, 3)) * task.flight_half_width_m
    x[:, 3:6] = rng.uniform(-50, 50, (n, 3))
    euler = np.column_stack([rng.uniform(-0.7, 0.7, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
    x[:, 6:10] = quat_from_euler(euler)
    x[:, 10:13] = rng.uniform(-200, 200, (n, 3))
    return x


def test_every_step_alive_pays_more_than_the_step_a_crash_ends():
    rng = np.random.default_rng(0)
    task, weights = HoverTask(), RewardWeights().as_array()
    terms = np.zeros(len(weights))
    lowest_alive, highest_crash = np.inf, -np.inf
    for x in random_states(rng, 20_000, task):
        tilt = tilt_s(x)
        if tilt > task.max_tilt_rad:
            continue
        action = rng.choice([-1.0, 1.0], 4) if rng.random() < 0.5 else rng.uniform(-1, 1, 4)
        hover = rng.uniform(-1, 1, 4)  # any model's and actuator's hover action, per entry
        yaw = float(rng.uniform(-np.pi, np.pi))
        lowest_alive = min(lowest_alive, reward_s(x, action, hover, task.target_N, False, weights, terms, yaw, tilt))
        highest_crash = max(highest_crash, reward_s(x, action, hover, task.target_N, True, weights, terms, yaw, tilt))
    # Far away, tumbling, motors at the far end, yaw pi, at the tilt limit: the worst an alive step can be.
    far = np.concatenate([task.target_N + 10.0, [50, 50, 50], [1, 0, 0, 0], [200, 200, 200]])
    worst = reward_s(
        far, np.full(4, 1.0), np.full(4, -1.0), task.target_N, False, weights, terms, np.pi, task.max_tilt_rad
    )
    assert worst > 0.05 and lowest_alive >= worst - 1e-12
    assert highest_crash <= -RewardWeights().crash < 0


def test_returns_rise_from_crashing_to_hovering():
    env = QuadcopterVectorEnv(1)
    table = controllers(env)
    weights = RewardWeights()
    returns = {name: fly(policy, weights, episodes=20)["mean_return"] for name, policy in table.items()}
    assert returns["hover"] > returns["random"]
    # (Not hover_then_lqr_100: an LQR taking over a vehicle tumbling after 1 s may crash it sooner than hover would.)
    survival = ["hover", "hover_then_lqr_60", "hover_then_lqr_30", "hover_then_lqr_10", "lqr"]
    precision = ["lqr_offset_1.0", "lqr_offset_0.5", "lqr_offset_0.2", "lqr_offset_0.05", "lqr"]
    for ladder in (survival, precision):
        values = [returns[name] for name in ladder]
        assert values == sorted(values) and len(set(values)) == len(values), dict(zip(ladder, values, strict=True))
