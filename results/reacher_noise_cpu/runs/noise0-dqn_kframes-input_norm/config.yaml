# config_hash: da390b79d1d6553b
env:
  name: reacher
  obs_mask: paper
  actions: paper
  max_steps: 50
  num_envs: 1
  obs_noise: 0.0
algo:
  name: dqn_kframes
  dqn:
    hidden:
    - 50
    - 32
    lr: 0.0001
    eps_min: 0.0
    batch_size: 8
    eps_decay_updates: 100000
    buffer_capacity: 50000
    target_sync: 1001
    learning_starts_episodes: 50
    gamma: 0.99
    replay_ratio: 1
    loss: squared
    double: false
    input_norm: explore
  kframes:
    k: 4
train:
  episodes: 8000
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
budget: paper
run_dir: results/reacher_noise_cpu/runs/noise0-dqn_kframes-input_norm
resume: false
overwrite: true
