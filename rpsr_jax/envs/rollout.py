"""Random-policy exploration episodes (docs/method.md#features to #tasks).

Time indexing of docs/method.md#features: index t holds (a_t, o_t), where a_t is the
control vector whose outcome is o_t; a_0 = 0 for the first observation.
Episodes stop at termination or truncation (the env's time limit) or at
`max_len` observations, and are NEVER stepped past termination: entries
after an episode's end are zero padding (act_index -1).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from rpsr_jax.envs.base import POEnv

__all__ = ["Episodes", "random_episodes", "random_episode_sets"]


class Episodes(NamedTuple):
    """A batch of padded episodes.

    obs:       [N, T, obs_size] masked observations o_t (0 after the end).
    act:       [N, T, act_dim] control vectors a_t (a_0 = 0; 0 after the end).
    act_index: [N, T] int32 action indices (-1 at t = 0 and after the end).
    reward:    [N, T] reward of the transition into o_t (0 at t = 0 and after).
    lengths:   [N] int32 number of valid observations (>= 1).
    """

    obs: jax.Array
    act: jax.Array
    act_index: jax.Array
    reward: jax.Array
    lengths: jax.Array


def _one_episode(env: POEnv, key: jax.Array, max_len: int) -> Episodes:
    k_reset, k_act = jax.random.split(key)
    state0 = env.reset(k_reset)
    act_keys = jax.random.split(k_act, max_len - 1)

    def body(carry, k):
        state, alive = carry
        a = jax.random.randint(k, (), 0, env.n_actions, dtype=jnp.int32)
        nxt = env.step(state, a)
        # Frozen once the episode has ended, so nothing is ever past termination.
        state = jax.tree.map(lambda x, y: jnp.where(alive, x, y), nxt, state)
        m = alive.astype(env.dtype)
        out = (nxt.obs * m, env.action_values[a] * m, jnp.where(alive, a, -1), nxt.reward * m, alive)
        alive = alive & (nxt.done <= 0)
        return (state, alive), out

    _, (obs, act, idx, rew, valid) = jax.lax.scan(body, (state0, jnp.array(True)), act_keys)
    cat = lambda first, rest: jnp.concatenate([first[None], rest], axis=0)
    return Episodes(
        obs=cat(state0.obs, obs),
        act=cat(jnp.zeros((env.act_dim,), env.dtype), act),
        act_index=cat(jnp.array(-1, jnp.int32), idx),
        reward=cat(jnp.zeros((), env.dtype), rew),
        lengths=(1 + jnp.sum(valid)).astype(jnp.int32),
    )


@functools.partial(jax.jit, static_argnums=(0, 2, 3))
def random_episodes(env: POEnv, key: jax.Array, num_episodes: int, max_len: int) -> Episodes:
    """Uniform-random-policy episodes, one key per episode, vmapped.

    Args:
      env: the env (static).
      key: PRNG key; split into one key per episode. vmap over keys for seeds.
      num_episodes: N (static).
      max_len: T, maximum number of observations per episode (static, >= 1).

    Returns:
      Episodes with shapes [N, T, ...]; see `Episodes`.
    """
    return random_episode_sets(env, (key,), (num_episodes,), max_len)[0]


@functools.partial(jax.jit, static_argnums=(0, 2, 3))
def random_episode_sets(
    env: POEnv, keys: tuple[jax.Array, ...], counts: tuple[int, ...], max_len: int
) -> tuple[Episodes, ...]:
    """Several sets of random-policy episodes from one rollout: set i holds the episodes of
    ``random_episodes(env, keys[i], counts[i], max_len)``, and the env's reset and step are
    traced (and compiled) once for all of them.

    Args:
      env: the env (static).
      keys: one PRNG key a set.
      counts: the sets' episode counts (static, each >= 1).
      max_len: T, maximum number of observations per episode (static, >= 1).

    Returns:
      One `Episodes` a set, with shapes [counts[i], T, ...].
    """
    if len(keys) != len(counts) or not counts:
        raise ValueError(f"one key per set is needed, got {len(keys)} keys for {len(counts)} counts")
    if max_len < 1 or min(counts) < 1:
        raise ValueError(f"every episode count and max_len must be >= 1, got {counts}, {max_len}")
    all_keys = jnp.concatenate([jax.random.split(k, n) for k, n in zip(keys, counts)])
    if max_len == 1:
        s = jax.vmap(env.reset)(all_keys)
        n = sum(counts)
        eps = Episodes(
            s.obs[:, None],
            jnp.zeros((n, 1, env.act_dim), env.dtype),
            -jnp.ones((n, 1), jnp.int32),
            jnp.zeros((n, 1), env.dtype),
            jnp.ones((n,), jnp.int32),
        )
    else:
        eps = jax.vmap(lambda k: _one_episode(env, k, max_len))(all_keys)
    starts = [sum(counts[:i]) for i in range(len(counts))]
    return tuple(jax.tree.map(lambda x, a=a, n=n: x[a : a + n], eps) for a, n in zip(starts, counts))
