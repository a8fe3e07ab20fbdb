"""Software drawing of one vehicle for ``render_mode="rgb_array"``: numpy and PIL, no display, no OpenGL; and
the window of ``render_mode="human"`` (:class:`HumanWindow`, pygame), which shows the same frames.

A fixed pinhole camera looks at the target from a corner of the flight volume. The frame shows the ground
grid, the target, the vehicle's shadow, its arms in its own layout (the front arms red), the four rotors
coloured by speed (blue below hover, green at hover, red above) and the thrust axis scaled by thrust over
weight.

The geometry and colour functions here (:func:`rotor_positions_C`, :func:`rotor_colors`,
:func:`thrust_over_weight`) are shared with the Rerun replay, so both pictures of a flight agree.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from quadcopter_env.layout import STATE_SIZE
from quadcopter_env.physics.dynamics import P_N, Q_NC, V_N, state_derivative
from quadcopter_env.physics.params import FRONT_MOTORS, MOTOR_ORDER, QuadParams
from quadcopter_env.physics.rotations import rotmat_from_quat
from quadcopter_env.registration import task_scene
from quadcopter_env.tasks.scene import Scene

#: The rotors in action order on each airframe layout, and those on the front arms (drawn red): the airframe's
#: :data:`~quadcopter_env.physics.params.MOTOR_ORDER` and :data:`~quadcopter_env.physics.params.FRONT_MOTORS`.
LAYOUT_ROTORS, FRONT_ROTORS = MOTOR_ORDER, FRONT_MOTORS

# Colours (RGB) of the drawing.
SKY_RGB = (228, 236, 244)
GROUND_LINE_RGB = (170, 180, 190)
TARGET_RGB = (20, 150, 60)
SHADOW_RGB = (150, 158, 168)
ARM_RGB = (60, 60, 70)
FRONT_ARM_RGB = (210, 40, 40)
HUB_RGB = (30, 30, 36)
THRUST_RGB = (230, 140, 20)
_SLOW_RGB = np.array([40.0, 90.0, 230.0])
_HOVER_RGB = np.array([40.0, 190.0, 80.0])
_FAST_RGB = np.array([230.0, 40.0, 40.0])

#: The drawn arm is at least this fraction of the flight volume's half width, so a 4 cm Crazyflie stays
#: visible in a 4 m wide view (the Rerun replay draws true size; there one can zoom).
MIN_DRAWN_ARM_FRACTION = 0.06


def rotor_positions_C(arm_length: float, layout: str = "plus") -> np.ndarray:
    """Rotor centres (m, frame C) in action order (:data:`LAYOUT_ROTORS`): ``+-L`` on ``c_x`` and ``c_y`` for
    ``"plus"``; for ``"x"`` the diagonals, ``L / sqrt(2)`` off both axes."""
    L = float(arm_length)
    if layout == "x":
        d = L * math.sqrt(0.5)
        return np.array([[d, -d, 0.0], [-d, -d, 0.0], [-d, d, 0.0], [d, d, 0.0]])
    return np.array([[L, 0.0, 0.0], [0.0, L, 0.0], [-L, 0.0, 0.0], [0.0, -L, 0.0]])


def thrust_over_weight(omega_rad_s: np.ndarray, params: QuadParams) -> np.ndarray:
    """Total thrust over weight ``T / (m g)`` of motor speeds ``(..., 4)`` (rad/s); 1 at hover.

    Read off :func:`~quadcopter_env.physics.dynamics.state_derivative` of a level vehicle (its vertical
    acceleration is ``T/m - g``), so the thrust formula exists only in the dynamics.
    """
    omega = np.asarray(omega_rad_s, dtype=np.float64)
    level = np.zeros((*omega.shape[:-1], STATE_SIZE))
    level[..., Q_NC.start] = 1.0  # q_NC = [1, 0, 0, 0]
    az = state_derivative(level, omega, params)[..., V_N][..., 2]
    return (az + params.g) / params.g


def rotor_colors(omega_rad_s: np.ndarray, params: QuadParams) -> np.ndarray:
    """RGB ``uint8`` colour ``(..., 3)`` of each motor speed: blue at ``omega_min``, green at hover, red at max."""
    omega = np.asarray(omega_rad_s, dtype=np.float64)
    lo, hover, hi = float(params.omega_min), float(params.omega_hover), float(params.omega_max)
    below = np.clip((omega - lo) / max(hover - lo, 1e-12), 0.0, 1.0)[..., None]
    above = np.clip((omega - hover) / max(hi - hover, 1e-12), 0.0, 1.0)[..., None]
    rgb = np.where(omega[..., None] <= hover, _SLOW_RGB + below * (_HOVER_RGB - _SLOW_RGB), _HOVER_RGB)
    rgb = rgb + above * (_FAST_RGB - _HOVER_RGB)
    return np.round(rgb).astype(np.uint8)


@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera in frame N: ``eye_N`` looks at ``look_at_N`` with ``n_z`` up in the image.

    Attributes:
        eye_N: camera position (m, N).
        look_at_N: point at the image centre (m, N).
        width, height: image size (pixels).
        fov_deg: vertical field of view (degrees).
    """

    eye_N: tuple[float, float, float]
    look_at_N: tuple[float, float, float]
    width: int = 480
    height: int = 480
    fov_deg: float = 45.0

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(f"Camera image must be at least 16x16 pixels, got {self.width}x{self.height}")
        if not 1.0 < self.fov_deg < 170.0:
            raise ValueError(f"Camera fov_deg must lie in (1, 170) degrees, got {self.fov_deg!r}")
        forward = np.subtract(self.look_at_N, self.eye_N)
        if np.linalg.norm(forward) == 0 or np.linalg.norm(np.cross(forward, (0.0, 0.0, 1.0))) < 1e-9:
            raise ValueError("Camera must look at a point other than its eye and not straight up or down")

    @classmethod
    def for_task(cls, task: Any, width: int = 480, height: int = 480) -> Camera:
        """A view of the target's surroundings (about half the flight volume) from the front right, a little above."""
        scene = task_scene(task)
        hw, t = scene.size_m, scene.centre_N
        eye = (t[0] + 0.85 * hw, t[1] - 1.1 * hw, t[2] + 0.45 * hw)
        look = (t[0], t[1], t[2] - 0.15 * hw)
        return cls(eye_N=eye, look_at_N=look, width=width, height=height)

    def _axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        forward = np.subtract(self.look_at_N, self.eye_N).astype(np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, (0.0, 0.0, 1.0))
        right /= np.linalg.norm(right)
        return right, np.cross(right, forward), forward

    def project(self, points_N: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates ``(..., 2)`` (x right, y down) and depth ``(...,)`` (m) of points in N."""
        right, up, forward = self._axes()
        rel = np.asarray(points_N, dtype=np.float64) - np.asarray(self.eye_N)
        depth = rel @ forward
        focal = 0.5 * self.height / math.tan(math.radians(self.fov_deg) / 2.0)
        safe = np.where(depth > 1e-6, depth, np.nan)
        u = 0.5 * self.width + focal * (rel @ right) / safe
        v = 0.5 * self.height - focal * (rel @ up) / safe
        return np.stack([u, v], axis=-1), depth


def render_frame(
    state: np.ndarray,
    motor_speeds_rad_s: np.ndarray,
    params: QuadParams,
    task: Any,
    camera: Camera | None = None,
) -> np.ndarray:
    """Draw one vehicle: an ``(height, width, 3)`` ``uint8`` RGB frame.

    Args:
        state: the 13-value state ``p_N, v_N, q_NC, w_C``.
        motor_speeds_rad_s: the four applied motor speeds (rad/s), in action order (:data:`LAYOUT_ROTORS`).
        params: the model (arm length and motor range).
        task: the task (target, ground height, flight volume).
        camera: the view; default :meth:`Camera.for_task`.
    """
    try:
        from PIL import Image, ImageDraw
    except ImportError as err:
        raise ImportError("rgb_array rendering needs Pillow: pip install 'quadcopter_env[replay]' (or pillow)") from err

    camera = camera or Camera.for_task(task)
    image = Image.new("RGB", (camera.width, camera.height), SKY_RGB)
    draw = ImageDraw.Draw(image)
    scene = task_scene(task)
    hw = scene.half_width_m
    _draw_ground(draw, camera, scene)
    _draw_target(draw, camera, scene.centre_N, 0.05 * scene.size_m)

    x = np.asarray(state, dtype=np.float64)
    if not np.all(np.isfinite(x)):
        return np.asarray(image)
    p_N, R_NC = x[P_N], rotmat_from_quat(x[Q_NC])
    arm_m = max(float(params.arm_length), MIN_DRAWN_ARM_FRACTION * float(np.max(hw)))
    rotors_N = p_N + rotor_positions_C(arm_m, params.layout) @ R_NC.T
    shadow = np.array([p_N[0], p_N[1], scene.ground_z_m])
    _draw_disc(draw, camera, shadow, np.eye(3), arm_m, SHADOW_RGB, None)
    _draw_line(draw, camera, shadow, p_N, SHADOW_RGB, 1)

    # Painter's order: parts further from the camera first.
    parts: list[tuple[float, object]] = []
    colors = rotor_colors(motor_speeds_rad_s, params)
    for j in range(4):
        arm_rgb = FRONT_ARM_RGB if j in FRONT_ROTORS[params.layout] else ARM_RGB
        mid = 0.5 * (p_N + rotors_N[j])
        parts.append((_depth(camera, mid), lambda j=j, c=arm_rgb: _draw_line(draw, camera, p_N, rotors_N[j], c, 4)))
        rgb = tuple(int(v) for v in colors[j])
        parts.append(
            (
                _depth(camera, rotors_N[j]),
                lambda j=j, c=rgb: _draw_disc(draw, camera, rotors_N[j], R_NC, 0.45 * arm_m, c, ARM_RGB),
            )
        )
    tip = p_N + R_NC[:, 2] * arm_m * float(thrust_over_weight(motor_speeds_rad_s, params))
    parts.append((_depth(camera, tip), lambda: _draw_line(draw, camera, p_N, tip, THRUST_RGB, 3)))
    for _, paint in sorted(parts, key=lambda item: -item[0]):
        paint()
    # The hub goes last: it sits where the arms and the thrust axis meet.
    _draw_disc(draw, camera, p_N, R_NC, 0.25 * arm_m, HUB_RGB, None)
    return np.asarray(image)


def _depth(camera: Camera, point_N: np.ndarray) -> float:
    return float(camera.project(point_N)[1])


def _pixels(camera: Camera, points_N: np.ndarray) -> list[tuple[float, float]] | None:
    uv, depth = camera.project(points_N)
    if np.any(depth <= 1e-6) or not np.all(np.isfinite(uv)):
        return None
    return [(float(u), float(v)) for u, v in np.atleast_2d(uv)]


def _draw_line(draw, camera: Camera, a_N: np.ndarray, b_N: np.ndarray, rgb: tuple, width: int) -> None:
    pts = _pixels(camera, np.stack([a_N, b_N]))
    if pts is not None:
        draw.line(pts, fill=rgb, width=width)


def _draw_disc(draw, camera: Camera, centre_N, R_NC, radius_m: float, rgb: tuple, outline: tuple | None) -> None:
    """A disc of ``radius_m`` in the body's ``c_x``-``c_y`` plane, drawn as a projected polygon."""
    angle = np.linspace(0.0, 2.0 * math.pi, 24, endpoint=False)
    circle_C = radius_m * np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=-1)
    pts = _pixels(camera, np.asarray(centre_N) + circle_C @ np.asarray(R_NC).T)
    if pts is not None:
        draw.polygon(pts, fill=rgb, outline=outline)


