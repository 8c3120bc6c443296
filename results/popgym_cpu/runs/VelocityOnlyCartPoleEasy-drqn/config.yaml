# config_hash: 87983182928f52cf
env:
  name: popgym
  obs_mask: paper
  actions: paper
  max_steps: null
  num_envs: 1
  obs_noise: 0.0
  task: VelocityOnlyCartPoleEasy
  flicker: 0.0
algo:
  name: drqn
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
    loss: squared
    double: false
    input_norm: none
  drqn:
    seq_len: 8
    burn_in: 0
    prev_action: true
train:
  episodes: null
  env_steps: 500000
  chunk_steps: 1000
  checkpoint_every: 10
  progress: false
  devices: null
  prepare_on: default
  cpu_devices: null
  dry_run: false
  memory_check: true
seeds: 8
seed: 0
budget: popgym
run_dir: results/popgym_cpu/runs/VelocityOnlyCartPoleEasy-drqn
resume: false
overwrite: true
