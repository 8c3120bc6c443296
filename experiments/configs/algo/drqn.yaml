# DRQN (SPEC section 9; Hausknecht and Stone 2015): the task's DQN with its first
# layer an LSTM, trained on replayed sequences. null = the task default from
# rpsr_jax.train.config.TASK_DEFAULTS.
defaults:
  - rpsr_dqn
  - _self_
name: drqn
drqn_seq_len: 8        # steps per replayed sequence the TD loss is taken on
drqn_burn_in: 0        # 0: each sequence starts from the zero carry; >0: warm-up steps, no loss
drqn_prev_action: true # the LSTM also sees the control vector that produced o_t
