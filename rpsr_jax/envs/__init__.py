"""rpsr_jax.envs."""
