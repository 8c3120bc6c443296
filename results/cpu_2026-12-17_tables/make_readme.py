"""Writes the README's section of the paper's Tables 1 and 2 over the 2026-12-17 CPU runs (no figure typed).

    python -m experiments.table results/cartpole_cpu_2026-12-17/runs results/reacher_cpu_2026-12-17/runs \
        results/swimmer_cpu_2026-12-17/runs \
        --out results/cpu_2026-12-17_tables
    python results/cpu_2026-12-17_tables/make_readme.py
"""

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import cpu_readme  # noqa: E402  (results/cpu_readme.py)

if __name__ == "__main__":
    cpu_readme.write_combined(
        HERE,
        folders=["results/cartpole_cpu_2026-12-17", "results/reacher_cpu_2026-12-17", "results/swimmer_cpu_2026-12-17"],
        date="2026-12-17",
        section="## The paper's tables on the 2-core CPU (CartPole, Reacher, Swimmer)",
        before="## Results so far: Reacher on one H100 (not the full comparison)",
    )
