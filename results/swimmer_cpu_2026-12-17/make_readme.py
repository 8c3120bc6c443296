"""Writes this folder's README.md and the README's Swimmer CPU section from the run files (no figure typed).

    python -m experiments.table results/swimmer_cpu_2026-12-17/runs --out results/swimmer_cpu_2026-12-17/tables
    python results/swimmer_cpu_2026-12-17/make_readme.py
"""

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import cpu_readme  # noqa: E402  (results/cpu_readme.py)

# What else ran on the machine during a run (its wall time is then not a clean timing).
SHARED: dict[str, str] = {}

if __name__ == "__main__":
    cpu_readme.write(
        HERE, task="swimmer", title="Swimmer", date="2026-12-17", horizon=10,
        budget="`budget=paper`: 1,000 episodes of 1,000 steps a seed, one environment a seed and one gradient "
               "update an environment step; RPSR-DQN explores 50 random episodes of 500 steps, fits and "
               "refines up to 100 BPTT epochs first",
        section="## Results so far: Swimmer on the 2-core CPU (RPSR-DQN and DQN-1frame)", shared=SHARED,
        before="## Results so far: Reacher on the 2-core CPU", fixed_length=True)
