"""Writes this folder's README.md and the README's Reacher CPU section from the run files (no figure typed).

python -m experiments.table results/reacher_cpu_2026-12-17/runs --out results/reacher_cpu_2026-12-17/tables
python results/reacher_cpu_2026-12-17/make_readme.py
"""

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import cpu_readme  # noqa: E402  (results/cpu_readme.py)

# What else ran on the machine during a run (its wall time is then not a clean timing).
SHARED = {
    "dqn_1frame": "DQN-1frame (2026-12-17 05:19-05:32 UTC) shared the cores for a few minutes with short "
    "DRQN micro-benchmarks (one process at a time, about a minute each), so its wall time "
    "somewhat overstates the run alone.",
}

if __name__ == "__main__":
    cpu_readme.write(
        HERE,
        task="reacher",
        title="Reacher",
        date="2026-12-17",
        horizon=10,
        budget="`budget=paper`: 8,000 episodes of 50 steps a seed, one environment a seed and one gradient "
        "update an environment step; RPSR-DQN explores 50 random episodes of 500 steps (Reacher's "
        "time limit lifted), fits and refines up to 100 BPTT epochs first",
        section="## Results so far: Reacher on the 2-core CPU",
        shared=SHARED,
        before="## Results so far: CartPole on the 2-core CPU",
        fixed_length=True,
    )
