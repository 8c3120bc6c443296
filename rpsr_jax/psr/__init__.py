"""rpsr_jax.psr."""
