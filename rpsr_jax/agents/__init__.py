"""rpsr_jax.agents."""
