# The primary config of `python -m experiments.run`: the schema and the config groups it selects.
# Every option's type, default and allowed values are in the schema (rpsr_jax/train/config.py,
# registered in Hydra's ConfigStore by experiments.run); docs/configuration.md lists them.
defaults:
  - experiment      # rpsr_jax.train.config.ExperimentConfig
  - env: cartpole   # a task: env=<name>
  - algo: rpsr_dqn  # an algorithm, each its own config group: algo=<name>
  - _self_
  - override hydra/job_logging: none   # leave logging alone, write no log file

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
  help:
    app_name: experiments.run
    header: |-
      ${hydra.help.app_name}: train an agent (RPSR-DQN or a baseline) on a partially observable task.

      Every option, with its type, default, per-task default and allowed values: docs/configuration.md

          python -m experiments.run                          # RPSR-DQN, partially observable CartPole
          python -m experiments.run env=reacher seeds=8 budget=paper
          python -m experiments.run algo=dqn_kframes algo.kframes.k=2
          python -m experiments.run run_dir=runs/x resume=true
    footer: |-
      Powered by Hydra (https://hydra.cc); --hydra-help shows Hydra's own options.
    template: |-
      ${hydra.help.header}

      == Configuration groups ==
      Select one option of each (group=option):

      $APP_CONFIG_GROUPS

      == Config ==
      The composed config (override any value: key=value; reference: docs/configuration.md):

      $CONFIG

      ${hydra.help.footer}
