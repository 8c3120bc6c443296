"""rpsr_jax: RPSR-DQN (predictive state filters feeding deep Q-networks) in JAX.

Layers, each importing only those below it:
  rpsr_jax.train   the chunked training loop, seeds, checkpoints, metrics
  rpsr_jax.agents  networks, replay, the DQN update, RPSR-DQN and the baselines
  rpsr_jax.envs    partially observable CartPole, Swimmer, Reacher (brax-style)
  rpsr_jax.psr     features, two-stage regression, the kernel-Bayes filter, BPTT
"""

__version__ = "0.1.0"
