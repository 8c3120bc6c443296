"""Q-networks (docs/method.md#q-learning): an MLP with ReLU and Glorot-uniform initialisation."""

from __future__ import annotations

from collections.abc import Sequence

import flax.linen as nn
import jax.numpy as jnp


class QNetwork(nn.Module):
    """MLP mapping an agent state ``[..., d]`` to action values ``[..., n_actions]``.

    Attributes:
        hidden: widths of the hidden layers, e.g. ``(40,)`` for CartPole.
        n_actions: number of discrete actions.
    """

    hidden: Sequence[int]
    n_actions: int

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        init = nn.initializers.xavier_uniform()
        for width in self.hidden:
            x = nn.relu(nn.Dense(width, kernel_init=init)(x))
        return nn.Dense(self.n_actions, kernel_init=init)(x)
