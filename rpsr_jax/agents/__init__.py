"""rpsr_jax.agents: the DQN agent, its encoders (RPSR-DQN's filter, frames) and the other baselines.

What a user calls:

  make_agent           the DQN agent on an encoder's state: init(key, enc_params), step(state)
  AgentHyper           the DQN's hyperparameters (network, learning rate, epsilon, replay, target sync)
  AgentState           the agent's whole training state for one seed (a pytree)
  Encoder              an agent-state encoder: init, update, features
  observation_encoder  the current observation as the state (DQN-1frame, DQN-full)
  kframes_encoder      the last k observations and actions (DQN-kframes)
  psr_encoder          the predictive state filter's state (RPSR-DQN)
  DRQNHyper            DRQN's sequence length, burn-in and input
  RPSPHyper            RPSP's rollout length, prediction weight and filter step
  PSREnv               an environment whose observation is a fitted filter's state
"""

from rpsr_jax._lazy import exports

_EXPORTS = {
    "make_agent": "rpsr_jax.agents.dqn_agent",
    "AgentHyper": "rpsr_jax.agents.dqn_agent",
    "AgentState": "rpsr_jax.agents.dqn_agent",
    "Encoder": "rpsr_jax.agents.encoders",
    "observation_encoder": "rpsr_jax.agents.encoders",
    "kframes_encoder": "rpsr_jax.agents.encoders",
    "psr_encoder": "rpsr_jax.agents.encoders",
    "DRQNHyper": "rpsr_jax.agents.drqn",
    "RPSPHyper": "rpsr_jax.agents.rpsp",
    "PSREnv": "rpsr_jax.agents.psr_env",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = exports(__name__, _EXPORTS)
