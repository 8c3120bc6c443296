# dqn_full (SPEC section 9): the same DQN as RPSR-DQN on another agent state.
# null = the task default from rpsr_jax.train.config.TASK_DEFAULTS.
defaults:
  - rpsr_dqn
  - _self_
name: dqn_full
