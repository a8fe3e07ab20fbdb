"""QuadcopterVectorEnv: the native vector env equals N single envs, bit for bit, through autoresets."""

from __future__ import annotations

import dataclasses
import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from vector_helpers import CF, HOVER_ACTION, SHORT, N, wild_actions

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.tasks.hover import REWARD_TERMS


def assert_same(a: Any, b: Any, path: str = "") -> None:
    """Equal bit for bit: same keys, dtypes, shapes and values (object arrays element by element)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), (path, sorted(a), sorted(b))
        for key in a:
            assert_same(a[key], b[key], f"{path}/{key}")
    elif isinstance(a, (tuple, list)):
        assert len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{k}]")
    elif isinstance(a, np.ndarray) and a.dtype == object:
        assert isinstance(b, np.ndarray) and b.dtype == object and a.shape == b.shape, path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{k}]")
    elif a is None or isinstance(a, str):
        assert a == b, (path, a, b)
    else:
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, (path, a.dtype, b.dtype, a.shape, b.shape)
        assert np.array_equal(a, b), (path, a, b)


def test_make_vec_returns_the_native_vector_env_with_declared_semantics():
    for env_id in ("Quadcopter-v0", "quadcopter_env:Quadcopter-v0"):
        envs = gym.make_vec(env_id, num_envs=3)
        assert isinstance(envs, QuadcopterVectorEnv)
        assert envs.num_envs == 3
        assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP  # Gymnasium's default
        single = gym.make("Quadcopter-v0")
        assert envs.single_observation_space == single.observation_space
        assert envs.single_action_space == single.action_space
        assert envs.observation_space.shape == (3, 12) and envs.action_space.shape == (3, 4)
        assert envs.spec is not None and envs.spec.id == "Quadcopter-v0"
        envs.close()
    for mode in AutoresetMode:
        envs = gym.make_vec("Quadcopter-v0", num_envs=2, autoreset_mode=mode.value)
        assert envs.metadata["autoreset_mode"] is mode


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
@pytest.mark.parametrize("extra", [{}, {"max_episode_steps": 7}], ids=["own_budget", "max_episode_steps"])
def test_equals_sync_vector_env_bit_for_bit_through_autoresets(mode, extra):
    """Observations, rewards, episode ends, final observations and every info, against SyncVectorEnv."""
    native = gym.make_vec("Quadcopter-v0", num_envs=N, autoreset_mode=mode, **SHORT, **extra)
    sync = gym.make_vec(
        "Quadcopter-v0", num_envs=N, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}, **SHORT, **extra
    )
    assert_same(native.reset(seed=3), sync.reset(seed=3))
    terminated = truncated = 0
    for actions in wild_actions(120):
        result = native.step(actions)
        assert_same(result, sync.step(actions))
        terminated += result[2].sum()
        truncated += result[3].sum()
    assert truncated > 0 and (terminated > 0 or extra)  # both kinds of end (no crash fits in 7 steps)
    # Unseeded resets continue each sub-env's generator alike.
    assert_same(native.reset(), sync.reset())


def test_equals_n_single_envs_with_same_step_resets():
    """Sub-env i is gym.make("Quadcopter-v0") seeded 7 + i, reset as soon as its episode ends."""
    native = gym.make_vec("Quadcopter-v0", num_envs=N, autoreset_mode=AutoresetMode.SAME_STEP, **SHORT)
    singles = [gym.make("Quadcopter-v0", **SHORT) for _ in range(N)]
    obs, _ = native.reset(seed=7)
    assert np.array_equal(obs, np.stack([env.reset(seed=7 + i)[0] for i, env in enumerate(singles)]))
    ends = 0
    for actions in wild_actions(100, seed=1):
        obs, reward, terminated, truncated, infos = native.step(actions)
        for i, env in enumerate(singles):
            single_obs, single_reward, single_term, single_trunc, single_info = env.step(actions[i])
            assert reward[i] == single_reward and terminated[i] == single_term and truncated[i] == single_trunc
            if single_term or single_trunc:
                ends += 1
                assert infos["_final_obs"][i]
                assert np.array_equal(infos["final_obs"][i], single_obs)
                assert np.array_equal(infos["final_info"]["state"][i], single_info["state"])
                assert infos["final_info"]["termination"][i] == single_info["termination"]
                single_obs, _ = env.reset()
            else:
                assert "final_obs" not in infos or not infos["_final_obs"][i]
                assert np.array_equal(infos["state"][i], single_info["state"])
            assert np.array_equal(obs[i], single_obs)
    assert ends >= N


def test_per_vehicle_parameters_equal_single_envs_with_those_parameters():
    masses = CF.mass * np.linspace(0.9, 1.1, N)
    arms = CF.arm_length * np.linspace(1.05, 0.95, N)
    fleet = dataclasses.replace(CF, mass=masses, arm_length=arms)
    native = gym.make_vec("Quadcopter-v0", num_envs=N, model=fleet)
    singles = [
        gym.make("Quadcopter-v0", model=dataclasses.replace(CF, mass=float(m), arm_length=float(a)))
        for m, a in zip(masses, arms, strict=True)
    ]
    obs, infos = native.reset(seed=0)
    assert np.array_equal(infos["motor_speeds_rad_s"][:, 0], fleet.omega_hover)
    single_obs = [env.reset(seed=i)[0] for i, env in enumerate(singles)]
    assert np.array_equal(obs, np.stack(single_obs))
    actions = np.full((N, 4), HOVER_ACTION, dtype=np.float32)
    for _ in range(30):
        obs, reward, _, _, _ = native.step(actions)
        steps = [env.step(actions[i]) for i, env in enumerate(singles)]
        assert np.array_equal(obs, np.stack([s[0] for s in steps]))
        assert np.array_equal(reward, np.array([s[1] for s in steps]))
    with pytest.raises(ValueError, match="length 5, but num_envs is 4"):
        QuadcopterVectorEnv(4, model=fleet)


def test_seeds_follow_sync_vector_env_and_repeat_exactly():
    a, b = QuadcopterVectorEnv(N), QuadcopterVectorEnv(N)
    assert np.array_equal(a.reset(seed=10)[0], b.reset(seed=np.arange(10, 10 + N))[0])
    assert a.np_random_seed == tuple(range(10, 10 + N))
    assert len(a.np_random) == N and all(isinstance(r, np.random.Generator) for r in a.np_random)
    actions = wild_actions(40)
    seen_a = [a.step(x)[0] for x in actions]
    seen_b = [b.step(x)[0] for x in actions]
    assert all(np.array_equal(x, y) for x, y in zip(seen_a, seen_b, strict=True))
    other = QuadcopterVectorEnv(N)
    assert not np.array_equal(other.reset(seed=11)[0], a.reset(seed=10)[0])
    # A None in the list keeps that sub-env's generator running.
    c = QuadcopterVectorEnv(2)
    c.reset(seed=0)
    first = c.reset(seed=[None, 1])[0]
    assert np.array_equal(first[1], QuadcopterVectorEnv(2).reset(seed=0)[0][1])
    with pytest.raises(ValueError, match="one seed"):
        c.reset(seed=[1, 2, 3])


def test_pickled_env_continues_identically():
    env = QuadcopterVectorEnv(N, **SHORT)
    env.reset(seed=4)
    actions = wild_actions(80, seed=3)
    for x in actions[:20]:
        env.step(x)
    clone = pickle.loads(pickle.dumps(env))
    for x in actions[20:]:
        assert_same(env.step(x), clone.step(x))


def test_reset_options_apply_to_every_reset_sub_env_and_reset_mask_resets_only_those():
    env = QuadcopterVectorEnv(4, autoreset_mode=AutoresetMode.SAME_STEP)
    sync = gym.make_vec("Quadcopter-v0", num_envs=4, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})  # fmt: skip
    options = {"position": [0.1, -0.2, 1.3], "euler": [0.05, -0.1, 0.2]}
    assert_same(env.reset(seed=2, options=options), sync.reset(seed=2, options=options))
    assert np.allclose(env.states[:, 0:3], [0.1, -0.2, 1.3])
    actions = wild_actions(5, n=4)
    for x in actions:
        assert_same(env.step(x), sync.step(x))
    mask = np.array([False, True, False, True])
    before = env.states
    obs, infos = env.reset(options={"reset_mask": mask})
    assert_same((obs, infos), sync.reset(options={"reset_mask": mask.copy()}))
    assert np.array_equal(env.states[~mask], before[~mask]) and not np.array_equal(env.states[mask], before[mask])
    assert np.array_equal(infos["_state"], mask) and np.array_equal(env.episode_steps, [5, 0, 5, 0])
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"pos": [0, 0, 1]})
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options={"reset_mask": [True, False, True, True]})
    with pytest.raises(ValueError, match="at least one"):
        env.reset(options={"reset_mask": np.zeros(4, dtype=bool)})


@pytest.mark.parametrize(
    ("actions", "message"),
    [
        (np.zeros((N - 1, 4)), r"shape \(5, 4\)"),
        (np.zeros(4), r"shape \(5, 4\)"),
        (np.array([[0.0] * 4] * 3 + [[0.0, np.nan, 0.0, 0.0]] + [[0.0] * 4]), "finite.*sub-env 3"),
        (np.array([[np.inf] * 4] * N), "finite.*sub-env 0"),
        ("hover", "numbers"),
    ],
)
def test_bad_actions_raise_and_leave_every_vehicle_alone(actions, message):
    env = QuadcopterVectorEnv(N)
    env.reset(seed=0)
    before = env.states
    with pytest.raises(ValueError, match=message):
        env.step(actions)
    assert np.array_equal(env.states, before)


def test_out_of_range_actions_are_clipped_as_in_the_single_env():
    env = QuadcopterVectorEnv(2)
    env.reset(seed=0)
    _, _, _, _, infos = env.step(np.array([[5.0, -5.0, 1.0, -1.0], [2.0, 2.0, 2.0, 2.0]], dtype=np.float32))
    assert np.array_equal(infos["motor_speeds_rad_s"][0], [CF.omega_max, CF.omega_min, CF.omega_max, CF.omega_min])
    assert np.array_equal(infos["motor_speeds_rad_s"][1], [CF.omega_max] * 4)


def test_actions_of_any_strides_dtype_or_form_step_as_a_plain_array_and_are_not_modified():
    # The serial kernel reads float32 and float64 arrays of any strides as they are (and never writes them);
    # lists and other dtypes are converted first.
    plain = wild_actions(1)[0] * 3.0  # beyond [-1, 1]: the kernel clips its own copy
    wide = np.zeros((N, 8))
    wide[:, ::2] = plain
    read_only = plain.astype(np.float32)
    read_only.flags.writeable = False
    cases = (
        (wide[:, ::2], plain), (wide[:, -2::-2], plain[:, ::-1].copy()), (read_only, read_only.astype(np.float64)),
        (plain.tolist(), plain), (plain.astype(np.float16), plain.astype(np.float16).astype(np.float64)),
        (np.asfortranarray(plain), plain),
    )  # fmt: skip
    for actions, same in cases:
        a, b = QuadcopterVectorEnv(N), QuadcopterVectorEnv(N)
        a.reset(seed=3)
        b.reset(seed=3)
        before = np.array(actions, copy=True)
        for _ in range(3):
            assert_same(a.step(actions), b.step(same.copy()))
        assert np.array_equal(np.asarray(actions), before)  # not clipped in place


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_envs": 0}, "num_envs must be a positive integer"),
        ({"num_envs": 2.0}, "num_envs must be a positive integer"),
        ({"num_envs": True}, "num_envs must be a positive integer"),
        ({"num_envs": 2, "render_mode": "human"}, "render_mode must be one of"),
        ({"num_envs": 2, "autoreset_mode": "Sometimes"}, "autoreset_mode must be"),
        ({"num_envs": 2, "max_episode_steps": 0}, "max_episode_steps must be a positive integer"),
        ({"num_envs": 2, "parallel": "yes"}, "parallel must be True or False"),
        ({"num_envs": 2, "control_hz": -1.0}, "control_hz"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, message):
    with pytest.raises(ValueError, match=message):
        QuadcopterVectorEnv(**kwargs)


def test_unknown_keyword_names_the_known_ones():
    with pytest.raises(TypeError, match="unknown Quadcopter-v0 keyword"):
        gym.make_vec("Quadcopter-v0", num_envs=2, episode_length=5)


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        QuadcopterVectorEnv(2).step(np.zeros((2, 4)))


def test_max_episode_steps_sets_the_episode_length_and_shows_in_the_spec():
    assert QuadcopterVectorEnv(1).max_episode_steps == 1000  # episode_seconds 10 s at 100 Hz
    assert QuadcopterVectorEnv(1, max_episode_steps=5).max_episode_steps == 5
    assert QuadcopterVectorEnv(1, max_episode_steps=2000).max_episode_steps == 2000  # longer than 10 s too
    assert gym.make_vec("Quadcopter-v0", num_envs=2).spec.max_episode_steps == 1000
    still = {"start_position_m": 0, "start_euler_rad": 0, "start_velocity_m_s": 0, "start_body_rate_rad_s": 0}
    envs = gym.make_vec("Quadcopter-v0", num_envs=2, max_episode_steps=1200, **still)  # hovers in place
    assert envs.spec.max_episode_steps == 1200
    envs.reset(seed=0)
    hover = np.full((2, 4), np.float32(HOVER_ACTION))
    for _ in range(1199):
        _, _, terminated, truncated, _ = envs.step(hover)
        assert not truncated.any() and not terminated.any()
    assert envs.step(hover)[3].all()  # the 1200th step truncates


@pytest.mark.parametrize("wrapper", ["NormalizeObservation", "FlattenObservation", "NormalizeReward"])
def test_gymnasium_vector_wrappers_work_on_make_vec_as_on_sync_vector_env(wrapper):
    wrap = getattr(gym.wrappers.vector, wrapper)
    native = wrap(gym.make_vec("Quadcopter-v0", num_envs=4, **SHORT))
    sync = wrap(gym.make_vec("Quadcopter-v0", num_envs=4, vectorization_mode="sync", **SHORT))
    assert_same(native.reset(seed=3), sync.reset(seed=3))
    for actions in wild_actions(60, n=4):
        assert_same(native.step(actions), sync.step(actions))


def test_disabled_autoreset_resets_only_through_the_reset_mask():
    native = QuadcopterVectorEnv(3, autoreset_mode=AutoresetMode.DISABLED, **SHORT)
    sync = gym.make_vec("Quadcopter-v0", num_envs=3, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.DISABLED}, **SHORT)  # fmt: skip
    assert_same(native.reset(seed=5), sync.reset(seed=5))
    ended_once = False
    for actions in wild_actions(80, n=3):
        result = native.step(actions)
        assert_same(result, sync.step(actions))
        ended = result[2] | result[3]
        if ended.any():
            ended_once = True
            assert_same(native.reset(options={"reset_mask": ended}), sync.reset(options={"reset_mask": ended.copy()}))
    assert ended_once


def test_results_are_new_arrays_every_call_and_the_reward_is_the_sum_of_its_terms():
    env = QuadcopterVectorEnv(N, **SHORT)
    first = env.reset(seed=0)
    previous = None
    for actions in wild_actions(30):
        result = env.step(actions)
        _, reward, _, _, infos = result
        # An ended episode's terms are in final_info; the top level already describes the next episode.
        ended = infos.get("_final_info", np.zeros(N, dtype=bool))
        final = infos.get("final_info", infos)
        terms = sum(np.where(ended, final[f"reward_{n}"], infos[f"reward_{n}"]) for n in REWARD_TERMS)
        assert np.allclose(reward, terms, rtol=0, atol=1e-12)
        # Every writeable array is new; read-only ones (the masks) may be shared, since nobody can change them.
        for old in (first, previous):
            if old is None:
                continue
            old_arrays = [a for a in leaves(old) if isinstance(a, np.ndarray) and a.dtype != object]
            for a in (a for a in leaves(result) if isinstance(a, np.ndarray) and a.dtype != object):
                assert a.flags.writeable or a.dtype == bool  # only masks are read-only
                assert not a.flags.writeable or not any(np.shares_memory(a, b) for b in old_arrays)
        previous = result


@pytest.mark.parametrize("mode", [AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP])
def test_kept_results_never_change_and_shared_masks_are_read_only(mode):
    env = QuadcopterVectorEnv(N, autoreset_mode=mode, disturbance="l2f", **SHORT)
    kept = [env.reset(seed=0)]
    snapshots = [[np.copy(a) for a in leaves(kept[0])]]
    for actions in wild_actions(40):
        result = env.step(actions)
        kept.append(result)
        snapshots.append([np.copy(a) for a in leaves(result)])
    for result, snapshot in zip(kept, snapshots, strict=True):
        for leaf, then in zip(leaves(result), snapshot, strict=True):
            if isinstance(leaf, np.ndarray) and leaf.dtype == object:
                assert all(np.array_equal(a, b) for a, b in zip(leaf, then, strict=True))
            else:
                np.testing.assert_array_equal(leaf, then)
        infos = result[-1]
        for key in (k for k in infos if k.startswith("_")):
            with pytest.raises(ValueError, match="read-only"):
                infos[key][0] = not infos[key][0]
            with pytest.raises(ValueError):
                infos[key].flags.writeable = True


def leaves(tree: Any) -> list[Any]:
    if isinstance(tree, dict):
        return [leaf for value in tree.values() for leaf in leaves(value)]
    if isinstance(tree, (tuple, list)):
        return [leaf for value in tree for leaf in leaves(value)]
    return [tree]


def test_step_arrays_holds_what_step_reports():
    same_step = {"autoreset_mode": AutoresetMode.SAME_STEP, **SHORT}
    a, b = QuadcopterVectorEnv(N, **same_step), QuadcopterVectorEnv(N, **same_step)
    a.reset(seed=5)
    b.reset(seed=5)
    for actions in wild_actions(60, seed=4):
        out, rows, final = a.step_arrays(actions)
        obs, reward, terminated, truncated, infos = b.step(actions)
        assert np.array_equal(out.obs, obs) and np.array_equal(out.reward, reward)
        assert np.array_equal(rows, np.flatnonzero(terminated | truncated))
        for r, i in enumerate(rows):
            assert np.array_equal(final.obs[r], infos["final_obs"][i])
            assert np.array_equal(final.state[r], infos["final_info"]["state"][i])


def test_rgb_array_frames_equal_the_single_envs():
    pytest.importorskip("PIL")
    fleet = dataclasses.replace(CF, mass=CF.mass * np.array([1.0, 1.2]))
    native = gym.make_vec("Quadcopter-v0", num_envs=2, render_mode="rgb_array", model=fleet)
    singles = [
        gym.make("Quadcopter-v0", render_mode="rgb_array", model=dataclasses.replace(CF, mass=m)).unwrapped
        for m in (CF.mass, 1.2 * CF.mass)
    ]
    native.reset(seed=0)
    for i, env in enumerate(singles):
        env.reset(seed=i)
    actions = wild_actions(3, n=2)
    for x in actions:
        native.step(x)
        for i, env in enumerate(singles):
            env.step(x[i])
    frames = native.render()
    assert len(frames) == 2
    for frame, env in zip(frames, singles, strict=True):
        assert frame.dtype == np.uint8 and frame.ndim == 3
        assert np.array_equal(frame, env.render())
    assert QuadcopterVectorEnv(2).render() is None
