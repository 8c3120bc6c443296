"""Writes this folder's README.md and the README's CartPole section from the run files (no figure typed).

python -m experiments.table results/cartpole_cpu_2026-12-17/runs --out results/cartpole_cpu_2026-12-17/tables
python results/cartpole_cpu_2026-12-17/make_readme.py
"""

import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
import cpu_readme  # noqa: E402  (results/cpu_readme.py)

# What else ran on the machine during a run (its wall time is then not a clean timing).
SHARED = {
    "drqn": "DRQN (2026-12-17 02:27-03:28 UTC) shared the two cores with a CI run (`.ci/run`, 26 min) "
    "and a one-minute throughput benchmark, so its wall time overstates the run alone.",
}


def retimed_note() -> str:
    """RPSR-DQN re-timed after 2026-12-18's refinement speed-ups: the latest run of
    results/cartpole_cpu_2026-12-18_rpsr (its make_readme.py's RUNS)."""
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location(
        "cartpole_rpsr_2026_12_18", HERE.parent / "cartpole_cpu_2026-12-18_rpsr" / "make_readme.py"
    )
    later = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(later)
    run, _, code = later.RUNS[later.LATEST]
    if not (run / "summary.json").exists():
        return ""
    s = json.loads((run / "summary.json").read_text())
    l25 = s["across_seeds"]["last25_mean"]
    return (
        f"RPSR-DQN re-timed ({later.LATEST}) with {code}, the same command and machine: "
        f"{s['wall_seconds']:.0f} s, of which preparation {s['prepare_seconds']:.0f} s; last-25 mean "
        f"{l25['mean']:.4g} ± {l25['half_width']:.4g}. The tables above keep the 2026-12-17 run; "
        f"`results/cartpole_cpu_2026-12-18_rpsr/README.md` has it beside this one and the other 2026-12-18 runs."
    )


if __name__ == "__main__":
    cpu_readme.write(
        HERE,
        task="cartpole",
        title="CartPole",
        date="2026-12-17",
        horizon=10,
        budget="`budget=paper`: 5,000 episodes of at most 200 steps a seed; RPSR-DQN explores 1,000 random "
        "episodes, fits and refines up to 100 BPTT epochs first",
        section="## Results so far: CartPole on the 2-core CPU",
        shared=SHARED,
        notes=retimed_note(),
    )
