"""The algorithms ``experiments.run`` can name, each built from a resolved config.

An algorithm is an :class:`AlgoSpec`: the agent-state encoder the DQN acts on,
and ``prepare(keys[S]) -> (enc_params, report)``, a pure function run for all
seeds at once (``vmap``) before training, which fits whatever the encoder needs
(for RPSR-DQN: explore, two-stage regression, BPTT refinement). ``report`` is a
pytree of per-seed arrays written to the run directory.
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax

from rpsr_jax.agents.dqn_agent import AgentHyper
from rpsr_jax.agents.encoders import Encoder, kframes_encoder, observation_encoder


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


def agent_hyper(cfg) -> AgentHyper:
    """The DQN hyperparameters of a resolved ``ExperimentConfig`` (SPEC section 6)."""
    d = cfg.algo.dqn
    return AgentHyper(
        hidden=tuple(d.hidden),
        lr=float(d.lr),
        gamma=float(d.gamma),
        eps_min=float(d.eps_min),
        eps_decay_updates=int(d.eps_decay_updates),
        batch_size=int(d.batch_size),
        buffer_capacity=int(d.buffer_capacity),
        target_sync=int(d.target_sync),
        learning_starts_episodes=int(d.learning_starts_episodes),
        replay_ratio=int(d.replay_ratio),
    )


def _no_prepare(keys: jax.Array):
    return (), {}


def build(cfg, env) -> AlgoSpec:
    """The algorithm named by ``cfg.algo.name`` for ``env`` (a resolved config)."""
    name = cfg.algo.name
    if name == "rpsr_dqn":
        from rpsr_jax.agents import rpsr_dqn

        return AlgoSpec(name, *rpsr_dqn.make(cfg, env))
    if name in ("dqn_1frame", "dqn_full"):  # dqn_full: the env is built with the full observation
        return AlgoSpec(name, observation_encoder(), _no_prepare)
    if name == "dqn_kframes":
        return AlgoSpec(name, kframes_encoder(int(cfg.algo.kframes), env.act_dim), _no_prepare)
    if name == "drqn":  # the LSTM Q-network reads the raw (masked) observation
        from rpsr_jax.agents import drqn

        return AlgoSpec(name, observation_encoder(), _no_prepare, drqn.agent_factory(cfg))
    if name == "rpsp":  # the filter prepared as for RPSR-DQN, then trained jointly with the policy
        from rpsr_jax.agents import rpsp

        return AlgoSpec(name, *rpsp.make(cfg, env))
    raise ValueError(f"algo.name must be one of {ALGORITHMS}, got {name!r}")


ALGORITHMS = ("rpsr_dqn", "dqn_1frame", "dqn_kframes", "dqn_full", "drqn", "rpsp")
