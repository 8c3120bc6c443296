"""Hydra config groups for experiments.run (a package so pkg:// lookups work when imported)."""
