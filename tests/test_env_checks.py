"""Settings the integrator cannot honour, and bad keywords, options or actions: one clear error, or the right result."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import quadcopter_env  # noqa: F401 (registers the ids)
from quadcopter_env.envs.env import DEFAULT_SUBSTEPS, MAX_RK4_STEP_S, EnvSettings, QuadcopterEnv, substeps_for
from quadcopter_env.envs.vector_env import QuadcopterVectorEnv
from quadcopter_env.physics import dynamics
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.tasks.hover import hover_action

CF = PRESETS["crazyflie"]
HOVER_ACTION = hover_action(CF.omega_hover, CF.omega_min, CF.omega_max)


# ----------------------------------------------------------------------------------------------------
# Substeps follow the control rate


@pytest.mark.parametrize("control_hz", [1.0, 7.0, 30.0, 50.0, 100.0, 120.0, 400.0, 500.0, 1000.0])
def test_substeps_follow_control_hz_so_no_rk4_step_exceeds_the_accuracy_bound(control_hz):
    settings = EnvSettings.from_kwargs(control_hz=control_hz)
    h_s = settings.dt / settings.substeps
    assert h_s <= MAX_RK4_STEP_S * (1 + 1e-12)
    assert settings.substeps == 1 or settings.dt / (settings.substeps - 1) > MAX_RK4_STEP_S  # the fewest


def test_the_default_rate_keeps_its_four_substeps():
    assert substeps_for(100.0) == DEFAULT_SUBSTEPS == EnvSettings.from_kwargs().substeps == 4


def test_one_control_step_at_1_hz_matches_a_dop853_reference():
    """control_hz=1 used to take one RK4 step of 1 s (position 1e13 m); now 400 steps of 2.5 ms."""
    from benchmarks.substep_error import reference_rhs

    env = QuadcopterEnv(control_hz=1.0, episode_seconds=5.0)
    env.reset(seed=0)
    x0 = env.state
    action = np.full(4, HOVER_ACTION + 0.01, dtype=np.float32)
    _, reward, _, _, info = env.step(action)
    omega = info["motor_speeds_rad_s"]
    p = CF
    args = (omega**2, p.mass, p.arm_length, p.g, p.k_force, p.k_torque)
    sol = solve_ivp(reference_rhs, (0.0, 1.0), x0, method="DOP853", rtol=1e-12, atol=1e-12, args=args)
    reference = sol.y[:, -1]
    reference[6:10] /= np.linalg.norm(reference[6:10])
    assert math.isfinite(reward) and np.abs(info["state"] - reference).max() < 1e-6


def test_a_forced_coarse_substep_count_is_refused_unless_asked_for_explicitly():
    with pytest.raises(ValueError, match=r"substeps=1 at control_hz=100 makes RK4 steps of 10 ms.*substeps>=4.*"):
        gym.make("Quadcopter-v0", substeps=1)
    with pytest.raises(ValueError, match=r"substeps=2 at control_hz=20"):
        gym.make("Quadcopter-v0", control_hz=20.0, substeps=2)
    # The documented way to compare at one RK4 step per 10 ms control step:
    env = gym.make("Quadcopter-v0", substeps=1, allow_coarse_rk4=True).unwrapped
    assert env.settings.substeps == 1
    env.reset(seed=0)
    x0 = env.state
    _, _, _, _, info = env.step(np.full(4, HOVER_ACTION, dtype=np.float32))
    expected = dynamics.rk4_step(x0, info["motor_speeds_rad_s"], CF, 0.01, 1)
    np.testing.assert_array_equal(info["state"], expected)
    with pytest.raises(ValueError, match="allow_coarse_rk4 must be True or False"):
        gym.make("Quadcopter-v0", allow_coarse_rk4="yes")


# ----------------------------------------------------------------------------------------------------
# One numeric keyword check that names the keyword


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"episode_seconds": "abc"}, r"episode_seconds must be a positive number \(s\), got 'abc'"),
        ({"episode_seconds": 0.001}, r"episode_seconds must last at least one control step"),
        ({"control_hz": [1, 2]}, r"control_hz must be a positive number \(Hz\), got \[1, 2\]"),
        ({"control_hz": "100"}, r"control_hz must be a positive number \(Hz\), got '100'"),
        ({"control_hz": True}, r"control_hz must be a positive number"),
        ({"control_hz": 1 + 2j}, r"control_hz must be a positive number"),
        ({"control_hz": math.nan}, r"control_hz must be a positive number"),
        ({"substeps": 4.0}, r"substeps must be a positive integer, got 4.0"),
        ({"substeps": "4"}, r"substeps must be a positive integer, got '4'"),
        ({"max_tilt_rad": "abc"}, r"max_tilt_rad must be a finite number \(rad\), got 'abc'"),
        ({"ground_z_m": [0]}, r"ground_z_m must be a finite number \(m\), got \[0\]"),
    ],
)
def test_numeric_keywords_are_checked_alike_and_named(kwargs, message):
    for make in (lambda: gym.make("Quadcopter-v0", **kwargs), lambda: QuadcopterVectorEnv(2, **kwargs)):
        with pytest.raises(ValueError, match=message):
            make()


def test_numpy_numbers_are_numbers():
    settings = EnvSettings.from_kwargs(control_hz=np.float32(50.0), substeps=np.int64(8), episode_seconds=np.int16(2))
    assert (settings.control_hz, settings.substeps, settings.max_steps) == (50.0, 8, 100)


# ----------------------------------------------------------------------------------------------------
# Reset options, start states, stepping before reset, actions


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ([1, 2], r"reset options must be a dict \(keys: position, velocity, euler, euler_rates, body_rates\)"),
        ({"euler": "abc"}, r"reset option euler must be 3 finite numbers, got 'abc'"),
        ({"velocity": [0, 0, 1j]}, r"reset option velocity must be 3 finite numbers"),
        ({"position": (0, 0, -1)}, r"position=\(0, 0, -1\) give a start state that is already terminated \(ground\)"),
        ({"position": (5, 0, 1)}, r"already terminated \(flight_volume\)"),
        ({"euler": (1.2, 0, 0)}, r"already terminated \(tilt\)"),
    ],
)
def test_bad_reset_options_say_what_is_wrong(options, message):
    with pytest.raises(ValueError, match=message):
        QuadcopterEnv().reset(seed=0, options=options)
    if isinstance(options, dict):
        with pytest.raises(ValueError, match=message):
            QuadcopterVectorEnv(2).reset(seed=0, options=options)


def test_step_before_reset_says_to_reset():
    with pytest.raises(RuntimeError, match=r"call reset\(\) before step\(\)"):
        QuadcopterEnv().step(np.zeros(4, dtype=np.float32))


@pytest.mark.parametrize(
    "action", [np.full(4, 0.1 + 0.2j), np.array([True, False, True, False]), [True] * 4, ["0.1"] * 4]
)
def test_complex_bool_and_text_actions_are_refused(action):
    env = QuadcopterEnv()
    _, info = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be real numbers \(not bool, complex or text\)"):
        env.step(action)
    np.testing.assert_array_equal(env.state, info["state"])
    vec = QuadcopterVectorEnv(2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers"):
        vec.step(np.stack([np.asarray(action)] * 2))


# ----------------------------------------------------------------------------------------------------
# Episode length through gym.make


def test_the_spec_shows_the_episode_budget():
    assert gym.make("Quadcopter-v0").spec.max_episode_steps == 1000
    assert gym.make("Quadcopter-v0", episode_seconds=5.0).spec.max_episode_steps == 500
    assert gym.make("Quadcopter-v0", episode_seconds=20.0).spec.max_episode_steps == 2000


def test_gym_make_max_episode_steps_lengthens_the_episode_past_episode_seconds():
    env = gym.make("Quadcopter-v0", max_episode_steps=1500)
    assert env.spec.max_episode_steps == 1500 and env.unwrapped.spec.max_episode_steps == 1500
    env.reset(seed=0, options={"position": [0, 0, 1], "velocity": [0, 0, 0], "euler": [0, 0, 0]})
    truncated = [env.step(np.full(4, HOVER_ACTION, dtype=np.float32))[3] for _ in range(1500)]
    assert truncated == [False] * 1499 + [True]
    # Built directly, or by gym.make with no K or with -1 (no TimeLimit), the env keeps episode_seconds' budget.
    assert gym.make("Quadcopter-v0", max_episode_steps=-1).unwrapped.spec.max_episode_steps == 1000
    assert gym.make("Quadcopter-v0", episode_seconds=2.0).spec.max_episode_steps == 200


def test_gym_make_max_episode_steps_shortens_the_episode():
    env = gym.make("Quadcopter-v0", max_episode_steps=30)
    assert env.spec.max_episode_steps == 30
    env.reset(seed=0, options={"position": [0, 0, 1], "velocity": [0, 0, 0], "euler": [0, 0, 0]})
    truncated = [env.step(np.full(4, HOVER_ACTION, dtype=np.float32))[3] for _ in range(30)]
    assert truncated == [False] * 29 + [True]


# ----------------------------------------------------------------------------------------------------
# First use


FIRST_USE = """
import sys
import time

