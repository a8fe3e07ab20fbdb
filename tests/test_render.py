"""``render_mode="rgb_array"``: frames drawn without a display."""

from __future__ import annotations

import dataclasses
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.wrappers import RenderCollection

import quadcopter_env  # noqa: F401  (registers Quadcopter-v0)
from quadcopter_env.envs.env import QuadcopterEnv
from quadcopter_env.physics.params import PRESETS
from quadcopter_env.tasks.hover import HoverTask
from quadcopter_env.viz.render import (
    _FAST_RGB,
    _HOVER_RGB,
    _SLOW_RGB,
    HUB_RGB,
    SKY_RGB,
    Camera,
    render_frame,
    rotor_colors,
    rotor_positions_C,
    thrust_over_weight,
)

MOTORS_OFF = -np.ones(4, dtype=np.float32)
STATE_LEVEL = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])


def hub_pixel(frame: np.ndarray, camera: Camera, p_N: np.ndarray) -> tuple[int, int]:
    """Pixel (row, column) where the vehicle's centre projects; asserts the hub colour is drawn there."""
    (u, v), _ = camera.project(p_N)
    row, col = round(float(v)), round(float(u))
    patch = frame[row - 1 : row + 2, col - 1 : col + 2].reshape(-1, 3)
    assert (patch == HUB_RGB).all(axis=1).any(), f"no hub colour around pixel {(row, col)}"
    return row, col


def test_frames_have_the_declared_shape_and_the_vehicle_falls_down_the_image():
    env = gym.make("Quadcopter-v0", render_mode="rgb_array")
    env.reset(seed=0, options={"position": [0.0, 0.0, 1.2], "euler": [0.2, -0.1, 0.3], "body_rates": [0, 0, 0]})
    camera = Camera.for_task(env.unwrapped.settings.task)
    first = env.render()
    assert first.shape == (480, 480, 3) and first.dtype == np.uint8
    start_px = hub_pixel(first, camera, env.unwrapped.state[:3])
    for _ in range(25):
        env.step(MOTORS_OFF)
    later = env.render()
    end_px = hub_pixel(later, camera, env.unwrapped.state[:3])
    assert end_px[0] > start_px[0] + 10, "falling moves the vehicle down the image"
    assert not np.array_equal(first, later)
    # The frame is a function of the state: the same state draws the same pixels.
    np.testing.assert_array_equal(later, env.render())


def test_render_collection_gathers_one_frame_per_reset_and_step():
    env = RenderCollection(gym.make("Quadcopter-v0", render_mode="rgb_array", episode_seconds=0.05))
    env.reset(seed=1)
    for _ in range(5):
        env.step(env.action_space.sample())
    frames = env.render()
    assert len(frames) == 6 and all(f.shape == (480, 480, 3) for f in frames)
    assert not np.array_equal(frames[0], frames[-1])


def test_env_checker_accepts_rgb_array_rendering():
    check_env(gym.make("Quadcopter-v0", render_mode="rgb_array").unwrapped, skip_render_check=False)


def test_render_without_rgb_array_mode_returns_none_and_bad_modes_raise():
    env = gym.make("Quadcopter-v0")
    env.reset(seed=0)
    assert env.unwrapped.render() is None
    with pytest.raises(ValueError, match="render_mode must be one of"):
        QuadcopterEnv(render_mode="ansi")


def test_human_mode_shows_every_reset_and_step_in_a_window(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")  # a window without a display
    env = gym.make("Quadcopter-v0", render_mode="human")
    assert type(env.unwrapped) is QuadcopterEnv  # no HumanRendering wrapper: the env draws itself
    shown = []
    window = env.unwrapped._window
    monkeypatch.setattr(window, "show", lambda frame, show=window.show: (shown.append(frame), show(frame)))
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(4, dtype=np.float32))
    assert env.render() is None and len(shown) == 4
    assert shown[0].shape == env.unwrapped._frame().shape and shown[0].dtype == np.uint8
    env.close()


