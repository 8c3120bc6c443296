"""rpsr_jax.train."""