import gymnasium as gym
import numpy as np
import quadcopter_env
from quadcopter_env import PRESETS
from quadcopter_env.physics import dynamics
from quadcopter_env._first_use import QUIET_SECONDS

env = gym.make("Quadcopter-v0")
env.reset(seed=0)
env.step(np.zeros(4, dtype=np.float32))
env.reset(seed=1)
gym.make("Quadcopter-v0").reset(seed=2)
time.sleep(QUIET_SECONDS + 0.5)  # a later compilation is announced again
print("then the dynamics", file=sys.stderr, flush=True)
params = PRESETS["crazyflie"]  # the README's dynamics snippet
x = dynamics.make_state(p_N=(0, 0, 1), euler=(0.1, 0, 0))
dynamics.rk4_step(x, np.full(4, params.omega_hover), params, dt=0.01, substeps=4)
"""


def test_compiling_at_run_time_is_announced_each_time_and_a_cached_start_is_silent(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from quadcopter_env._first_use import NOTICE

    root = Path(__file__).resolve().parent.parent
    env = {"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path / "numba")}

    def run() -> str:
        result = subprocess.run(
            [sys.executable, "-c", FIRST_USE], cwd=root, env=env, capture_output=True, text=True, timeout=900
        )
        assert result.returncode == 0, result.stderr
        return result.stderr

    first = run().splitlines()  # an empty cache: the env's kernels compile, then the dynamics'
    # One notice per burst of compilations; a loaded machine may split a burst, so count at least one each.
    env_part, dynamics_part = first[: first.index("then the dynamics")], first[first.index("then the dynamics") + 1 :]
    assert env_part and set(env_part) == {NOTICE}, first
    assert dynamics_part and set(dynamics_part) == {NOTICE}, first
    assert "compiling" not in run()  # loaded from the cache


def _compile_event(status, module: str):
    from types import SimpleNamespace

    from numba.core import event

    dispatcher = SimpleNamespace(py_func=SimpleNamespace(__module__=module))
    return event.Event("numba:compile", status, data={"dispatcher": dispatcher})


def test_the_notice_counts_nested_compilations_once_and_ignores_other_packages(monkeypatch):
    import io

    from numba.core.event import EventStatus

    from quadcopter_env import _first_use

    clock = [100.0]
    monkeypatch.setattr(_first_use.time, "monotonic", lambda: clock[0])
    out = io.StringIO()
    notice = _first_use.CompileNotice(stream=out)
    for status, module in [
        (EventStatus.START, "numba.cpython.builtins"),  # Numba's own: never announced
        (EventStatus.START, "quadcopter_env.engine.simulator"),
        (EventStatus.START, "quadcopter_env.physics.dynamics"),  # compiled as part of the first
        (EventStatus.END, "quadcopter_env.physics.dynamics"),
        (EventStatus.END, "quadcopter_env.engine.simulator"),
    ]:
        notice.notify(_compile_event(status, module))
    assert out.getvalue() == _first_use.NOTICE + "\n"
    clock[0] += _first_use.QUIET_SECONDS / 2  # the same burst
    notice.notify(_compile_event(EventStatus.START, "quadcopter_env.tasks.hover"))
    notice.notify(_compile_event(EventStatus.END, "quadcopter_env.tasks.hover"))
    clock[0] += 2 * _first_use.QUIET_SECONDS  # a new one
    notice.notify(_compile_event(EventStatus.START, "quadcopter_env.envs.vector_env"))
    assert notice.notices == 2 and out.getvalue().count(_first_use.NOTICE) == 2


def test_the_setup_steps_the_threaded_vector_kernel(monkeypatch):
    from quadcopter_env._first_use import compile_kernels, parallel_vehicles
    from quadcopter_env.envs.vector_env import FasterKernel

    if not parallel_vehicles():
        pytest.skip("one Numba thread here: parallel=True never steps on threads")
    used, next_kernel = [], FasterKernel.next
    monkeypatch.setattr(FasterKernel, "next", lambda self: used.append(next_kernel(self)) or used[-1])
    compile_kernels(["parallel vector env"])
    assert FasterKernel.KERNELS[1] in used  # compiled (or loaded from the cache) by make setup


def test_the_import_paths_of_before_the_subpackages_give_the_same_modules_with_a_warning():
    import importlib
    import sys
    import warnings

    from quadcopter_env._moved import MOVED

    first_imports = 0
    for old, new in MOVED.items():
        first = old not in sys.modules  # only the first import of an old path warns; later ones find it there
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            module = importlib.import_module(old)
        assert module is importlib.import_module(new), old
        if first:
            first_imports += 1
            assert [str(w.message) for w in caught] == [f"{old} moved to {new}: import it from there"]
    assert first_imports > 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        from quadcopter_env.tasks import HoverTask  # a name of the hover task's old module
    from quadcopter_env.tasks.hover import HoverTask as HoverTaskNow

    assert HoverTask is HoverTaskNow and "quadcopter_env.tasks.HoverTask moved to" in str(caught[0].message)
    with pytest.raises(ImportError, match="cannot import name 'NoSuchName'"):
        from quadcopter_env.actuators import NoSuchName  # noqa: F401
