# RPSR-DQN (SPEC secs. 2-6). null = the task default from
# rpsr_jax.train.config.TASK_DEFAULTS; every other value is the SPEC's.
name: rpsr_dqn
kframes: 4        # used by dqn_kframes only
psr:
  p: null
  kw: null
  past_len: 10
  fut_len: 10
  num_rff: 1000
  reg: 0.01
  scale_inputs: false
  explore_episodes: null
  explore_max_len: null
  refine: true
  refine_epochs: null     # null = task default (100; 10 under budget=cpu on cartpole)
  refine_lr: 1.0e-4
  block_rows: 1024        # rows the fit holds at once: sets the preparation's memory
dqn:
  hidden: null
  lr: null
  eps_min: null
  batch_size: null
  eps_decay_updates: null  # null = task default (100000; 20000 under budget=cpu on cartpole)
  buffer_capacity: 50000
  target_sync: 1001
  learning_starts_episodes: 50
  gamma: 0.99
  replay_ratio: 1
