"""The simulation both ``Quadcopter-v0`` envs run: one :class:`SimulationCore` of N vehicles under one settings.

The single env (:mod:`quadcopter_env.envs.env`) is a core of one vehicle, the vector env
(:mod:`quadcopter_env.envs.vector_env`) one of N; each env is the Gymnasium face over its core: its spaces, its
argument checks, its autoreset and its info dicts. The core owns what both simulate with:

====================================  ==========================================================================
attribute                             holds
====================================  ==========================================================================
``settings``                          the env's :class:`~quadcopter_env.engine.settings.EnvSettings`
``kernels``                           the compiled kernels of the settings' task and actuator
                                      (:func:`~quadcopter_env.engine.simulator.compose`)
``constants``, ``max_steps``          the constants row (``C_*``) and the step budget it holds
``nominal``                           ``(N, C)`` the nominal model of each vehicle (packed ``QuadParams``)
``vehicle``                           ``(N, W)`` vehicle rows (``V_*``): each episode's model, motors, step count
``x``                                 ``(N, 13)`` true states ``p_N, v_N, q_NC, w_C``
``task_states``                       ``(N, S)`` the task's per-vehicle states: a view of ``vehicle``
``generators``                        the generator each vehicle draws from (kept alive: the kernels hold the
                                      address of its state)
``next_double``, ``rng_states``       their C interface, as the kernels take it (:mod:`quadcopter_env.sim.draws`)
``step_entries``                      the step kernel's machine code by the actions' dtype
                                      (:func:`~quadcopter_env.engine.simulator.compiled_entry`)
``info_columns``                      the vehicle-row columns the realism options (and the actuator's, such as
                                      the battery's voltage) report in the infos
====================================  ==========================================================================

The rows are updated in place and never replaced, so an env binds those its step passes to attributes of its
own once: a step looks nothing up through the core. Pickling keeps the settings, rows and generators; the
kernels, their machine code and the C addresses belong to one process, so unpickling composes and binds them
again.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Any

import gymnasium as gym
import numpy as np

from quadcopter_env.engine.settings import EnvSettings, _not_real
from quadcopter_env.engine.simulator import compiled_entry, compose, next_double_address
from quadcopter_env.layout import C_MAX_STEPS, P_IXX, P_IYY, P_IZZ, STATE_SIZE, V_TASK
from quadcopter_env.physics.params import COLUMNS, FIELDS, QuadParams
from quadcopter_env.sim.realism import V_DIST, RealismSettings
from quadcopter_env.tasks.hover import REWARD_TERMS

#: The keys of a step's info after the reward terms, in order.
STEP_INFO_KEYS = ("state", "motor_speeds_rad_s", "termination")


def reward_keys(terms: tuple[str, ...]) -> tuple[str, ...]:
    """The info keys of a task's reward terms, ``reward_<term>``, in the task's order."""
    return tuple(f"reward_{term}" for term in terms)


#: The keys of the hover task's step info, in order.
HOVER_INFO_KEYS = (*reward_keys(REWARD_TERMS), *STEP_INFO_KEYS)


class SimulationCore:
    """The settings, rows, generators and compiled kernels of ``num_vehicles`` vehicles (module docstring).

    ``max_steps`` is the episode's step budget, which the step kernels compare each vehicle's step count with.
    """

    def __init__(self, settings: EnvSettings, num_vehicles: int, max_steps: int) -> None:
        s, n = settings, num_vehicles
        self.settings = s
        self.num_vehicles = n
        self.kernels = compose(s.task_component, s.actuator_component)
        self.constants = s.constants(max_steps)
        self.max_steps = max_steps
        self.nominal = s.params.as_array(n)
        self.vehicle = s.vehicle_rows(n)
        self.x = np.zeros((n, STATE_SIZE))
        self.obs_size = s.obs_size
        self.generators: list[np.random.Generator | None] = [None] * n
        self.rng_states = np.zeros(n, dtype=np.uintp)
        self.next_double: int | None = None  # one draw function for all: the vector env's generators are all PCG64
        self.step_entries: dict[np.dtype, Any] = {}
        self.info_columns = realism_info_columns(s.realism) + actuator_info_columns(s)

    @property
    def task_states(self) -> np.ndarray:
        """``(N, S)`` the task's per-vehicle states: a view of the columns of :attr:`vehicle` (written in place)."""
        return self.vehicle[:, V_TASK : V_TASK + self.settings.task_component.STATE_SIZE]

    def set_max_steps(self, steps: int) -> None:
        """The episode's step budget, which the step kernels compare each vehicle's step count with."""
        self.max_steps = steps
        self.constants[C_MAX_STEPS] = steps

    # ------------------------------------------------------------------------------------------------
    # Generators

    def bind(self, i: int, generator: np.random.Generator) -> bool:
        """Make vehicle ``i`` draw from ``generator`` (through its bit generator's C interface); return whether
        the address of the draw function changed, which arguments built with :attr:`next_double` then miss.

        The generator vehicle ``i`` draws from already is left as it is.
        """
        bound = self.generators[i]
        if bound is not None and bound.bit_generator is generator.bit_generator and self.next_double is not None:
            return False
        return self._point(i, generator)

    def _point(self, i: int, generator: np.random.Generator) -> bool:
        self.generators[i] = generator
        bit_generator = generator.bit_generator
        self.rng_states[i] = bit_generator.ctypes.state_address
        address = next_double_address(bit_generator)
        changed, self.next_double = address != self.next_double, address
        return changed

    # ------------------------------------------------------------------------------------------------
    # Machine code

    def step_entry(self, kernel: Any, action: np.ndarray, *args: Any) -> Any:
        """The machine code of the step ``kernel`` for actions of ``action``'s shape and dtype, any strides,
        and the other arguments of the types of ``args`` (:func:`~quadcopter_env.engine.simulator.compiled_entry`);
        resolved once per dtype, then kept in :attr:`step_entries`."""
        entry = self.step_entries.get(action.dtype)
        if entry is None:
            # Typed for any strides and writeable: one entry serves views and read-only actions too (read only).
            example = any_strides_example(action.shape, action.dtype)
            entry = self.step_entries[action.dtype] = compiled_entry(kernel, example, *args)
        return entry

    # ------------------------------------------------------------------------------------------------
    # Parameters

    @property
    def params(self) -> QuadParams:
        """The model's nominal parameters (fields are scalars, or ``(N,)`` arrays for per-vehicle values)."""
        return self.settings.params

    def episode_params(self, vehicle: int | None = None) -> QuadParams:
        """The parameters of the current episode of vehicle ``vehicle`` (scalars: the nominal ones, or those
        ``randomize`` drew), or with None of every vehicle (``(N,)`` arrays if ``randomize`` drew them, else
        the nominal parameters; the inertia is vehicle 0's)."""
        if vehicle is not None:
            return params_from_row(self.vehicle[vehicle], self.params)
        rows = self.vehicle[:, : len(COLUMNS)]
        fields = {name: rows[:, j].copy() for j, name in enumerate(FIELDS)}
        one = params_from_row(rows[0], self.params)
        return dataclasses.replace(one, **fields) if self.settings.realism.randomize is not None else self.params

    # ------------------------------------------------------------------------------------------------
    # Pickling

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # This process's: the dispatchers, their machine code and the C addresses (bound again on unpickling).
        state.update(kernels=None, step_entries={}, next_double=None, rng_states=None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self.kernels = compose(self.settings.task_component, self.settings.actuator_component)
        self.rng_states = np.zeros(self.num_vehicles, dtype=np.uintp)
        for i, generator in enumerate(self.generators):
            if generator is not None:
                self._point(i, generator)


def realism_info_columns(realism: RealismSettings) -> tuple[tuple[str, slice], ...]:
    """The info keys of the realism options that report one, each with its columns of the vehicle row:
    ``disturbance`` (force N, frame N; torque N m, frame C) and ``episode_params`` (the drawn model)."""
    columns = []
    if realism.disturbance is not None:
        columns.append(("disturbance", slice(V_DIST, V_DIST + 6)))
    if realism.randomize is not None:
        columns.append(("episode_params", slice(0, len(COLUMNS))))
    return tuple(columns)


def actuator_info_columns(settings: EnvSettings) -> tuple[tuple[str, slice], ...]:
    """The info keys of the actuator's state blocks that its options report (its ``info_blocks(realism)``, each
    a block of its ``STATE`` named as the key), with their columns of the vehicle row."""
    actuator = settings.actuator_component
    blocks = getattr(actuator, "info_blocks", None)
    if blocks is None:
        return ()
    start = V_TASK + settings.task_component.STATE_SIZE
    state = actuator.STATE
    return tuple((b, slice(start + state[b].start, start + state[b].stop)) for b in blocks(settings.realism))


def params_from_row(row: np.ndarray, nominal: QuadParams) -> QuadParams:
    """The :class:`QuadParams` of one packed row (``COLUMNS``), layout, PWM curve and battery from ``nominal``."""
    fields = {name: float(row[j]) for j, name in enumerate(FIELDS)}
    inertia = None if row[P_IXX] == 0.0 else (float(row[P_IXX]), float(row[P_IYY]), float(row[P_IZZ]))
    return QuadParams(
        **fields,
        layout=nominal.layout,
        inertia=inertia,
        pwm_curve=nominal.pwm_curve,
        battery=nominal.battery,
        source=nominal.source,
    )


# ----------------------------------------------------------------------------------------------------
# What both faces check the same way.


def budget_spec(doc: str) -> property:
    """The envs' ``spec`` property, with docstring ``doc``: ``gym.make`` or ``gym.make_vec`` sets it, and it
    keeps it with ``max_episode_steps`` the env's ``_spec_budget(spec, frame)`` (``frame``: the caller's, the
    one that set it)."""

    def get(env: Any) -> gym.envs.registration.EnvSpec | None:
        return getattr(env, "_spec", None)  # None until gym.make sets it, also during __init__

    def put(env: Any, spec: gym.envs.registration.EnvSpec | None) -> None:
        if spec is not None:
            budget = env._spec_budget(spec, sys._getframe(1))
            if spec.max_episode_steps != budget:
                spec = dataclasses.replace(spec, max_episode_steps=budget)
        env._spec = spec

    return property(get, put, doc=doc)


def check_render_mode(render_mode: str | None, render_modes: list[str]) -> None:
    """Refuse a ``render_mode`` that is neither None nor one of ``render_modes``."""
    if render_mode is not None and render_mode not in render_modes:
        raise ValueError(f"render_mode must be one of {render_modes} or None, got {render_mode!r}")


def check_action_shape(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The action as an array of ``shape``, or a ``ValueError`` saying what is wrong with it."""
    try:
        if _not_real(action):
            raise ValueError(f"action must be real numbers (not bool, complex or text), got {action!r}")
        array = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as err:
        message = str(err) if str(err).startswith("action must") else f"action must be numbers of shape {shape}"
        raise ValueError(message if "got" in message else f"{message}, got {action!r}") from err
    if array.shape != shape:
        raise ValueError(f"action must have shape {shape} (front, left, back, right), got shape {array.shape}")
    return array


def kernel_action(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``action`` itself if it is a float32 or float64 array of ``shape`` (any strides: the compiled steps read
    it as it is and never write it), else a new float64 array of it, or a ``ValueError`` saying why not."""
    if type(action) is np.ndarray and action.shape == shape and (action.dtype == _F32 or action.dtype == _F64):
        return action
    return check_action_shape(action, shape)


def any_strides_example(shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """An array of ``shape`` and ``dtype`` that Numba types with any layout (``A``), to compile a step for."""
    return np.empty((*shape[:-1], 2 * shape[-1]), dtype=dtype)[..., ::2]


_F32, _F64 = np.dtype(np.float32), np.dtype(np.float64)
