"""``Quadcopter-v0`` as a native Gymnasium vector env: N vehicles stepped by one compiled kernel."""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import time
import types
from collections.abc import Sequence
from pathlib import Path
from typing import Any, ClassVar, NamedTuple

import gymnasium as gym
import numba
import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from quadcopter_env.engine.core import (
    HOVER_INFO_KEYS,
    SimulationCore,
    budget_spec,
    check_action_shape,
    check_render_mode,
    kernel_action,
    reward_keys,
)
from quadcopter_env.engine.settings import EnvSettings
from quadcopter_env.engine.simulator import (
    VectorFinal,
    VectorModel,
    VectorState,
    VectorStepOut,
    observe_kernel,
    vector_step_kernel,
    vector_step_kernel_parallel,
)
from quadcopter_env.envs.env import observation_space
from quadcopter_env.layout import V_STEPS
from quadcopter_env.physics.params import FIELDS, QuadParams
from quadcopter_env.registration import task_scene
from quadcopter_env.sim.realism import V_MOTOR
from quadcopter_env.tasks.hover import REWARD_TERMS


class VectorStep(NamedTuple):
    """Everything one :meth:`QuadcopterVectorEnv.step_arrays` call returns, in new arrays."""

    out: VectorStepOut  #: results of every sub-env (after an autoreset: the new episode's start)
    final_rows: np.ndarray  #: (k,) int indices of the sub-envs whose episode ended and was reset this step
    final: VectorFinal  #: (k, ...) how those episodes ended, row r for sub-env final_rows[r]


_AUTORESET_MODES = (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED)


