"""Agent-state encoders: what the Q-network sees, updated after every action/observation.

An encoder is three pure functions over an explicit parameter pytree (which
may be empty) and a per-stream state:

* ``init(params, o_0) -> s_0``: the state at an episode's first observation;
* ``update(params, s, a_ctrl, o) -> s'``: condition on the control vector
  ``a_ctrl`` just taken and then on the observation ``o`` it produced (the time
  indexing of docs/method.md#filter);
* ``features(params, s) -> x``: the Q-network's input ``[d]``.

Optionally, an encoder splits ``update`` in two, ``update(params, s, a, o) ==
update_embedded(params, s, embed_action(params, a), o)``: ``embed_action``
is the part that depends on the action alone, which an agent with a discrete
action set computes once for each action (a table, outside its step loop)
instead of at every step (RPSR-DQN: the action's random features, ``phi_a``).

RPSR-DQN's encoder is the predictive state filter (docs/method.md#q-learning); the
baselines of docs/method.md#baselines encode the current observation or a window of the
last k observations and actions.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax.numpy as jnp

from rpsr_jax import psr


class Encoder(NamedTuple):
    init: Callable[[Any, jnp.ndarray], Any]
    update: Callable[[Any, Any, jnp.ndarray, jnp.ndarray], Any]
    features: Callable[[Any, Any], jnp.ndarray]
    embed_action: Callable[[Any, jnp.ndarray], Any] | None = None  # (params, a) -> e; with update_embedded
    update_embedded: Callable[[Any, Any, Any, jnp.ndarray], Any] | None = None  # (params, s, e, o) -> s'


def observation_encoder() -> Encoder:
    """DQN-1frame: the state is the current (masked) observation ``[d_o]``."""
    return Encoder(
        init=lambda params, o0: o0,
        update=lambda params, s, a, o: o,
        features=lambda params, s: s,
    )


def kframes_encoder(k: int, act_dim: int) -> Encoder:
    """DQN-kframes: the last ``k`` observations and the actions that produced them.

    The state is ``[k, d_o + act_dim]``, newest last; an episode starts with
    zeros before its first observation (whose action is 0).
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")

    def init(params, o0):
        row = jnp.concatenate([o0, jnp.zeros((act_dim,), o0.dtype)])
        return jnp.zeros((k, row.shape[0]), o0.dtype).at[-1].set(row)

    def update(params, s, a, o):
        row = jnp.concatenate([o, a.astype(o.dtype)])
        return jnp.concatenate([s[1:], row[None]], axis=0)

    return Encoder(init=init, update=update, features=lambda params, s: s.reshape(-1))


PSR_INPUTS = ("q", "q_obs")


def psr_encoder(psr_input: str = "q") -> Encoder:
    """RPSR-DQN: the predictive state of a fitted, frozen filter (``params`` = RPSRModel).

    Args:
      psr_input: what the Q-network sees: ``q``, the state ``q_t [p]``; ``q_obs``,
        ``q_t`` concatenated with the raw observation ``o_t`` (``[p + d_o]``; the
        encoder's state is then the pair ``(q_t, o_t)``).
    """
    if psr_input == "q":
        return Encoder(
            init=psr.init,
            update=psr.update,
            features=lambda model, q: q,
            embed_action=psr.embed_action,
            update_embedded=psr.update_embedded,
        )
    if psr_input == "q_obs":
        return Encoder(
            init=lambda model, o0: (psr.init(model, o0), o0),
            update=lambda model, s, a, o: (psr.update(model, s[0], a, o), o),
            features=lambda model, s: jnp.concatenate([s[0], s[1].astype(s[0].dtype)]),
            embed_action=psr.embed_action,
            update_embedded=lambda model, s, e, o: (psr.update_embedded(model, s[0], e, o), o),
        )
    raise ValueError(f"psr_input must be one of {PSR_INPUTS}, got {psr_input!r}")
