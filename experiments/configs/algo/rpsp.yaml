# RPSP (SPEC section 9; Hefny et al. 2018): RPSR-DQN's filter (same prepare) trained
# jointly with a softmax policy by policy gradient plus the horizon prediction loss.
# null = the task default from rpsr_jax.train.config.TASK_DEFAULTS; algo.dqn.hidden,
# lr and gamma are the policy's (and its value baseline's).
defaults:
  - rpsr_dqn
  - _self_
name: rpsp
rpsp_rollout_len: 32     # env steps per env per update (>= psr.fut_len)
rpsp_pred_weight: 1.0    # weight of the filter's horizon prediction loss
rpsp_filter_lr: 1.0e-4   # Adam step of W_s2ex, W_s2oo, q0, W_h