class QuadcopterVectorEnv(gym.vector.VectorEnv):
    """
    ``Quadcopter-v0`` for ``num_envs`` vehicles at once: ``gym.make_vec("Quadcopter-v0", num_envs=N)``.

    Sub-env ``i`` behaves exactly like ``gym.make("Quadcopter-v0", ...)`` reset with seed ``seed + i``: the
    same model, task, observations, rewards, episode ends and start states, bit for bit (the tests step both
    side by side). See :class:`~quadcopter_env.envs.env.QuadcopterEnv` for the spaces, rewards and keywords; every
    keyword of the single env is accepted here and applies to all sub-envs. One compiled kernel
    (:mod:`quadcopter_env.engine.simulator`) steps all vehicles, counts their steps and resets ended episodes; no
    Python loop runs over vehicles in :meth:`step`.

    ## Spaces

    ``single_observation_space`` is ``Box(float32, (12,))`` (other sizes with the realism observation keywords),
    ``single_action_space`` ``Box(-1, 1, (ACTION_SIZE,), float32)`` (the actuator's ``ACTION_SIZE``, 4 for every
    shipped one); ``observation_space`` and ``action_space`` batch them to ``(N, 12)`` and ``(N, ACTION_SIZE)``.
    ``step`` takes actions of shape ``(N, ACTION_SIZE)``; a wrong shape or a NaN/inf raises ``ValueError`` (naming the
    sub-env) before any vehicle moves.

    ## Autoreset

    ``metadata["autoreset_mode"]`` is ``AutoresetMode.NEXT_STEP`` by default, Gymnasium's default (so its
    vector wrappers, such as ``NormalizeObservation``, work): the step that ends an episode returns its last
    observation, and the sub-env is reset on the next ``step``, which ignores its action and returns reward 0.

    With ``autoreset_mode=AutoresetMode.SAME_STEP`` (what SB3 needs; :mod:`quadcopter_env.envs.sb3` asks for it)
    an episode that ends is reset within the same ``step``, which returns the new episode's first
    observation, the final step's reward, ``terminated``/``truncated`` of the final step, and in
    ``infos["final_obs"]`` (an object array: the ``(12,)`` observation for ended sub-envs, None elsewhere,
    mask ``"_final_obs"``) and ``infos["final_info"]`` (dict of arrays, mask ``"_final_info"``) how it ended.

    With ``AutoresetMode.DISABLED`` nothing is reset by ``step``: reset ended sub-envs with
    ``reset(options={"reset_mask": mask})``. A sub-env stepped past its end goes on from its last state
    (and reports ``truncated`` on every further step once its budget is spent).

    ## Infos

    Gymnasium's dict of arrays, each key with a boolean mask ``"_<key>"``: ``reward_<term>`` ``(N,)`` for
    each reward term, ``state`` ``(N, 13)`` (true states ``p_N, v_N, q_NC, w_C``), ``motor_speeds_rad_s``
    ``(N, 4)``, ``termination`` ``(N,)`` (reason, ``""`` while flying). After an autoreset these rows
    describe the new episode, as the single env's ``reset`` info does. Every call returns new arrays, but
    for read-only ones: the masks of one call are one array shared by its keys (the all-True mask one array
    shared by every step), and ``termination`` of a step that reports no reason (all ``""``: nothing ended,
    or same-step autoreset) one array shared by such steps.

    ## Seeding

    ``reset(seed=s)`` seeds sub-env ``i`` with ``s + i``; a list gives one seed (or None) per sub-env. Each
    sub-env draws its start states from its own ``np.random.Generator`` (``np_random`` is the tuple of them),
    so the vector env equals N single envs seeded alike, through every autoreset.

    ## Arguments (besides the single env's)

    | Keyword           | Default     | Meaning                                                                |
    |-------------------|-------------|------------------------------------------------------------------------|
    | num_envs          | 1           | number of vehicles N                                                   |
    | model             | "crazyflie" | as the single env; ``QuadParams`` fields may be ``(N,)`` arrays        |
    | autoreset_mode    | NEXT_STEP   | ``AutoresetMode`` ``NEXT_STEP``, ``SAME_STEP``, ``DISABLED`` (or values) |
    | max_episode_steps | None        | episode length in steps, in place of ``episode_seconds``'s             |
    | parallel          | False       | spread the vehicles over Numba's threads (same results bit for bit)    |

    Per-vehicle parameter arrays give each vehicle its own model (domain randomisation as a broadcast).
    ``max_episode_steps=K`` (``gym.make_vec("Quadcopter-v0", num_envs=N, max_episode_steps=K)``) makes every
    episode K steps long, shorter or longer than ``episode_seconds * control_hz``; ``spec.max_episode_steps``
    shows the budget in use.

    ``parallel=True`` considers Numba's threads only when each gets at least
    :data:`PARALLEL_MIN_VEHICLES_PER_THREAD` vehicles (decided at construction, from
    ``numba.get_num_threads()``); smaller batches step on one thread, where waking the others costs more than
    it saves. Larger ones step with the serial or the threaded kernel, whichever measured faster lately
    (:class:`FasterKernel`), so that on a machine whose cores are busy they are not slower than serial.
    Numba's default OpenMP threads spin while they wait, which on a shared machine made ``parallel=True`` up
    to 100 times slower than serial; so, unless ``OMP_WAIT_POLICY`` or a Numba threading layer was chosen and
    if Numba's threads have not started yet, the first parallel env sets ``OMP_WAIT_POLICY=passive`` (or,
    when an OpenMP runtime is loaded already, as after ``import torch``, puts Numba's workqueue layer before
    OpenMP). Exporting ``OMP_WAIT_POLICY=passive`` before Python starts works in every case.

    The realism keywords (``disturbance``, ``observation``, ``action_history``, ``position_error_integral``,
    ``position_error_integral_radius_m``, ``observation_noise``, ``observation_delay_steps``, ``randomize``,
    ``imu``) apply to every sub-env; each sub-env draws its disturbance, noise and parameters from its own
    generator inside the step kernel, so it still equals the single env seeded ``seed + i``. ``infos`` then also
    hold ``disturbance`` ``(N, 6)`` and ``episode_params`` ``(N, C)`` (``final_info`` does not: after an
    autoreset they describe the new episode).

    ``reset(options=...)`` takes the single env's options (applied to every reset sub-env) and
    ``reset_mask``, a ``(N,)`` bool array choosing which sub-envs to reset.
    """

    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"],
        "render_fps": 100,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        parallel: bool = False,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        self.num_envs = n = int(num_envs)
        self.settings = s = EnvSettings.from_kwargs(**kwargs)
        s.realism.check_params(s.params)
        check_render_mode(render_mode, self.metadata["render_modes"])
        self.render_mode = render_mode
        self.autoreset_mode = _autoreset_mode(autoreset_mode)
        self.max_episode_steps = _step_budget(max_episode_steps, s.max_steps)
        if not isinstance(parallel, (bool, np.bool_)):
            raise ValueError(f"parallel must be True or False, got {parallel!r}")
        self.parallel = bool(parallel)
        _check_num_vehicles(s, n)
        self._core = SimulationCore(s, n, self.max_episode_steps)
        # parallel=True and a batch large enough: choose between the two kernels while stepping.
        pair = (self._core.kernels.vector_step, self._core.kernels.vector_step_parallel)
        self._kernels = FasterKernel(kernels=pair) if _threads_pay(n, self.parallel) else None
        self.metadata = {**self.metadata, "render_fps": s.control_hz, "autoreset_mode": self.autoreset_mode}

        self.single_observation_space = observation_space(s.realism, s.task_observation)
        action_size = s.actuator_component.ACTION_SIZE
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(action_size,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, n)
        self.action_space = batch_space(self.single_action_space, n)

        self._bind_core()
        self._action = np.zeros((n, action_size))
        self._action_shape = (n, action_size)
        self._obs_size = s.obs_size
        self._bind_task()
        self._final = _final_buffers(n, s.obs_size, self._num_terms)  # written by the kernel only for episodes that end
        # The last observation of every sub-env (a reset returns it for the sub-envs it does not reset).
        self._last_obs = np.zeros((n, s.obs_size), dtype=np.float32)
        if not s.realism.any:
            observe_kernel(self._state.x, np.tile(task_scene(s.task).centre_N, (n, 1)), self._last_obs)
        self._last_omega = np.zeros((n, 4))  # motor speeds of the last step or reset, for render()
        self._reset_first = np.zeros(n, dtype=bool)  # next-step autoreset: ended on the previous step
        self._started = np.zeros(n, dtype=bool)  # reset at least once
        self._all_started = False
        self._same_step = self.autoreset_mode == AutoresetMode.SAME_STEP
        self._ended_rows = np.zeros(n, dtype=np.int64)  # written by the kernel: the sub-envs whose episode ended
        self._ended_mask = np.zeros(n, dtype=bool)  # the same as a mask (each step of step_arrays)
        # Bound on the first step: the kernel's leading arguments (per process: the generators' C interface).
        self._kernel_inputs: tuple[Any, ...] = ()
        self._unwritten_final: VectorFinal | None = None  # same-step finals of a step on which nothing ended
        self._no_final = VectorFinal(*(_read_only(b[:0].copy()) for b in self._final))
        self._everyone = _read_only_ones(n)  # the mask of the infos every sub-env reports
        self._flying = _flying(n)  # read-only: the termination reasons of a step on which nothing ended
        self._out_shapes = _out_shapes(n, s.obs_size, self._num_terms)
        self._seeds: list[int | None] = [None] * n
        self._spec: gym.envs.registration.EnvSpec | None = None

    def _bind_core(self) -> None:
        """The core's rows as the kernels take them, as attributes of the env (one lookup each per step)."""
        core = self._core
        self._model = VectorModel(params=core.nominal, constants=core.constants)
        self._state = VectorState(x=core.x, vehicle=core.vehicle)
        self._serial_kernels = core.step_entries  # the serial kernel's machine code by the actions' dtype
        self._info_columns = core.info_columns

    spec = budget_spec(
        "The spec ``gym.make_vec`` made this env from, with ``max_episode_steps`` the step budget in use."
    )

    def _spec_budget(self, spec: gym.envs.registration.EnvSpec, frame: types.FrameType) -> int:
        """The step budget in use: ``max_episode_steps`` of the constructor (``make_vec`` passes its own)."""
        return self.max_episode_steps

    # ------------------------------------------------------------------------------------------------
    # Properties

    @property
    def params(self) -> QuadParams:
        """The model's parameters (fields are scalars, or ``(N,)`` arrays for per-vehicle values)."""
        return self._core.params

    @property
    def episode_params(self) -> QuadParams:
        """The parameters of the current episodes, ``(N,)`` arrays: nominal, or those ``randomize`` drew.

        ``QuadParams.inertia`` holds one vehicle's values, so with a randomised inertia scale it is sub-env 0's;
        every sub-env's inertia is in the ``inertia_*`` columns of ``infos["episode_params"]``.
        """
        return self._core.episode_params()

    @property
    def states(self) -> np.ndarray:
        """A copy of the true states ``(N, 13)``: ``p_N, v_N, q_NC, w_C`` (float64)."""
        return self._state.x.copy()

    @property
    def task_states(self) -> np.ndarray:
        """A copy of the task's per-vehicle states ``(N, S)``: each reference now (position first, m, N), then
        the episode's draws (the task's ``STATE`` layout)."""
        return self._core.task_states.copy()

    @property
    def episode_steps(self) -> np.ndarray:
        """A copy of each sub-env's step count in its current episode ``(N,)``."""
        return self._state.vehicle[:, V_STEPS].astype(np.int64)

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:
        """The sub-envs' generators (created with random seeds if none was given yet), as ``SyncVectorEnv``."""
        generators = self._core.generators
        for i in range(self.num_envs):
            if generators[i] is None:
                self._seed_row(i, None)
        return tuple(generators)  # type: ignore[arg-type]

    @property
    def np_random_seed(self) -> tuple[int | None, ...]:
        """The seed each sub-env's generator was created from."""
        self.np_random  # noqa: B018 (creates missing generators)
        return tuple(self._seeds)

    # ------------------------------------------------------------------------------------------------
    # Gymnasium API

    def reset(
        self, *, seed: int | Sequence[int | None] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-envs (or those of ``options["reset_mask"]``); return all observations and infos."""
        n = self.num_envs
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict (reset_mask and the single env's options), got {options!r}")
        options = dict(options or {})
        mask = _reset_mask(options.pop("reset_mask", None), n)
        rows = np.flatnonzero(mask)
        core = self._core
        for i, row_seed in zip(rows, _seed_list(seed, n)[rows], strict=True):
            if row_seed is not None or core.generators[i] is None:
                self._seed_row(i, row_seed)
        self._last_obs = self._last_obs.copy()  # the old one may be a step's observation a caller keeps
        m, st = self._model, self._state
        if options:
            # Exact start states: the single env's own option handling, once per reset sub-env.
            for i in rows:
                st.x[i] = self.settings.start_state(core.generators[i], options, core.task_states[i])
        draw = not options  # else: the start states are set
        core.kernels.begin_episodes(
            draw, rows, *m, *st, self._action, core.next_double, core.rng_states, self._last_obs
        )
        self._started[rows] = True
        self._reset_first[rows] = False
        obs = self._last_obs.copy()
        k = rows.shape[0]
        omega = st.vehicle[rows, V_MOTOR : V_MOTOR + 4].copy()
        terms = np.zeros((k, self._num_terms))
        self._last_omega = self._last_omega.copy()  # the old one may be a step's info array a caller keeps
        self._last_omega[rows] = omega
        mask = _read_only(_spread_mask(rows, n))
        state = _spread(self._state.x[rows], rows, n)
        reasons = np.empty(n, dtype=object)  # filled with None
        reasons[rows] = ""
        infos = self._info_dict(_spread(terms, rows, n), reasons, state, _spread(omega, rows, n), mask)
        self._realism_infos(infos, rows)
        return obs, infos

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every sub-env by one control period; autoreset as ``metadata["autoreset_mode"]`` says."""
        n, same_step = self.num_envs, self._same_step
        # Same-step autoreset: the kernel writes how episodes ended straight into new arrays of zeros, which
        # are then final_info's values as they are (zeros for the sub-envs that did not end, as SyncVectorEnv
        # fills them); the observations and codes, copied out by rows, stay in the env's own buffers.
        final, ended_mask = self._final, self._ended_mask
        if same_step:
            final, self._unwritten_final = self._unwritten_final or self._new_final_info_buffers(), None
            ended_mask = np.empty(n, _BOOL)  # final_info's mask, if an episode ends
        out, ended = self._advance(actions, final, ended_mask)
        if same_step and not ended:
            self._unwritten_final = final  # still all zeros and never handed out: the next step's
        # One read-only mask for every key of every step: shared, yet nobody can change it under a caller.
        everyone = self._everyone
        # Reasons are all "" when nothing ended, or (same-step autoreset) every ended sub-env was reset.
        reasons = self._flying if ended == 0 or same_step else self._reason_array[out.termination]
        infos = self._info_dict(out.terms, reasons, out.state, out.omega, everyone)
        if self._info_columns:
            self._realism_infos(infos, None, everyone)
        if same_step and ended:
            rows = self._ended_rows[:ended]  # indexes only
            ended_mask = _read_only(ended_mask)
            final_obs, final_reasons = np.empty(n, _OBJECT), np.empty(n, _OBJECT)  # filled with None
            # Gymnasium's format: one array per sub-env, a copy of its row (the buffer is the env's).
            obs, codes = final.obs, final.termination
            for i in rows.tolist():
                final_obs[i] = obs[i].copy()
                final_reasons[i] = self._reasons[codes[i]]
            infos["final_obs"], infos["_final_obs"] = final_obs, ended_mask
            infos["final_info"] = self._info_dict(final.terms, final_reasons, final.state, final.omega, ended_mask)
            infos["_final_info"] = ended_mask
        return out.obs, out.reward, out.terminated, out.truncated, infos

    def step_arrays(self, actions: np.ndarray) -> VectorStep:
        """:meth:`step` without the infos dict: the results as arrays (the SB3 adapter steps with this).

        Returns ``(out, final_rows, final)``: every sub-env's results, and for the episodes that ended and
        were reset within this step (same-step mode; none in next-step mode) their sub-env indices and how
        they ended.
        """
        out, ended = self._advance(actions, self._final, self._ended_mask)
        if not (self._same_step and ended):
            return VectorStep(out, _NO_ROWS, self._no_final)
        rows, f = self._ended_rows[:ended].copy(), self._final
        final = VectorFinal(f.obs[rows], f.terms[rows], f.termination[rows], f.state[rows], f.omega[rows])
        return VectorStep(out, rows, final)

    def _bind_task(self) -> None:
        """The task's reward terms and termination reasons, as the infos report them (the hover task's infos
        are built by :func:`_info_dict`, spelled out for speed; another task's by :func:`_task_info_dict`)."""
        task = self.settings.task_component
        self._num_terms = task.NUM_TERMS
        self._reasons = task.TERMINATION_REASONS
        self._reason_array = np.array(task.TERMINATION_REASONS, dtype=object)
        hover = task.REWARD_TERMS == REWARD_TERMS
        keys = None if hover else reward_keys(task.REWARD_TERMS)
        self._info_dict = _info_dict if hover else _task_info_dict(keys)

    def _new_final_info_buffers(self) -> VectorFinal:
        """Same-step finals for :meth:`step`: new zeros for the values final_info hands out as they are."""
        own, zeros = self._final, np.zeros
        _, terms, state, omega = self._out_shapes
        arrays = (own.obs, zeros(terms), own.termination, zeros(state), zeros(omega))
        return _tuple_new(VectorFinal, arrays)

    def _advance(self, actions: np.ndarray, final: VectorFinal, ended_mask: np.ndarray) -> tuple[VectorStepOut, int]:
        """Step the kernel into new output arrays (and ``final``'s rows of the episodes that end, same-step
        autoreset, and ``ended_mask``); return the outputs and how many episodes ended."""
        if not self._all_started:
            if not self._started.all():
                missing = np.flatnonzero(~self._started)
                raise RuntimeError(f"call reset() before step(): sub-env(s) {missing[:10].tolist()} were never reset")
            self._all_started = True
        out = _new_out(self.num_envs, self._out_shapes)
        inputs = self._kernel_inputs or self._bind_kernel_inputs()
        choice = self._kernels
        if choice is None:
            # The kernel reads float32 and float64 arrays of any strides as they are (and copies them).
            kernel = None
            if type(actions) is np.ndarray and actions.shape == self._action_shape:
                kernel = self._serial_kernels.get(actions.dtype)
            if kernel is None:
                actions, kernel = self._serial_kernel_for(actions, out)
            ended = kernel(actions, *inputs, out, final, (self._ended_rows, ended_mask))
        else:
            # Numba's dispatchers type each call: one float64 array, the env's own, keeps them to one overload.
            if type(actions) is np.ndarray and actions.shape == self._action_shape and actions.dtype.kind == "f":
                self._action[...] = actions  # one pass, casting on the way (twice as fast as np.copyto)
            else:
                self._action[...] = check_action_shape(actions, self._action_shape)
            kernel = choice.next()
            start = time.perf_counter()
            ended = kernel(self._action, *inputs, out, final, (self._ended_rows, ended_mask))
            choice.record(time.perf_counter() - start)
        if ended < 0:
            bad = -1 - ended
            raise ValueError(f"actions must be finite, got {np.asarray(actions)[bad]!r} for sub-env {bad}")
        self._last_omega = out.omega
        self._last_obs = out.obs
        return out, ended

    def _bind_kernel_inputs(self) -> tuple[Any, ...]:
        """The step kernel's arguments before its outputs, built once (the generators' C interface included)."""
        mode, core = self.autoreset_mode, self._core
        # DISABLED: never set the next-step flags, so the kernel resets nothing.
        autoreset = (self._same_step, mode == AutoresetMode.NEXT_STEP, self._reset_first)
        self._kernel_inputs = (self._action, self._model, self._state, autoreset, (core.next_double, core.rng_states))
        return self._kernel_inputs

    def _serial_kernel_for(self, actions: Any, out: VectorStepOut) -> tuple[np.ndarray, Any]:
        """The actions as the serial kernel reads them (a float32 or float64 ``(N, ACTION_SIZE)`` array, else a new
        float64 one, or a ``ValueError`` saying why not) and the kernel's machine code for their dtype and
        this env's other argument types (:func:`compiled_entry`), resolved once."""
        actions = kernel_action(actions, self._action_shape)
        kernel = self._serial_kernels.get(actions.dtype)
        if kernel is None:
            kernel = self._core.step_entry(
                self._core.kernels.vector_step, actions, *self._kernel_inputs, out, self._final,
                (self._ended_rows, self._ended_mask),
            )  # fmt: skip
        return actions, kernel

    def _realism_infos(self, infos: dict[str, Any], rows: np.ndarray | None, everyone: Any = None) -> None:
        """Add the disturbance and the drawn parameters (when those options are on) to ``infos``."""
        n, vehicle = self.num_envs, self._state.vehicle
        for key, columns in self._info_columns:
            values = vehicle[:, columns]
            if rows is None:
                infos[key], infos[f"_{key}"] = values.copy(), everyone
            else:
                infos[key], infos[f"_{key}"] = _spread(values[rows], rows, n), _read_only(_spread_mask(rows, n))

    def render(self) -> tuple[np.ndarray, ...] | None:
        """With ``render_mode="rgb_array"``: one frame per sub-env, as ``SyncVectorEnv`` returns them."""
        if self.render_mode != "rgb_array":
            return None
        from quadcopter_env.viz.render import render_frame

        x, omega = self._state.x, self._last_omega
        return tuple(render_frame(x[i], omega[i], self._vehicle_params(i), self.settings.task) for i in range(len(x)))

    def _vehicle_params(self, i: int) -> QuadParams:
        """The parameters of vehicle ``i`` as scalars."""
        p = self.params
        if p.num_vehicles is None:
            return p
        n = self.num_envs
        return dataclasses.replace(p, **{name: float(np.broadcast_to(getattr(p, name), (n,))[i]) for name in FIELDS})

    # ------------------------------------------------------------------------------------------------
    # Generators and pickling

    def _seed_row(self, i: int, seed: int | None) -> None:
        """Give sub-env ``i`` a new generator, exactly as ``gymnasium.Env.reset(seed=seed)`` creates one."""
        rng, self._seeds[i] = seeding.np_random(seed)
        if self._core.bind(i, rng):
            self._kernel_inputs = ()  # bound again with the new draw function on the next step

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for name in ("_model", "_state", "_serial_kernels", "_info_columns"):  # the core's: bound again from it
            del state[name]
        del state["_info_dict"]  # a closure for a task other than hover: bound again from the settings
        state["_kernel_inputs"] = ()  # the generators' C interface is per process: bound again on the next step
        if self._kernels is not None:
            state["_kernels"] = copy.copy(self._kernels)
            state["_kernels"].kernels = None  # the dispatchers: the core composes them again
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._bind_core()
        self._bind_task()
        if self._kernels is not None:
            self._kernels.kernels = (self._core.kernels.vector_step, self._core.kernels.vector_step_parallel)
        # Unpickled arrays are writeable again: the shared empty finals, mask and reasons must not be.
        self._no_final = VectorFinal(*(_read_only(b[:0].copy()) for b in self._final))
        self._everyone, self._flying = _read_only_ones(self.num_envs), _flying(self.num_envs)


# ----------------------------------------------------------------------------------------------------
# Helpers

#: ``parallel=True`` spreads a step over Numba's threads only from this many vehicles per thread: waking a
#: thread and joining it costs about as much as stepping a few hundred vehicles on a busy 2-core machine
#: (``python benchmarks/throughput.py`` prints both kernels side by side, idle and beside a CPU hog).
PARALLEL_MIN_VEHICLES_PER_THREAD = 512


class FasterKernel:
    """For ``parallel=True``: step with whichever vector kernel, serial or threaded, measured faster lately.

    Both give the same results bit for bit; only their speed differs, and on a shared machine it changes with
    the load: threads help on idle cores, but a thread waiting for a core held by another process holds up
    the whole step (0.26x of serial measured at load 12 beside a CPU hog). So each step is timed, the kernel
    in use keeps a moving average of its seconds per step, and the other one is tried for one step after a
    wait that starts at :attr:`RETRY_FIRST` steps and doubles, up to :attr:`RETRY_MAX`, each time the trial
    loses; a trial that wins takes over. A losing trial costs one slow step in up to a thousand.
    """

    RETRY_FIRST, RETRY_MAX = 4, 1024
    SMOOTHING = 0.25  #: weight of the newest step in the moving average
    KERNELS = (vector_step_kernel, vector_step_kernel_parallel)  #: index 0 serial, 1 threaded

    def __init__(self, candidates: tuple[int, ...] = (0, 1), kernels: tuple[Any, Any] | None = None) -> None:
        self.kernels = self.KERNELS if kernels is None else kernels  #: serial and threaded, of the env's composition
        self.candidates = candidates  #: indices into kernels; one alone is always used
        self.seconds = [math.inf, math.inf]  #: moving average of each kernel's seconds per step
        self.calls = [0, 0]  #: steps each kernel took
        self.current, self.trial = candidates[0], -1
        self.wait = self.countdown = self.RETRY_FIRST

    def next(self) -> Any:
        """The kernel for this step; call :meth:`record` with its duration after it ran."""
        self.countdown -= 1
        self.trial = 1 - self.current if len(self.candidates) > 1 and self.countdown <= 0 else -1
        index = self.current if self.trial < 0 else self.trial
        self.calls[index] += 1
        return self.kernels[index]

    def record(self, seconds: float) -> None:
        """The duration of the step just taken with the kernel :meth:`next` returned."""
        if self.trial < 0:
            mean = self.seconds[self.current]
            self.seconds[self.current] = seconds if math.isinf(mean) else mean + self.SMOOTHING * (seconds - mean)
            return
        won = seconds < self.seconds[self.current]
        self.seconds[self.trial] = seconds
        if won:
            self.current, self.wait = self.trial, self.RETRY_FIRST
        else:
            self.wait = min(2 * self.wait, self.RETRY_MAX)
        self.countdown, self.trial = self.wait, -1


def _threads_pay(n: int, parallel: bool) -> bool:
    """Whether ``n`` vehicles step on Numba's threads: only if asked for and worth their cost.

    Both vector kernels give the same results bit for bit, so the choice changes only the speed.
    """
    if not parallel:
        return False
    _prefer_sleeping_threads()  # before get_num_threads, which starts the threads
    threads = numba.get_num_threads()
    return threads > 1 and n >= PARALLEL_MIN_VEHICLES_PER_THREAD * threads


def _prefer_sleeping_threads() -> None:
    """Before Numba's threads start, unless the user chose how they run: make them sleep while they wait.

    Numba's default OpenMP threads spin, which on a busy machine made ``parallel=True`` up to 100x slower
    than serial. ``OMP_WAIT_POLICY=passive`` stops that, but the OpenMP runtime reads it once, when loaded;
    if one is loaded already (PyTorch brings its own, which Numba's OpenMP layer then uses), Numba's
    workqueue layer, whose threads always sleep, goes before OpenMP instead (TBB stays first, if installed).
    """
    try:
        numba.threading_layer()
        return  # the threads run already: nothing can change now
    except ValueError:
        pass
    user_chose = numba.config.THREADING_LAYER != "default" or any(
        key in os.environ for key in ("OMP_WAIT_POLICY", "NUMBA_THREADING_LAYER_PRIORITY")
    )
    if user_chose:
        return
    if _openmp_loaded():
        # Both: Numba re-reads its settings from the environment when that changes.
        os.environ["NUMBA_THREADING_LAYER_PRIORITY"] = "tbb workqueue omp"
        numba.config.THREADING_LAYER_PRIORITY = ["tbb", "workqueue", "omp"]
    else:
        os.environ["OMP_WAIT_POLICY"] = "passive"


def _openmp_loaded() -> bool:
    """Whether a GNU OpenMP runtime is loaded in this process already (Linux; elsewhere False)."""
    try:
        return "libgomp" in Path("/proc/self/maps").read_text()
    except OSError:
        return False


def _autoreset_mode(mode: AutoresetMode | str) -> AutoresetMode:
    try:
        value = mode if isinstance(mode, AutoresetMode) else AutoresetMode(mode)
    except ValueError:
        value = None
    if value not in _AUTORESET_MODES:
        names = ", ".join(f"AutoresetMode.{m.name} ({m.value!r})" for m in _AUTORESET_MODES)
        raise ValueError(f"autoreset_mode must be {names}, got {mode!r}")
    return value


def _step_budget(max_episode_steps: int | None, max_steps: int) -> int:
    """The episode length in steps: ``max_episode_steps`` if given, else ``episode_seconds``'s."""
    if max_episode_steps is None:
        return max_steps
    k = max_episode_steps
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"max_episode_steps must be a positive integer or None, got {k!r}")
    return int(k)


