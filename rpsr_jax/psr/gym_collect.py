"""Padded episodes from a gymnasium environment, in the library's convention (docs/psr.md#with-gymnasium).

`collect` steps a `gymnasium.Env` or a `gymnasium.vector.VectorEnv` and returns
``obs [N, T, d_o]``, ``act [N, T, d_a]`` and ``lengths [N]`` ready for
`rpsr_jax.psr.fit`: index t holds (a_t, o_t), a_t the control vector whose
outcome is o_t, ``act[:, 0] = 0``, and ``lengths`` counts each episode's
observations (docs/psr.md#conventions).

`space_encoder` turns a space's values into the float32 vectors the filter
sees; `collect` and the wrappers of `rpsr_jax.psr.gymnasium` share it, so the
filter is run on the same control vectors it was fitted on:

* Box: the values, flattened;
* MultiBinary: the bits as 0.0 / 1.0, flattened;
* Discrete(n): one-hot [n], or a row of a given table [n, d];
* MultiDiscrete(nvec): the one-hots of its components, concatenated, or rows of given tables, one a component.

Other spaces (Dict, Tuple, Text, Graph, Sequence, OneOf, ...) are refused by name.
"""

from __future__ import annotations

import copy
from typing import Callable, NamedTuple

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv


class SpaceEncoder(NamedTuple):
    """A space's values as float32 vectors.

    Attributes:
      size: d, the length of one encoded value.
      encode: ``encode(x) -> [B, d]`` float32 for a batch ``x`` of B values (leading axis B).
    """

    size: int
    encode: Callable[[np.ndarray], np.ndarray]


def _one_hot_tables(fn: str, name: str, space, table) -> list[np.ndarray]:
    counts = [int(space.n)] if isinstance(space, spaces.Discrete) else [int(n) for n in space.nvec.reshape(-1)]
    if table is None:
        return [np.eye(n, dtype=np.float32) for n in counts]
    tables = [table] if isinstance(space, spaces.Discrete) else list(table)
    if len(tables) != len(counts):
        raise ValueError(f"{fn}: {name} must hold one table a component of {space} ({len(counts)}), got {len(tables)}")
    out = []
    for j, (t, n) in enumerate(zip(tables, counts)):
        t = np.asarray(t)
        which = name if isinstance(space, spaces.Discrete) else f"{name}[{j}]"
        if t.ndim != 2 or t.shape[0] != n:
            raise ValueError(f"{fn}: {which} must be [{n}, d] (one control vector an action), got shape {t.shape}")
        if not (np.issubdtype(t.dtype, np.floating) or np.issubdtype(t.dtype, np.integer)) or t.dtype == np.bool_:
            raise TypeError(f"{fn}: {which} must hold real numbers, got dtype {t.dtype}")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"{fn}: {which} must be finite")
        out.append(t.astype(np.float32))
    return out


def space_encoder(fn: str, name: str, space, table=None) -> SpaceEncoder:
    """The encoder of ``space`` (module docstring); ``table`` only for Discrete and MultiDiscrete spaces.

    Args:
      fn: the calling function, for messages.
      name: what the space is (``"action_space"``), for messages.
      space: a gymnasium space (a single env's, not a batched one).
      table: Discrete(n): [n, d]; MultiDiscrete: a sequence of [nvec[j], d_j], one a component; None: one-hot.
    Raises:
      TypeError naming the space where it cannot be encoded; ValueError / TypeError naming ``table``.
    """
    table_name = "action_table" if name == "action_space" else f"{name} table"
    if isinstance(space, (spaces.Discrete, spaces.MultiDiscrete)):
        tables = _one_hot_tables(fn, table_name, space, table)
        if isinstance(space, spaces.Discrete):
            start, n = int(space.start), int(space.n)
            lows, highs = np.array([start]), np.array([start + n - 1])
        else:
            lows = np.asarray(space.start).reshape(-1)
            highs = lows + space.nvec.reshape(-1) - 1
        size = sum(t.shape[1] for t in tables)

        def encode(x):
            idx = np.asarray(x).reshape(len(x), -1).astype(np.int64)
            if idx.shape[1] != len(tables) or np.any((idx < lows) | (idx > highs)):
                raise ValueError(f"{fn}: {name}'s value {np.asarray(x).tolist()} is not in {space}")
            idx = idx - lows
            return np.concatenate([t[idx[:, j]] for j, t in enumerate(tables)], axis=1)

        return SpaceEncoder(size, encode)
    if table is not None:
        raise ValueError(f"{fn}: {table_name} applies to Discrete and MultiDiscrete spaces, {name} is {space}")
    if isinstance(space, (spaces.Box, spaces.MultiBinary)):
        size = int(np.prod(space.shape))
        if size == 0:
            raise TypeError(f"{fn}: {name} {space} has no values to encode")
        return SpaceEncoder(size, lambda x: np.asarray(x, np.float32).reshape(len(x), size))
    raise TypeError(
        f"{fn}: {name} {type(space).__name__} ({space}) cannot be encoded as a vector: Box, MultiBinary, "
        f"Discrete and MultiDiscrete can (wrap the env to flatten it, e.g. gymnasium.wrappers.FlattenObservation)"
    )


