"""From the experiment config to each algorithm: its typed hyperparameters and its ``AlgoSpec``.

The agents (``rpsr_jax.agents``) take only typed hyperparameters (``AgentHyper``,
``DRQNHyper``, ``RPSPHyper``, ``psr.PSRConfig``, ``psr.RefineConfig``); the config's
sections are made of their fields (``rpsr_jax.train.config``), and
``config.library`` builds them back. :data:`BUILDERS` holds, for every algorithm of
the registry ``config.ALGORITHMS``, its ``(cfg, env) -> AlgoSpec``.
"""

from __future__ import annotations

import types
from collections.abc import Callable, Mapping

import jax

from rpsr_jax import psr
from rpsr_jax.agents import drqn as drqn_agent
from rpsr_jax.agents import rpsp as rpsp_agent
from rpsr_jax.agents import rpsr_dqn as rpsr_dqn_agent
from rpsr_jax.agents.dqn_agent import AgentHyper
from rpsr_jax.agents.drqn import DRQNHyper
from rpsr_jax.agents.encoders import kframes_encoder, observation_encoder
from rpsr_jax.agents.input_norm import with_input_norm
from rpsr_jax.agents.protocol import AlgoSpec, no_prepare
from rpsr_jax.agents.rpsp import RPSPHyper
from rpsr_jax.train.config import ALGO_NAMES, BUDGET_DEFAULTS, TASK_DEFAULTS, ExperimentConfig, library

# -- hyperparameters -------------------------------------------------------


def agent_hyper(cfg: ExperimentConfig) -> AgentHyper:
    """The DQN hyperparameters (``algo.dqn``; docs/method.md#q-learning)."""
    return library(cfg.algo.dqn, AgentHyper)


def psr_config(cfg: ExperimentConfig) -> psr.PSRConfig:
    """The PSR fit settings (``algo.psr``), the rows of window data kept by the exploration's size."""
    pc = cfg.algo.psr
    windows = rpsr_dqn_agent.max_windows(pc.explore_episodes, pc.explore_max_len, pc.past_len, pc.fut_len)
    return library(pc, psr.PSRConfig, max_windows=windows)


def refine_config(cfg: ExperimentConfig) -> psr.RefineConfig:
    """The refinement settings (``algo.psr``); the skip of padding by where the preparation runs.

    Seeds are ``lax.map``-ped on the CPU (``train.xla.over_seeds``), where
    skipping padding is real (RefineConfig's default chunk, ``algo.psr.refine_growth``), and
    ``vmap``-ped on an accelerator, where any skip becomes a select that runs
    every branch: there one scan over all steps (``chunk=0``: no skip, no
    per-chunk overhead; ``psr.RefineConfig``).
    """
    on_cpu = cfg.train.prepare_on == "cpu" or jax.default_backend() == "cpu"
    return library(cfg.algo.psr, psr.RefineConfig, **({} if on_cpu else dict(chunk=0)))


def drqn_hyper(cfg: ExperimentConfig) -> DRQNHyper:
    """DRQN's settings (``algo.drqn``)."""
    return library(cfg.algo.drqn, DRQNHyper)


def rpsp_hyper(cfg: ExperimentConfig) -> RPSPHyper:
    """RPSP's settings (``algo.rpsp``)."""
    return library(cfg.algo.rpsp, RPSPHyper)


def explore_budget(cfg: ExperimentConfig) -> tuple[int, int]:
    """``(episodes, max_len)`` of the random-policy exploration: ``algo.psr``'s where the algorithm
    has a filter, else the task's RPSR-DQN exploration at this budget (the frame baselines'
    ``input_norm=explore`` statistics)."""
    if hasattr(cfg.algo, "psr"):
        return int(cfg.algo.psr.explore_episodes), int(cfg.algo.psr.explore_max_len)
    task = dict(TASK_DEFAULTS.get(cfg.env.name, {}))
    task.update(BUDGET_DEFAULTS[cfg.budget].get(cfg.env.name, {}))
    return int(task["algo.psr.explore_episodes"]), int(task["algo.psr.explore_max_len"])