def _check_num_vehicles(settings: EnvSettings, n: int) -> None:
    p = settings.params
    if p.num_vehicles not in (None, n):
        raise ValueError(
            f"the model's per-vehicle parameter arrays have length {p.num_vehicles}, but num_envs is {n}: "
            "give arrays of length num_envs, or scalars"
        )


def _reset_mask(mask: Any, n: int) -> np.ndarray:
    """The ``reset_mask`` option, checked as ``SyncVectorEnv`` checks it; all sub-envs when None."""
    if mask is None:
        return np.ones(n, dtype=bool)
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n,):
        raise ValueError(f"options['reset_mask'] must be a numpy bool array of shape ({n},), got {mask!r}")
    if not mask.any():
        raise ValueError("options['reset_mask'] must select at least one sub-env")
    return mask


def _seed_list(seed: int | Sequence[int | None] | None, n: int) -> np.ndarray:
    """One seed (or None) per sub-env: ``seed + i`` for an int, as ``SyncVectorEnv`` does."""
    if seed is None:
        seeds: list[int | None] = [None] * n
    elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
        seeds = [int(seed) + i for i in range(n)]
    else:
        seeds = [int(s) if isinstance(s, np.integer) else s for s in seed]
        if len(seeds) != n:
            raise ValueError(f"a list of seeds must have one seed (or None) per sub-env: {n}, got {len(seeds)}")
    out = np.empty(n, dtype=object)
    out[:] = seeds
    return out


