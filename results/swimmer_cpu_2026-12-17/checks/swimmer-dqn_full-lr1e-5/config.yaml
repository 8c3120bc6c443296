# config_hash: 232f9cd97f2dc76c
env:
  name: swimmer
  obs_mask: paper
  actions: paper
  max_steps: 1000
  num_envs: 1
algo:
  name: dqn_full
  psr:
    p: 10
    kw: 95.0
    past_len: 10
    fut_len: 10
    num_rff: 1000
    reg: 0.01
    scale_inputs: false
    explore_episodes: 50
    explore_max_len: 500
    refine: true
    refine_epochs: 100
    refine_lr: 0.0001
  dqn:
    hidden:
    - 50
    lr: 1.0e-05
    eps_min: 0.1
    batch_size: 32
    eps_decay_updates: 100000
    buffer_capacity: 50000
    target_sync: 1001
    learning_starts_episodes: 50
    gamma: 0.99
    replay_ratio: 1
  kframes: 4
  drqn_seq_len: 8
  drqn_burn_in: 0
  drqn_prev_action: true
  rpsp_rollout_len: 32
  rpsp_pred_weight: 1.0
  rpsp_filter_lr: 0.0001
train:
  episodes: 1000
  chunk_steps: 1000
  checkpoint_every: 10
  progress: true
  devices: null
  prepare_on: default
  cpu_devices: null
seeds: 8
seed: 0
budget: paper
run_dir: /work/s19runs/full-1000ep-lr1e-5
resume: false
overwrite: false
