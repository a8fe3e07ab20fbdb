"""Turn a run folder or a baseline name into a controller: a callable from observations to actions.

A run folder (written by ``python -m agents.train``) holds:

====================  ==============================================================================
file                  content
====================  ==============================================================================
``model.zip``         the SB3 PPO model (``PPO.save``); its policy class, ``agents.hover_policy.HoverPolicy``,
                      is imported on load
``vecnormalize.pkl``  ``VecNormalize`` statistics (``VecNormalize.save``); observations are normalised
                      with them only if training normalised them
``config.yaml``       the resolved training config; its ``env`` mapping holds the env's keyword arguments
====================  ==============================================================================

``agents.train`` also writes ``command.txt``, ``metrics.json`` and ``progress.csv`` there (see its docstring).

Baselines are named: ``lqr`` (designed with instant motors), ``lqr_lag`` (designed with the model's motor lag),
``geometric`` (SE(3) tracking with feed-forward, the motor lag led) and the paper's constant controllers
(``balanced``, ``zero``, ...). Every controller takes a batch of observations ``(n, obs_size)`` and returns
actions ``(n, 4)`` in [-1, 1], one per motor in the order of the model's airframe layout
(:data:`~quadcopter_env.physics.params.MOTOR_ORDER`).

**A run folder is code.** Loading one unpickles ``vecnormalize.pkl`` and ``model.zip`` (SB3's loader), and
unpickling runs whatever its author put there: load only run folders you made or trust (:data:`TRUST_NOTICE`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from quadcopter_env.actuators.motor_speeds import NAME as MOTOR_SPEEDS
from quadcopter_env.layout import Layout
from quadcopter_env.physics.params import MOTOR_ORDER, QuadParams  # MOTOR_ORDER is a fact of the airframe, read here

Controller = Callable[[np.ndarray], np.ndarray]

#: What every command that loads a run folder says in its ``--help`` (and the README): loading runs its code.
TRUST_NOTICE = (
    "A run folder is code: loading it unpickles vecnormalize.pkl and model.zip, which runs whatever its author "
    "put there, as running their script would. Load only run folders you made or trust."
)

#: Each layout as one line says it.
LAYOUT_NAMES: dict[str, str] = {"plus": "'+' layout", "x": "X layout"}


def describe_layout(layout: str) -> str:
    """The layout and its motor order in words, e.g. ``"X layout (motors M1 front-right, ..., M4 front-left)"``."""
    return f"{LAYOUT_NAMES[layout]} (motors {', '.join(MOTOR_ORDER[layout])})"


def env_layout(env_kwargs: Mapping[str, Any]) -> str:
    """The airframe layout (``"plus"`` or ``"x"``) of the model that the env keywords ``env_kwargs`` build."""
    from quadcopter_env.envs.env import EnvSettings

    return str(EnvSettings.from_kwargs(**dict(env_kwargs)).params.layout)


def check_layout(who: str, trained: str, flown: str, where: str, fix: str) -> None:
    """Raise the one-line ``ValueError`` when a controller made for layout ``trained`` would fly ``flown``.

    A policy's four outputs drive the motors of its training airframe; on another layout they drive other
    motors (every episode a crash), so it is refused rather than flown. ``where`` names the env (``"the robust
    suite"``), ``fix`` says what to do.
    """
    if trained != flown:
        raise ValueError(
            f"{who} was trained on the {describe_layout(trained)}, but {where} flies the {describe_layout(flown)}: "
            f"its actions would drive other motors; {fix}"
        )


def read_run_config(run_dir: str | Path) -> dict[str, Any]:
    """The resolved config of a run folder (``config.yaml``); errors name the file."""
    from agents.cli import import_task_modules
    from quadcopter_env.physics.params import read_yaml_mapping

    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run folder: it has no config.yaml")
    config = dict(read_yaml_mapping(path, "training settings"))
    if not isinstance(config.get("env") or {}, dict):
        raise ValueError(f"{path}: 'env' must be a mapping of env keywords, got {config['env']!r}")
    imports = config.get("imports") or []
    if not isinstance(imports, list):
        raise ValueError(f"{path}: 'imports' must be a list of module names, got {imports!r}")
    import_task_modules(imports, f"imports in {path}")  # a task registered from Python, as when it trained
    return config


class PPOController:
    """A trained SB3 policy as a controller: normalises observations as in training, acts deterministically."""

    def __init__(self, run_dir: str | Path, model_file: str = "model.zip") -> None:
        try:
            from stable_baselines3 import PPO
        except ImportError as err:  # pragma: no cover - depends on the installed extras
            raise ImportError(
                "loading a trained policy needs the train extra: pip install 'quadcopter_env[train]'"
            ) from err
        run_dir = Path(run_dir)
        model_path = run_dir / model_file
        if not model_path.is_file():
            raise FileNotFoundError(f"{run_dir} has no {model_file}: train first with python -m agents.train")
        try:
            self.model = PPO.load(model_path, device="cpu")
        except Exception as err:  # a torn or foreign file fails in zipfile, torch or SB3, each in its own way
            raise ValueError(
                f"{model_path} is not a readable SB3 model ({type(err).__name__}: {err}): "
                "train the run again, or restore the file"
            ) from err
        self._obs_mean: np.ndarray | None = None
        stats_path = run_dir / "vecnormalize.pkl"
        if stats_path.is_file():
            import pickle

            try:
                with stats_path.open("rb") as f:
                    vecnorm = pickle.load(f)
                norm_obs = bool(vecnorm.norm_obs)
            except Exception as err:  # unpickling a damaged file can raise almost anything
                raise ValueError(
                    f"{stats_path} is not readable VecNormalize statistics ({type(err).__name__}: {err}): "
                    "train the run again, or restore the file"
                ) from err
            if norm_obs:
                self._obs_mean = vecnorm.obs_rms.mean.astype(np.float32)
                self._obs_std = np.sqrt(vecnorm.obs_rms.var + vecnorm.epsilon).astype(np.float32)
                self._clip_obs = np.float32(vecnorm.clip_obs)

    @property
    def observation_size(self) -> int:
        """Length of the observations the policy takes."""
        return int(self.model.observation_space.shape[0])

    @property
    def obs_normalization(self) -> tuple[np.ndarray, np.ndarray, float] | None:
        """``(mean, std, clip)`` (float32) of the observation normalisation, or None if training had none."""
        if self._obs_mean is None:
            return None
        return self._obs_mean.copy(), self._obs_std.copy(), float(self._clip_obs)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Observations as the policy saw them in training."""
        obs = np.asarray(obs, dtype=np.float32)
        if self._obs_mean is None:
            return obs
        return np.clip((obs - self._obs_mean) / self._obs_std, -self._clip_obs, self._clip_obs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        actions, _ = self.model.predict(self.normalize(obs), deterministic=True)
        return np.clip(actions, -1.0, 1.0)


def baseline_names() -> tuple[str, ...]:
    """Names accepted by :func:`load_controller` besides run folders."""
    from quadcopter_env.control.lqr import CONSTANT_CONTROLLERS

    return ("lqr", "lqr_lag", "geometric", *CONSTANT_CONTROLLERS)


def baseline_controller(
    name: str,
    params: QuadParams,
    observation: str = "euler",
    action_history: int = 0,
    layout: Layout | None = None,
    dt: float = 0.01,
) -> Controller:
    """A baseline for the model ``params`` and the env's observation mode (and appended action count).

    ``lqr``: :class:`~quadcopter_env.control.lqr.LQRController` (designed with instant motors); ``lqr_lag``:
    :class:`~quadcopter_env.control.lqr.LagLQRController` (designed with the model's motor lag, integral
    action); ``geometric``: :class:`~quadcopter_env.control.geometric.GeometricController` (SE(3) tracking with
    feed-forward and the motor lag led), reading the env's observation ``layout`` (default: the default env's)
    at the control period ``dt`` (s); or a constant controller of the paper.
    On a task's observation (``layout`` with the task's blocks, such as the tracking task's velocity error) the
    LQRs read the hover observation's blocks by name (:class:`HoverObservationView`): they regulate to the
    reference position as it moves, without its velocity.
    """
    from quadcopter_env.control.geometric import GeometricController
    from quadcopter_env.control.lqr import CONSTANT_CONTROLLERS, LagLQRController, LQRController, constant_action

    if name == "geometric":
        return GeometricController(params, dt, observation=layout)

    if name in ("lqr", "lqr_lag"):
        design = LQRController if name == "lqr" else LagLQRController
        lqr = design(params, observation=observation, action_history=action_history)
        return lqr if layout is None else HoverObservationView.around(lqr, layout, observation, action_history)
    if name in CONSTANT_CONTROLLERS:
        action = np.asarray(constant_action(name, params), dtype=np.float32)
        return lambda obs: np.broadcast_to(action, (*np.shape(obs)[:-1], 4)).copy()
    raise ValueError(f"unknown baseline {name!r}; known: {', '.join(baseline_names())}, or a run folder")


class HoverObservationView:
    """A controller of the hover observation flying an env whose observation has a task's blocks too: it gets
    the hover observation's blocks (:func:`~quadcopter_env.layout.observation_layout` without a task), read by
    name from the env's observation ``layout``; ``stateful`` and ``reset`` are the controller's.
    """

    def __init__(self, controller: Controller, layout: Layout, hover: Layout) -> None:
        self.controller = controller
        self.columns = np.concatenate([np.arange(layout.size)[layout[block]] for block, _ in hover.blocks])
        self.stateful = bool(getattr(controller, "stateful", False))

    @classmethod
    def around(cls, controller: Controller, layout: Layout, observation: str, action_history: int) -> Controller:
        """``controller`` itself when ``layout`` is the hover observation's, else a view of it."""
        from quadcopter_env.layout import observation_layout

        integral = layout.width("position_error_integral_m_s") > 0
        hover = observation_layout(observation, integral, action_history)
        view = cls(controller, layout, hover)
        return controller if np.array_equal(view.columns, np.arange(layout.size)) else view

    def reset(self, n: int) -> None:
        """Start ``n`` episodes (a stateful controller)."""
        self.controller.reset(n)  # type: ignore[attr-defined]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.controller(np.asarray(obs)[..., self.columns])


def load_controller(source: str | Path, env_kwargs: dict[str, Any] | None = None) -> tuple[Controller, dict[str, Any]]:
    """A controller and the env keywords it was made for, from a run folder or a baseline name.

    For a run folder the env keywords come from its ``config.yaml``, updated with ``env_kwargs``; a ``model``
    among them of another airframe layout than the run's is refused (:func:`check_layout`). For a baseline they
    are ``env_kwargs`` (default: the env's defaults), and the baseline is derived for that env's model.
    """
    from quadcopter_env.envs.env import EnvSettings

    path = Path(source)
    if path.is_dir():
        own = dict(read_run_config(path).get("env") or {})
        kwargs = {**own, **(env_kwargs or {})}
        if "model" in kwargs and kwargs.get("model") != own.get("model"):
            where = f"model={kwargs['model']!r}"
            check_layout(str(source), env_layout(own), env_layout(kwargs), where, "fly it on its own model")
        return PPOController(path), kwargs
    check_source(source)
    kwargs = dict(env_kwargs or {})
    settings = EnvSettings.from_kwargs(**kwargs)
    if settings.actuator != MOTOR_SPEEDS:
        raise ValueError(
            f"baseline {source!r} commands motor speeds, not action={settings.actuator!r}: fly it with "
            f"action={MOTOR_SPEEDS!r} (the default)"
        )
    realism = settings.realism
    controller = baseline_controller(
        str(source),
        settings.params,
        realism.observation,
        realism.action_history,
        layout=settings.observation_layout,
        dt=settings.dt,
    )
    return controller, kwargs


def check_source(source: str | Path) -> None:
    """Raise the one-line error for a source that is neither a run folder nor a baseline name."""
    path, names = Path(source), baseline_names()
    if path.is_dir() or str(source) in names:
        return
    if path.exists():
        raise ValueError(f"{source} is a file, not a run folder (of agents.train) or a baseline ({', '.join(names)})")
    if len(path.parts) > 1 or str(source).startswith("."):
        raise FileNotFoundError(f"no run folder at {source}")
    known = ", ".join(names)
    raise ValueError(f"unknown baseline {str(source)!r} (and no run folder of that name here); known: {known}")