def _out_shapes(n: int, obs_size: int, num_terms: int) -> tuple[tuple[int, int], ...]:
    """The shapes of :func:`_new_out`'s 2-d arrays, built once per env."""
    return (n, obs_size), (n, num_terms), (n, 13), (n, 4)


def _new_out(n: int, shapes: tuple[tuple[int, int], ...]) -> VectorStepOut:
    # Shapes built once, dtypes as objects (float64, the default, fastest without one), the tuple made
    # directly (as the named tuple's own __new__ does, without its Python frame): together a third faster;
    # keywords would cost more than the allocations.
    e = np.empty
    obs, terms, state, omega = shapes
    arrays = (e(obs, _F32), e(n), e(n, _BOOL), e(n, _BOOL), e(terms), e(n, _I8), e(state), e(omega))
    return _tuple_new(VectorStepOut, arrays)


_tuple_new = tuple.__new__


_F32, _BOOL, _I8 = np.dtype(np.float32), np.dtype(bool), np.dtype(np.int8)
_OBJECT = np.dtype(object)


def _final_buffers(n: int, obs_size: int, num_terms: int) -> VectorFinal:
    """Per-vehicle rows of how episodes end, zeros until the kernel writes the rows of those that end."""
    return VectorFinal(
        obs=np.zeros((n, obs_size), dtype=np.float32),
        terms=np.zeros((n, num_terms)),
        termination=np.zeros(n, dtype=np.int8),
        state=np.zeros((n, 13)),
        omega=np.zeros((n, 4)),
    )


