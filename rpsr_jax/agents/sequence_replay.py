"""A per-environment ring of transitions sampled as fixed-length sequences (DRQN replay).

Hausknecht and Stone 2015 (DRQN, "bootstrapped random updates"): a training
item is ``length`` consecutive steps of one environment's stream, starting
anywhere in stored data. Episode boundaries inside a sequence are kept, not
avoided: every step carries an episode-start flag and the learner resets the
recurrent state where it is set.

Shaped like ``replay.py`` (flashbax's module-level ``init / add / sample /
can_sample`` over a frozen pytree state). All ``E`` environments of one seed
write one step each per call, in lockstep, so one ``pos`` / ``size`` serves
every ring.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import chex
import jax
import jax.numpy as jnp

Step = Any  # a pytree of arrays, one env step, leaves [E, ...] when added


class SequenceReplayState(NamedTuple):
    """Buffer contents.

    Attributes:
        data: the step pytree with leading ``[E, capacity]`` axes on every leaf.
        pos: ring slot the next step is written to (all envs).  # shape=(), int32
        size: how many slots per env hold data.                  # shape=(), int32
    """

    data: Step
    pos: jnp.ndarray
    size: jnp.ndarray


class SequenceReplay(NamedTuple):
    init: Callable[[Step], SequenceReplayState]
    add: Callable[[SequenceReplayState, Step], SequenceReplayState]
    sample: Callable[[SequenceReplayState, jax.Array], Step]
    can_sample: Callable[[SequenceReplayState], jnp.ndarray]


def init(example: Step, capacity: int) -> SequenceReplayState:
    """An empty buffer; ``example`` is one vector step, leaves ``[E, ...]``."""
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    data = jax.tree.map(lambda x: jnp.zeros((x.shape[0], capacity) + x.shape[1:], x.dtype), example)
    zero = jnp.zeros((), jnp.int32)
    return SequenceReplayState(data=data, pos=zero, size=zero)


def add(state: SequenceReplayState, step: Step) -> SequenceReplayState:
    """Writes one step of every env (leaves ``[E, ...]``), overwriting the oldest."""
    stored, given = jax.tree.structure(state.data), jax.tree.structure(step)
    if stored != given:
        raise ValueError(f"step tree {given} does not match the buffer's {stored}")
    for s, x in zip(jax.tree.leaves(state.data), jax.tree.leaves(step)):
        if (s.shape[0],) + s.shape[2:] != x.shape or s.dtype != x.dtype:
            raise ValueError(f"step leaf {x.shape} {x.dtype} does not match stored [E, C, ...] {s.shape} {s.dtype}")
    capacity = jax.tree.leaves(state.data)[0].shape[1]
    data = jax.tree.map(lambda s, x: s.at[:, state.pos].set(x), state.data, step)
    return SequenceReplayState(
        data=data,
        pos=(state.pos + 1) % capacity,
        size=jnp.minimum(state.size + 1, capacity),
    )


def sample_indices(state: SequenceReplayState, key: jax.Array, batch: int, length: int):
    """Env and ring-slot indices of ``batch`` uniform sequences: ``([B], [B, length])``.

    A sequence starts at one of the ``size - length + 1`` offsets whose
    ``length`` steps are all stored and in write order (oldest first), so it
    never wraps from the newest step back to the oldest.
    """
    num_envs, capacity = jax.tree.leaves(state.data)[0].shape[:2]
    k_env, k_off = jax.random.split(key)
    env = jax.random.randint(k_env, (batch,), 0, num_envs, dtype=jnp.int32)
    n_starts = jnp.maximum(state.size - length + 1, 1)
    off = jax.random.randint(k_off, (batch,), 0, n_starts, dtype=jnp.int32)
    oldest = (state.pos - state.size) % capacity
    slots = (oldest + off[:, None] + jnp.arange(length, dtype=jnp.int32)[None, :]) % capacity
    return env, slots


def sample(state: SequenceReplayState, key: jax.Array, batch: int, length: int) -> Step:
    """``batch`` sequences, leaves ``[B, length, ...]``; call only when ``can_sample``."""
    env, slots = sample_indices(state, key, batch, length)
    return jax.tree.map(lambda x: x[env[:, None], slots], state.data)


def make_sequence_replay(capacity: int, batch_size: int, length: int) -> SequenceReplay:
    """``capacity`` steps per env; ``sample`` gives ``[batch_size, length, ...]``."""
    if length > capacity:
        raise ValueError(f"sequence length {length} exceeds the per-env capacity {capacity}")
    chex.assert_scalar_positive(batch_size)
    return SequenceReplay(
        init=lambda example: init(example, capacity),
        add=add,
        sample=lambda state, key: sample(state, key, batch_size, length),
        can_sample=lambda state: state.size >= length,
    )
