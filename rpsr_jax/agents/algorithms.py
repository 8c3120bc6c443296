"""What an algorithm is to the training loop: :class:`AlgoSpec`.

An algorithm is the agent-state encoder the DQN acts on and
``prepare(key) -> (enc_params, report)``, a pure function for one seed (the
loop runs it for all seeds at once) before training, which fits whatever the
encoder needs (for RPSR-DQN: explore, two-stage regression, BPTT refinement).
``report`` is a pytree of per-seed arrays written to the run directory.

Which algorithms there are, and how each is built from the experiment config,
is the registry ``rpsr_jax.train.config.ALGORITHMS`` (builders in
``rpsr_jax.train.algorithms``).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax

from rpsr_jax.agents.encoders import Encoder


class AlgoSpec(NamedTuple):
    """An algorithm: its encoder, its per-seed preparation and, optionally, its own agent.

    ``agent_factory(venv, encoder, hyper) -> Agent`` replaces
    ``dqn_agent.make_agent`` for algorithms whose learner is not the feed-forward
    DQN on an encoded state (DRQN, RPSP); its state must carry the fields of
    ``dqn_agent.AgentState`` the loop reads (``env_steps``, ``episodes``,
    ``nonfinite_step``, ``dqn.params``, ``enc_params``) and its step must
    return ``dqn_agent.StepMetrics``.
    """

    name: str
    encoder: Encoder
    prepare: Callable[[jax.Array], tuple[Any, Any]]
    agent_factory: Callable | None = None


def no_prepare(key: jax.Array):
    """The preparation of an algorithm with nothing to fit: no parameters, an empty report."""
    return (), {}