def _info_dict(
    terms: np.ndarray, reasons: np.ndarray, state: np.ndarray, omega: np.ndarray, mask: np.ndarray
) -> dict[str, Any]:
    """Gymnasium's vector infos: each key an array over the sub-envs with its mask ``_key``.

    The arrays are used as they are: rows that hold no value are zeros (None for ``reasons``), as
    ``SyncVectorEnv`` fills keys that only some sub-envs report. ``mask`` (read-only, shared by every key) says
    which rows hold values.
    """
    # A copy of the 22 keys in order, then assignments: 30% faster than one dict display of them (which
    # grows its table as it goes). The columns are indexed one by one (REWARD_TERMS order): unpacking them
    # through the array's iterator takes 60% longer.
    infos, by_term = _INFO_KEYS.copy(), terms.T
    infos["reward_alive"], infos["_reward_alive"] = by_term[0], mask
    infos["reward_position"], infos["_reward_position"] = by_term[1], mask
    infos["reward_velocity"], infos["_reward_velocity"] = by_term[2], mask
    infos["reward_attitude"], infos["_reward_attitude"] = by_term[3], mask
    infos["reward_yaw"], infos["_reward_yaw"] = by_term[4], mask
    infos["reward_body_rate"], infos["_reward_body_rate"] = by_term[5], mask
    infos["reward_effort"], infos["_reward_effort"] = by_term[6], mask
    infos["reward_crash"], infos["_reward_crash"] = by_term[7], mask
    infos["state"], infos["_state"] = state, mask
    infos["motor_speeds_rad_s"], infos["_motor_speeds_rad_s"] = omega, mask
    infos["termination"], infos["_termination"] = reasons, mask
    return infos


