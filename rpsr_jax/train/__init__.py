"""rpsr_jax.train: the training loop, its configuration, run directory, checkpoints and devices.

What a user calls (the CLI, ``python -m experiments.run``, wraps them):

  train             run (or resume) one experiment into a run directory; returns its summary
  dry_run           compile the run's programs and return the memory estimate, without training
  ExperimentConfig  the typed experiment configuration (docs/configuration.md)
  from_dict         an ExperimentConfig from a nested dict, validated
  resolve           fill the task defaults into a config's unset fields
  config_hash       the hash that ties checkpoints to a config
  RunDir            a run directory: config, episodes.csv, summary.json
  Checkpointer      orbax checkpoints of the whole training state
"""

from rpsr_jax._lazy import exports

_EXPORTS = {
    "train": "rpsr_jax.train.loop",
    "dry_run": "rpsr_jax.train.loop",
    "ExperimentConfig": "rpsr_jax.train.config",
    "from_dict": "rpsr_jax.train.config",
    "resolve": "rpsr_jax.train.config",
    "config_hash": "rpsr_jax.train.config",
    "RunDir": "rpsr_jax.train.results",
    "Checkpointer": "rpsr_jax.train.checkpoint",
}
__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = exports(__name__, _EXPORTS)
