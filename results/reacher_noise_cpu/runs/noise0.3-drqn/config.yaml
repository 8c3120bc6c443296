# config_hash: a36ad79695e1ba01
env:
  name: reacher
  obs_mask: paper
  actions: paper
  max_steps: 50
  num_envs: 1
  obs_noise: 0.3
algo:
  name: drqn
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
    input_norm: none
  drqn:
    seq_len: 8
    burn_in: 0
    prev_action: true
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
run_dir: results/reacher_noise_cpu/runs/noise0.3-drqn
resume: false
overwrite: true