def single_spaces(fn: str, env) -> tuple:
    """(observation space, action space, number of sub-envs or None) of a gymnasium Env or VectorEnv."""
    if isinstance(env, VectorEnv):
        return env.single_observation_space, env.single_action_space, int(env.num_envs)
    if isinstance(env, gymnasium.Env):
        return env.observation_space, env.action_space, None
    raise TypeError(f"{fn}: env must be a gymnasium.Env or gymnasium.vector.VectorEnv, got {type(env).__name__}")


def autoreset_mode(fn: str, env: VectorEnv, allowed: tuple) -> AutoresetMode:
    """The vector env's ``metadata["autoreset_mode"]`` (next-step where absent, gymnasium's default), if allowed."""
    mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
    mode = AutoresetMode(mode) if isinstance(mode, str) else mode
    if mode not in allowed:
        raise ValueError(
            f"{fn}: env.metadata['autoreset_mode'] is {mode}; handled: {', '.join(str(m) for m in allowed)}"
        )
    return mode


def _check_int(fn: str, name: str, x, minimum: int, optional: bool = False) -> None:
    if optional and x is None:
        return
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise TypeError(f"{fn}: {name} must be an int{' or None' if optional else ''}, got {type(x).__name__}")
    if x < minimum:
        raise ValueError(f"{fn}: {name} must be at least {minimum}, got {x}")


def _pad(episodes: list[tuple[list, list]], d_o: int, d_a: int):
    lengths = np.array([len(o) for o, _ in episodes], np.int32)
    t_max = int(lengths.max())
    obs = np.zeros((len(episodes), t_max, d_o), np.float32)
    act = np.zeros((len(episodes), t_max, d_a), np.float32)
    for n, (o, a) in enumerate(episodes):
        obs[n, : len(o)] = o
        act[n, 1 : len(o)] = a[1:]
    return obs, act, lengths


