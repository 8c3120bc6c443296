"""Gymnasium wrappers whose observation is a fitted predictive state filter's state (docs/psr.md#with-gymnasium).

`PSRObservation` wraps a ``gymnasium.Env``, `PSRVectorObservation` a
``gymnasium.vector.VectorEnv``. At reset the filter starts with
``psr.init(model, o_0)``; after each step it conditions on the control vector
of the action taken and the observation that came back,
``psr.update(model, q, a, o)``. The observation is the filter state ``q [p]``,
or ``[q, o]`` with ``include_obs=True`` (float32, a Box); reward, termination,
truncation and info are the wrapped env's. Actions are encoded as `collect`
encodes them (`rpsr_jax.psr.gym_collect.space_encoder`: Box values, one-hot
Discrete and MultiDiscrete, or a given ``action_table``), so a model fitted on
``collect``'s arrays sees the same control vectors here.

Each step is one jitted call (compiled once per wrapper, at construction);
the vector wrapper updates every sub-env in one vmapped call. It follows
gymnasium 1.x's next-step autoreset: a sub-env that ended at the last step is
reset by this one, and its filter restarts with ``init`` on the new first
observation. With autoreset disabled, ``reset(options={"reset_mask": m})``
restarts the filters of the masked sub-envs only. Same-step autoreset is
refused, as gymnasium's own ``VectorObservationWrapper`` refuses it.
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv, VectorWrapper
from gymnasium.vector.utils import batch_space

from rpsr_jax.psr import api
from rpsr_jax.psr.gym_collect import autoreset_mode, single_spaces, space_encoder
from rpsr_jax.psr.regression import RPSRModel

__all__ = ["PSRObservation", "PSRVectorObservation"]


def _filter_fns(model: RPSRModel, include_obs: bool, embedded: bool) -> tuple[Callable, Callable, Callable]:
    """The filter of one stream, to jit: ``start(o)``, ``step(q, x, o)`` and ``step_or_start(q, x, o, restart)``.

    ``x`` is the action's control vector a, or with ``embedded`` its
    ``embed_action(model, a)`` (tabulated by `_action_input` for a Discrete
    action space: the same values, without the action's features a step).
    Each returns ``(q, obs)``, ``obs`` the wrapper's observation (``q`` or
    ``[q, o]``): ``start`` is ``init(model, o)``, ``step`` is
    ``update(model, q, a, o)`` and ``step_or_start`` is ``start`` where the
    bool scalar ``restart`` is set and ``step`` otherwise. ``init(model, o)``
    is the update of ``model.q0`` by ``a = 0`` and ``o``, so ``step_or_start``
    is one update of selected inputs rather than both computed and one kept.
    The model is closed over, so a call passes only the stream's arrays.
    """
    update = api.update_embedded if embedded else api.update
    d_a = model.act_map.V.shape[-2]
    zero = api.embed_action(model, jnp.zeros(d_a)) if embedded else jnp.zeros(d_a)

    def out(q, o):
        return q, (jnp.concatenate([q, o]) if include_obs else q)

    def start(o):
        return out(api.init(model, o), o)

    def step(q, x, o):
        return out(update(model, q, x, o), o)

    def step_or_start(q, x, o, restart):
        return out(update(model, jnp.where(restart, model.q0, q), jnp.where(restart, zero, x), o), o)

    return start, step, step_or_start


def _action_input(fn: str, model: RPSRModel, act_space, action_table) -> tuple[Callable, int, bool]:
    """``(encode, size, embedded)``: ``encode(actions [B, ...]) -> [B, size]`` float32, the filter's action input.

    A Discrete space's actions enter as their rows of the table
    ``embed_action(model, control vector)``, computed once here; other spaces'
    as their control vectors (`space_encoder`).
    """
    enc = space_encoder(fn, "action_space", act_space, action_table)
    if not isinstance(act_space, spaces.Discrete):
        return enc.encode, enc.size, False
    start, n = int(act_space.start), int(act_space.n)
    table = np.asarray(jax.jit(jax.vmap(lambda a: api.embed_action(model, a)))(enc.encode(np.arange(start, start + n))))

    def encode(x):
        idx = np.asarray(x).reshape(-1) - start
        if idx.dtype.kind not in "iu" or np.any((idx < 0) | (idx >= n)):
            raise ValueError(f"{fn}: action {np.asarray(x).tolist()} is not in {act_space}")
        return table[idx]

    return encode, table.shape[1], True


def _check_model(fn: str, model, d_o: int, d_a: int) -> int:
    dims = api._check_model(fn, model)
    if dims["d_o"] != d_o:
        raise ValueError(f"{fn}: model was fitted on d_o = {dims['d_o']} observation values, env's are {d_o}")
    if dims["d_a"] != d_a:
        raise ValueError(
            f"{fn}: model was fitted on d_a = {dims['d_a']} control values, the env's encoded actions have {d_a} "
            f"(pass the action_table the model was fitted with)"
        )
    return dims["p"]


def _observation_space(p: int, include_obs: bool, obs_space) -> spaces.Box:
    low, high = np.full(p, -np.inf, np.float32), np.full(p, np.inf, np.float32)
    if include_obs:
        if isinstance(obs_space, spaces.Box):
            o_low, o_high = obs_space.low.reshape(-1), obs_space.high.reshape(-1)
        else:  # one-hot or bits, in [0, 1]
            size = space_encoder("PSRObservation", "observation_space", obs_space).size
            o_low, o_high = np.zeros(size), np.ones(size)
        low = np.concatenate([low, o_low]).astype(np.float32)
        high = np.concatenate([high, o_high]).astype(np.float32)
    return spaces.Box(low, high, dtype=np.float32)


class PSRObservation(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """A gymnasium env whose observation is the filter state ``q`` of ``model`` (or ``[q, o]``); module docstring.

    Args:
      env: a ``gymnasium.Env`` with the observation and action spaces the model was fitted on (as `collect`
        encodes them).
      model: one RPSRModel (no seed axis).
      include_obs: observe ``[q, o]`` rather than ``q``.
      action_table: the control vectors of a Discrete or MultiDiscrete action space, as for `collect`; None:
        one-hot.
    Attributes:
      model, include_obs: as given.
      q: [p] the filter state after the current episode's observations so far (a jax array).
    """

    def __init__(self, env: gymnasium.Env, model: RPSRModel, include_obs: bool = False, action_table=None):
        fn = "PSRObservation"
        if isinstance(env, VectorEnv) or not isinstance(env, gymnasium.Env):
            raise TypeError(
                f"{fn}: env must be a gymnasium.Env (a VectorEnv takes PSRVectorObservation), got {type(env).__name__}"
            )
        gymnasium.utils.RecordConstructorArgs.__init__(
            self, model=model, include_obs=include_obs, action_table=action_table
        )  # env.spec records the wrapper, so that gymnasium (check_env) can make it again
        gymnasium.Wrapper.__init__(self, env)
        obs_space, act_space, _ = single_spaces(fn, env)
        self._enc_o = space_encoder(fn, "observation_space", obs_space)
        p = _check_model(fn, model, self._enc_o.size, space_encoder(fn, "action_space", act_space, action_table).size)
        self._enc_a, _, embedded = _action_input(fn, model, act_space, action_table)
        self.model, self.include_obs = model, bool(include_obs)
        self.observation_space = _observation_space(p, self.include_obs, obs_space)
        start, step, _ = _filter_fns(model, self.include_obs, embedded)
        self._start, self._step = jax.jit(start), jax.jit(step)
        self.q = None

    def _o(self, o) -> np.ndarray:
        return self._enc_o.encode(np.asarray(o)[None])[0]

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        o, info = self.env.reset(seed=seed, options=options)
        self.q, obs = self._start(self._o(o))
        return np.asarray(obs), info

    def step(self, action):
        if self.q is None:
            raise RuntimeError("PSRObservation: call reset before step")
        o, reward, terminated, truncated, info = self.env.step(action)
        a = self._enc_a(np.asarray(action)[None])[0]
        self.q, obs = self._step(self.q, a, self._o(o))
        return np.asarray(obs), reward, terminated, truncated, info


class PSRVectorObservation(VectorWrapper):
    """A gymnasium VectorEnv whose observations are the filter states of its sub-envs (or ``[q, o]``).

    One jitted, vmapped call updates every sub-env's filter a step; a sub-env
    autoreset by this step (next-step autoreset: it ended at the last one)
    restarts its filter with ``init`` on its new first observation. Module
    docstring for the autoreset modes.

    Args:
      env: a ``gymnasium.vector.VectorEnv`` (next-step or disabled autoreset).
      model, include_obs, action_table: as for `PSRObservation`.
    Attributes:
      q: [num_envs, p] the sub-envs' filter states (a jax array).
    """

    def __init__(self, env: VectorEnv, model: RPSRModel, include_obs: bool = False, action_table=None):
        fn = "PSRVectorObservation"
        if not isinstance(env, VectorEnv):
            raise TypeError(f"{fn}: env must be a gymnasium.vector.VectorEnv, got {type(env).__name__}")
        super().__init__(env)
        self._mode = autoreset_mode(fn, env, (AutoresetMode.NEXT_STEP, AutoresetMode.DISABLED))
        obs_space, act_space, n = single_spaces(fn, env)
        self._enc_o = space_encoder(fn, "observation_space", obs_space)
        p = _check_model(fn, model, self._enc_o.size, space_encoder(fn, "action_space", act_space, action_table).size)
        self._enc_a, self._a_size, embedded = _action_input(fn, model, act_space, action_table)
        self.model, self.include_obs = model, bool(include_obs)
        self.single_observation_space = _observation_space(p, self.include_obs, obs_space)
        self.observation_space = batch_space(self.single_observation_space, n)
        start, _, step_or_start = _filter_fns(model, self.include_obs, embedded)
        self._start, self._step = jax.jit(jax.vmap(start)), jax.jit(jax.vmap(step_or_start))
        self._restart = np.zeros(n, bool)  # sub-envs that this step autoresets
        self.q, self._obs = None, None  # the filter states and the last observations returned

    def reset(self, *, seed=None, options: dict[str, Any] | None = None):
        mask = None if options is None else options.get("reset_mask")
        o, info = self.env.reset(seed=seed, options=None if options is None else dict(options))
        o = self._enc_o.encode(o)
        if mask is None or self.q is None:
            self.q, obs = self._start(o)
            self._restart = np.zeros(self.num_envs, bool)
        else:  # only the masked sub-envs restart; the others keep their states
            mask = np.asarray(mask, bool)
            a = np.zeros((self.num_envs, self._a_size), np.float32)
            q, obs = self._step(self.q, a, o, mask)
            self.q = jnp.where(mask[:, None], q, self.q)
            obs = np.where(mask[:, None], np.asarray(obs), self._obs)
            self._restart = self._restart & ~mask
        self._obs = np.asarray(obs)
        return self._obs, info

    def step(self, actions):
        if self.q is None:
            raise RuntimeError("PSRVectorObservation: call reset before step")
        o, reward, terminated, truncated, info = self.env.step(actions)
        a = self._enc_a(actions)
        self.q, obs = self._step(self.q, a, self._enc_o.encode(o), self._restart)
        if self._mode == AutoresetMode.NEXT_STEP:
            self._restart = np.logical_or(terminated, truncated)
        self._obs = np.asarray(obs)
        return self._obs, reward, terminated, truncated, info
