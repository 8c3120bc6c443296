# The reacher task (SPEC sec. 7). null = the task default from
# rpsr_jax.train.config.TASK_DEFAULTS (the one table of per-task values).
name: reacher
obs_mask: paper      # paper | full | [explicit, indices]
actions: paper       # paper | authors
max_steps: null
num_envs: 1