def collect(
    env,
    episodes: int,
    *,
    policy: Callable | None = None,
    seed: int,
    max_steps: int | None = None,
    action_table=None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Episodes of a gymnasium env as padded arrays for `fit`: index t holds (a_t, o_t), a_0 = 0.

    The env is reset with ``seed`` once, at the start (a VectorEnv seeds its
    sub-envs seed, seed + 1, ...), and the random policy samples a copy of the
    action space seeded with ``seed``; so the same seed gives the same arrays
    (with a deterministic ``policy``). Termination and truncation both end an
    episode; so does reaching ``max_steps`` observations. A VectorEnv's
    sub-env i gives the episodes i, i + num_envs, ...: its first ones, so that
    short episodes are not favoured; steps past a sub-env's share, and the rest
    of an episode cut at ``max_steps``, are discarded. A VectorEnv's
    autoreset mode (``env.metadata["autoreset_mode"]``) may be next-step,
    same-step or disabled (then ``collect`` resets ended sub-envs itself,
    with ``options={"reset_mask": ...}``).

    Args:
      env: a ``gymnasium.Env``, or a ``gymnasium.vector.VectorEnv``. Its observations and actions must be
        spaces `space_encoder` encodes (Box, MultiBinary, Discrete, MultiDiscrete). An env that never ends
        an episode needs ``max_steps``.
      episodes: N >= 1, the number of episodes.
      policy: ``policy(obs) -> action`` on the env's own values (a VectorEnv's batch of observations to a
        batch of actions); None: uniform random over the action space.
      seed: int, the reset seed and the random policy's seed.
      max_steps: at most this many observations an episode (so T <= max_steps); None: until the env ends it.
      action_table: control vectors of a Discrete action space, [n, d_a] (row i for the action start + i),
        or of a MultiDiscrete one, one [nvec[j], d_j] a component (concatenated); None: one-hot.
    Returns:
      obs [N, T, d_o] float32, act [N, T, d_a] float32 (act[:, 0] = 0), lengths [N] int32: the observations
      of each episode (T = max(lengths); values past an episode's end are 0).
    Raises:
      TypeError / ValueError naming the argument or the space that cannot be encoded.
    """
    fn = "collect"
    obs_space, act_space, num_envs = single_spaces(fn, env)
    _check_int(fn, "episodes", episodes, 1)
    _check_int(fn, "seed", seed, 0)
    _check_int(fn, "max_steps", max_steps, 1, optional=True)
    if policy is not None and not callable(policy):
        raise TypeError(f"{fn}: policy must be a callable obs -> action or None, got {type(policy).__name__}")
    enc_o = space_encoder(fn, "observation_space", obs_space)
    enc_a = space_encoder(fn, "action_space", act_space, action_table)
    if policy is None:
        sampler = copy.deepcopy(env.action_space)
        sampler.seed(int(seed))
        policy = lambda _obs: sampler.sample()  # noqa: E731
    limit = np.inf if max_steps is None else int(max_steps)
    zero_a = np.zeros(enc_a.size, np.float32)
    if num_envs is None:
        done = []
        for n in range(episodes):
            o, _ = env.reset(seed=int(seed)) if n == 0 else env.reset()
            ep_o, ep_a = [enc_o.encode(np.asarray(o)[None])[0]], [zero_a]
            ended = False
            while not ended and len(ep_o) < limit:
                a = policy(o)
                o, _, term, trunc, _ = env.step(a)
                ep_o.append(enc_o.encode(np.asarray(o)[None])[0])
                ep_a.append(enc_a.encode(np.asarray(a)[None])[0])
                ended = bool(term or trunc)
            done.append((ep_o, ep_a))
        return _pad(done, enc_o.size, enc_a.size)
    return _collect_vector(env, episodes, policy, int(seed), limit, enc_o, enc_a, num_envs)


def _collect_vector(env, episodes, policy, seed, limit, enc_o, enc_a, num_envs):
    """`collect` for a VectorEnv (its docstring): sub-env i gives the episodes i, i + num_envs, ..."""
    mode = autoreset_mode("collect", env, tuple(AutoresetMode))
    quota = [episodes // num_envs + (i < episodes % num_envs) for i in range(num_envs)]
    done: list[list] = [[] for _ in range(num_envs)]
    current: list = [None] * num_envs  # (obs list, act list) of the episode being recorded, or None
    zero_a = np.zeros(enc_a.size, np.float32)

    def start(i, o_i):
        if len(done[i]) < quota[i]:
            current[i] = ([o_i], [zero_a])
            if len(current[i][0]) >= limit:
                finish(i)

    def finish(i):
        done[i].append(current[i])
        current[i] = None

    obs, _ = env.reset(seed=seed)
    o_enc = enc_o.encode(obs)
    for i in range(num_envs):
        start(i, o_enc[i])
    restart = np.zeros(num_envs, bool)  # next-step mode: this step resets these sub-envs
    while any(len(d) < q for d, q in zip(done, quota)):
        a = policy(obs)
        obs, _, term, trunc, info = env.step(a)
        ended = np.asarray(term) | np.asarray(trunc)
        o_enc, a_enc = enc_o.encode(obs), enc_a.encode(a)
        if mode == AutoresetMode.SAME_STEP and ended.any():
            final = enc_o.encode(np.stack([info["final_obs"][i] if ended[i] else obs[i] for i in range(num_envs)]))
        else:
            final = o_enc
        cut = np.zeros(num_envs, bool)
        for i in range(num_envs):
            if restart[i]:
                start(i, o_enc[i])
                continue
            if current[i] is not None:
                current[i][0].append(final[i])
                current[i][1].append(a_enc[i])
                if ended[i] or len(current[i][0]) >= limit:
                    cut[i] = not ended[i]
                    finish(i)
            if ended[i] and mode == AutoresetMode.SAME_STEP:
                start(i, o_enc[i])
        if mode == AutoresetMode.NEXT_STEP:
            restart = ended
        elif mode == AutoresetMode.DISABLED and (ended | cut).any():
            mask = ended | cut
            obs, _ = env.reset(options={"reset_mask": mask})
            o_enc = enc_o.encode(obs)
            for i in np.flatnonzero(mask):
                start(i, o_enc[i])
    ordered = [done[i][r] for r in range(max(quota)) for i in range(num_envs) if r < quota[i]]
    return _pad(ordered, enc_o.size, enc_a.size)
