# config_hash: 5199a46f4b18672b
env:
  name: popgym
  obs_mask: paper
  actions: paper
  max_steps: null
  num_envs: 1
  obs_noise: 0.0
  task: NoisyPositionOnlyPendulumEasy
  flicker: 0.0
algo:
  name: rpsr_dqn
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
  psr:
    p: 20
    kw: 90.0
    past_len: 10
    fut_len: 10
    num_rff: 1000
    reg: 0.01
    scale_inputs: none
    explore_episodes: 1000
    explore_max_len: 200
    refine: true
    refine_epochs: 100
    refine_lr: 0.0001
    refine_growth: null
    refine_batch: 1
    block_rows: 1024
  psr_input: q
  missing_obs: present
train:
  episodes: null
  env_steps: 500000
  chunk_steps: 1000
  checkpoint_every: 10
  prepare_checkpoint_every: 10
  progress: false
  devices: null
  prepare_on: default
  cpu_devices: null
  dry_run: false
  memory_check: true
seeds: 8
seed: 0
budget: popgym
run_dir: results/popgym_cpu/runs/NoisyPositionOnlyPendulumEasy-rpsr_dqn
resume: false
overwrite: true