def _normalized(spec: AlgoSpec, cfg: ExperimentConfig, env) -> AlgoSpec:
    """``spec`` with ``algo.dqn.input_norm=explore``'s standardised input where it is asked for."""
    if cfg.algo.dqn.input_norm == "none":
        return spec
    return with_input_norm(spec, env, *explore_budget(cfg))


def _prepare_args(cfg: ExperimentConfig) -> dict:
    """``rpsr_dqn.make``'s arguments after ``env``: the fit, the refinement (None: none) and the exploration."""
    pc = cfg.algo.psr
    return dict(
        fit=psr_config(cfg),
        refine=refine_config(cfg) if pc.refine else None,
        explore_episodes=int(pc.explore_episodes),
        explore_max_len=int(pc.explore_max_len),
    )


# -- the builders ------------------------------------------------------------


def rpsr_dqn_flagged(cfg: ExperimentConfig) -> bool:
    """Whether RPSR-DQN's filter is told which observations are absent (env.flicker > 0, algo.missing_obs=present)."""
    return cfg.env.flicker > 0 and cfg.algo.missing_obs == "present"


def rpsr_dqn(cfg: ExperimentConfig, env) -> AlgoSpec:
    """RPSR-DQN: explore, fit, refine, then the DQN on the filter's state."""
    encoder, prepare, parts = rpsr_dqn_agent.make(
        env,
        **_prepare_args(cfg),
        psr_input=str(cfg.algo.psr_input),
        input_norm=cfg.algo.dqn.input_norm == "explore",
        flagged=rpsr_dqn_flagged(cfg),
    )
    return AlgoSpec(cfg.algo.name, encoder, prepare, prepare_parts=parts)


def dqn_1frame(cfg: ExperimentConfig, env) -> AlgoSpec:
    """The DQN on the current observation."""
    return _normalized(AlgoSpec(cfg.algo.name, observation_encoder(), no_prepare), cfg, env)


dqn_full = dqn_1frame  # the same agent; the registry has its env made with the full observation


def dqn_kframes(cfg: ExperimentConfig, env) -> AlgoSpec:
    """The DQN on the last ``algo.kframes.k`` observations and actions."""
    return _normalized(
        AlgoSpec(cfg.algo.name, kframes_encoder(int(cfg.algo.kframes.k), env.act_dim), no_prepare), cfg, env
    )


def drqn(cfg: ExperimentConfig, env) -> AlgoSpec:
    """DRQN: the LSTM Q-network reads the raw (masked) observation."""
    dh = drqn_hyper(cfg)
    spec = AlgoSpec(
        cfg.algo.name, drqn_agent.input_encoder(dh.prev_action, env.act_dim), no_prepare, drqn_agent.learner_factory(dh)
    )
    return _normalized(spec, cfg, env)


def rpsp(cfg: ExperimentConfig, env) -> AlgoSpec:
    """RPSP: the filter prepared as for RPSR-DQN, then trained jointly with the policy."""
    return AlgoSpec(cfg.algo.name, *rpsp_agent.make(env, rh=rpsp_hyper(cfg), **_prepare_args(cfg)))


# name -> builder, for every algorithm of config.ALGORITHMS (tests/train/test_config.py checks both list the same).
BUILDERS: Mapping[str, Callable[[ExperimentConfig, object], AlgoSpec]] = types.MappingProxyType(
    {
        "rpsr_dqn": rpsr_dqn,
        "dqn_1frame": dqn_1frame,
        "dqn_kframes": dqn_kframes,
        "dqn_full": dqn_full,
        "drqn": drqn,
        "rpsp": rpsp,
    }
)


def build(cfg: ExperimentConfig, env) -> AlgoSpec:
    """The algorithm named by ``cfg.algo.name`` for ``env`` (a resolved config)."""
    if cfg.algo.name not in BUILDERS:
        raise ValueError(f"algo.name must be one of {list(ALGO_NAMES)}, got {cfg.algo.name!r}")
    return BUILDERS[cfg.algo.name](cfg, env)
