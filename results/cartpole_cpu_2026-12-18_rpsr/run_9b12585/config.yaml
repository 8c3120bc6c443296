# config_hash: 708431f399b269d1
env:
  name: cartpole
  obs_mask: paper
  actions: paper
  max_steps: 200
  num_envs: 1
algo:
  name: rpsr_dqn
  psr:
    p: 20
    kw: 90.0
    past_len: 10
    fut_len: 10
    num_rff: 1000
    reg: 0.01
    scale_inputs: false
    explore_episodes: 1000
    explore_max_len: 200
    refine: true
    refine_epochs: 100
    refine_lr: 0.0001
  dqn:
    hidden:
    - 40
    lr: 0.001
    eps_min: 0.1
    batch_size: 64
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
  episodes: 5000
  chunk_steps: 1000
  checkpoint_every: 10
  progress: true
  devices: null
  prepare_on: default
  cpu_devices: null
seeds: 8
seed: 0
budget: paper
run_dir: /tmp/paper_9b12585
resume: false
overwrite: false