def test_human_mode_without_pygame_is_one_line_at_construction(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(ValueError, match=r"^render_mode=\"human\" opens a window with pygame.*\[human\]") as error:
        gym.make("Quadcopter-v0", render_mode="human")
    assert "\n" not in str(error.value)


def test_rotor_colours_and_thrust_follow_the_motor_speed():
    params = PRESETS["crazyflie"]
    omega = np.array([params.omega_min, params.omega_hover, params.omega_max, params.omega_hover])
    colors = rotor_colors(omega, params)
    assert colors.dtype == np.uint8
    np.testing.assert_array_equal(colors[0], _SLOW_RGB.astype(np.uint8))
    np.testing.assert_array_equal(colors[1], _HOVER_RGB.astype(np.uint8))
    np.testing.assert_array_equal(colors[2], _FAST_RGB.astype(np.uint8))
    np.testing.assert_allclose(thrust_over_weight(np.full(4, params.omega_hover), params), 1.0, rtol=1e-12)
    np.testing.assert_allclose(thrust_over_weight(np.full(4, params.omega_max), params), 2.25, rtol=1e-12)


def test_a_non_finite_state_draws_the_scene_without_the_vehicle():
    task = HoverTask()
    state = np.full(13, np.nan)
    frame = render_frame(state, np.zeros(4), PRESETS["crazyflie"], task)
    assert frame.shape == (480, 480, 3)
    assert not (frame == HUB_RGB).all(axis=-1).any()
    assert (frame == SKY_RGB).all(axis=-1).mean() > 0.3


def test_camera_rejects_bad_settings():
    with pytest.raises(ValueError, match="at least 16x16"):
        Camera((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), width=8)
    with pytest.raises(ValueError, match="fov_deg"):
        Camera((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), fov_deg=180.0)
    with pytest.raises(ValueError, match="straight up or down"):
        Camera((0.0, 0.0, 3.0), (0.0, 0.0, 0.0))


def test_missing_pillow_gives_an_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(ImportError, match=r"pip install 'quadcopter_env\[replay\]'"):
        render_frame(np.zeros(13), np.zeros(4), PRESETS["crazyflie"], HoverTask())


def test_record_video_writes_an_mp4_of_each_episode(tmp_path):
    """Gymnasium's RecordVideo over render_mode="rgb_array" (the video extra installs moviepy)."""
    pytest.importorskip("moviepy", reason="needs the video extra: pip install 'quadcopter_env[video]'")
    env = gym.wrappers.RecordVideo(
        gym.make("Quadcopter-v0", render_mode="rgb_array", episode_seconds=0.3),
        str(tmp_path / "videos"),
        name_prefix="hover",
    )
    for seed in (0, 1):
        env.reset(seed=seed)
        while not any(env.step(np.zeros(4, dtype=np.float32))[2:4]):
            pass
    env.close()
    videos = sorted(p.name for p in (tmp_path / "videos").glob("*.mp4"))
    assert videos == ["hover-episode-0.mp4", "hover-episode-1.mp4"]  # the default trigger: episodes 0, 1, 8, ...
    assert all((tmp_path / "videos" / name).stat().st_size > 1000 for name in videos)


def test_the_x_airframe_is_drawn_on_its_diagonals_with_m1_front_right():
    plus, x = rotor_positions_C(0.1), rotor_positions_C(0.1, "x")
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), 0.1)
    # M1 front-right, M2 back-right, M3 back-left, M4 front-left: the signs of (c_x, c_y).
    np.testing.assert_array_equal(np.sign(x[:, :2]), [[1, -1], [-1, -1], [-1, 1], [1, 1]])
    assert plus[0, 0] == 0.1 and plus[0, 1] == 0.0  # '+': motor 0 on the front arm
    cf2x = PRESETS["cf2x"]
    frames = {
        layout: render_frame(STATE_LEVEL, np.full(4, float(p.omega_hover)), p, HoverTask())
        for layout, p in (("x", cf2x), ("plus", dataclasses.replace(cf2x, layout="plus")))
    }
    assert not np.array_equal(frames["x"], frames["plus"])
