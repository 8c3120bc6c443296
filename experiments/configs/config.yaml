# Top-level experiment config. The composed config is converted with
# rpsr_jax.train.config.from_dict, which validates every value.
defaults:
  - env: cartpole
  - algo: rpsr_dqn
  - _self_
  - override hydra/job_logging: none   # leave logging alone, write no log file

train:
  episodes: null         # per seed; null = task default
  chunk_steps: 1000
  checkpoint_every: 10
  progress: true
  devices: null          # devices the seeds are split over (must divide seeds); null = as many as divide them
  prepare_on: default    # default | cpu: exploration, fit and refinement on the host CPU devices, then train
  cpu_devices: null      # JAX CPU devices made of the host's cores; null = one per core unless XLA_FLAGS / JAX_NUM_CPU_DEVICES chose
  dry_run: false         # compile, print the compile time and the estimated peak memory, stop (writes nothing)
  memory_check: true     # stop before any work if the estimated peak memory exceeds what is available

seeds: 4               # 4 seeds split evenly over 1, 2 or 4 cores (one CPU device each: train.cpu_devices)
seed: 0
budget: cpu              # cpu: small CartPole budgets for a run of a few minutes on a 2-core CPU; paper: the SPEC budgets
run_dir: null            # null = runs/<env>-<algo>-<timestamp>
resume: false
overwrite: false

hydra:
  job:
    chdir: false
  output_subdir: null    # no .hydra/ folder; the run dir gets config.yaml itself
  run:
    dir: .               # nothing created by hydra for a single run
  sweep:
    # --multirun: one subdir per job under run_dir (or runs/multirun-<time>).
    dir: ${rpsr_or:${run_dir},runs/multirun-${now:%Y%m%d-%H%M%S}}
    subdir: ${hydra.job.num}-${env.name}-${algo.name}