_INFO_KEYS: dict[str, None] = dict.fromkeys(name for key in HOVER_INFO_KEYS for name in (key, f"_{key}"))


def _task_info_dict(term_keys: tuple[str, ...]) -> Any:
    """:func:`_info_dict` for a task whose reward terms' info keys are ``term_keys`` (its order)."""

    def info_dict(
        terms: np.ndarray, reasons: np.ndarray, state: np.ndarray, omega: np.ndarray, mask: np.ndarray
    ) -> dict[str, Any]:
        infos: dict[str, Any] = {}
        for key, column in zip(term_keys, terms.T, strict=True):
            infos[key], infos[f"_{key}"] = column, mask
        infos["state"], infos["_state"] = state, mask
        infos["motor_speeds_rad_s"], infos["_motor_speeds_rad_s"] = omega, mask
        infos["termination"], infos["_termination"] = reasons, mask
        return infos

    return info_dict


def _flying(n: int) -> np.ndarray:
    """A read-only ``(n,)`` object array of ``""``: the termination reasons of a step on which nothing ended.

    Shared by every such step, since nobody can write to it (a copy per step costs time that grows with N:
    docs/performance.md).
    """
    reasons = _FLYING.get(n)
    if reasons is None:
        reasons = _FLYING[n] = _read_only(np.full(n, "", dtype=object))
    return reasons


_FLYING: dict[int, np.ndarray] = {}


def _read_only_ones(n: int) -> np.ndarray:
    """A new read-only ``(n,)`` mask of True (``np.ones`` runs Python code: three times slower)."""
    mask = np.empty(n, dtype=bool)
    mask.fill(True)
    return _read_only(mask)


def _read_only(array: np.ndarray) -> np.ndarray:
    """A view of ``array`` that nobody can write to (its base is read-only too, so the flag cannot be reset)."""
    array.flags.writeable = False
    return array.view()


def _spread_mask(rows: np.ndarray, n: int) -> np.ndarray:
    mask = np.zeros(n, dtype=bool)
    mask[rows] = True
    return mask


_NO_ROWS = _read_only(np.zeros(0, dtype=np.int64))


def _spread(values: np.ndarray, rows: np.ndarray, n: int) -> np.ndarray:
    out = np.zeros((n, *values.shape[1:]), dtype=values.dtype)
    out[rows] = values
    return out