def _draw_ground(draw, camera: Camera, scene: Scene) -> None:
    """Grid lines on the ground plane under the flight volume, every quarter of its half width."""
    t, z, hw = scene.centre_N, scene.ground_z_m, scene.half_width_m
    for k in np.linspace(-1.0, 1.0, 9):
        x_line = np.array([[t[0] + k * hw[0], t[1] - hw[1], z], [t[0] + k * hw[0], t[1] + hw[1], z]])
        y_line = np.array([[t[0] - hw[0], t[1] + k * hw[1], z], [t[0] + hw[0], t[1] + k * hw[1], z]])
        for line in (x_line, y_line):
            _draw_line(draw, camera, line[0], line[1], GROUND_LINE_RGB, 1)


def _draw_target(draw, camera: Camera, target_N: np.ndarray, size_m: float) -> None:
    for axis in np.eye(3):
        _draw_line(draw, camera, target_N - size_m * axis, target_N + size_m * axis, TARGET_RGB, 2)


class HumanWindow:
    """A pygame window that shows frames at ``fps`` (``render_mode="human"``); opened by the first frame.

    Made at construction, so that a missing pygame is one clear error before anything runs.
    """

    def __init__(self, fps: float) -> None:
        try:
            import pygame
        except ImportError:
            raise ValueError(
                'render_mode="human" opens a window with pygame, which is not installed: '
                "pip install 'quadcopter_env[human]', or use render_mode=\"rgb_array\" for frames without a window"
            ) from None
        self._pygame, self.fps = pygame, float(fps)
        self._screen: Any = None
        self._clock: Any = None

    def show(self, frame: np.ndarray) -> None:
        """Draw an ``(H, W, 3)`` uint8 frame, then wait for the frame's slot at ``fps``."""
        pygame = self._pygame
        if self._screen is None:
            pygame.init()
            pygame.display.set_caption("Quadcopter-v0")
            self._screen = pygame.display.set_mode((frame.shape[1], frame.shape[0]))
            self._clock = pygame.time.Clock()
        self._screen.blit(pygame.surfarray.make_surface(np.swapaxes(frame, 0, 1)), (0, 0))
        pygame.event.pump()
        pygame.display.flip()
        self._clock.tick(self.fps)

    def close(self) -> None:
        if self._screen is not None:
            self._pygame.display.quit()
            self._pygame.quit()
            self._screen = None
