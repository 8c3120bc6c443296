# config_hash: b16905c1fe35b5e0
env:
  name: swimmer
  obs_mask: paper
  actions: paper
  max_steps: 1000
  num_envs: 1
  obs_noise: 0.0
algo:
  name: dqn_full
  dqn:
    hidden:
    - 50
    lr: 0.0001
    eps_min: 0.1
    batch_size: 32
    eps_decay_updates: 100000
    buffer_capacity: 50000
    target_sync: 1001
    learning_starts_episodes: 50
    gamma: 0.99
    replay_ratio: 1
    loss: squared
    double: true
    input_norm: none
train:
  episodes: 1000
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
run_dir: results/swimmer_cpu_2026-12-17/td_options/swimmer-dqn_full-double
resume: false
overwrite: true
