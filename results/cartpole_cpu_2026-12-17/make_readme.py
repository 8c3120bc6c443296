"""Writes this folder's README.md and the README's CartPole section from the run files (no figure typed).

    python -m experiments.table results/cartpole_cpu_2026-12-17/runs --out results/cartpole_cpu_2026-12-17/tables
    python results/cartpole_cpu_2026-12-17/make_readme.py
"""

import json
import pathlib
import re

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
ORDER = ["rpsr_dqn", "dqn_1frame", "dqn_kframes", "dqn_full", "drqn", "rpsp"]
SECTION = "## Results so far: CartPole on the 2-core CPU"
# What else ran on the machine during a run (its wall time is then not a clean timing).
SHARED = {
    "drqn": "DRQN (2026-12-17 02:27-03:28 UTC) shared the two cores with a CI run (`.ci/run`, 26 min) "
            "and a one-minute throughput benchmark, so its wall time overstates the run alone.",
}


def _time_v(log: str) -> dict:
    """Wall time and peak RSS from GNU time -v's lines at the end of a run log."""
    out = {}
    m = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): ([\d:.]+)", log)
    if m:
        parts = [float(x) for x in m[1].split(":")]
        out["elapsed_s"] = sum(p * 60 ** i for i, p in enumerate(reversed(parts)))
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", log)
    if m:
        out["rss_gib"] = int(m[1]) / 2 ** 20
    m = re.search(r"Command being timed: \"(.*)\"", log)
    if m:
        out["command"] = m[1]
    return out


def runs():
    rows = ["| run | episodes a seed | env steps a seed (min-max) | wall time (preparation) | peak RSS | command |",
            "|---|---|---|---|---|---|"]
    found = []
    for algo in ORDER:
        d = HERE / "runs" / f"cartpole-{algo}"
        if not (d / "summary.json").is_file():
            continue
        s = json.loads((d / "summary.json").read_text())
        t = _time_v((HERE / "logs" / f"run-cartpole-{algo}.log").read_text())
        steps = [int(v) for v in s["env_steps_per_seed"].values()]
        eps = json.loads((d / "config.json").read_text())["config"]["train"]["episodes"]
        prep = f" ({s['prepare_seconds']:.0f} s)" if s.get("prepare_seconds") else ""
        cmd = re.sub(r"^timeout \d+ ", "", t.get("command", "?"))  # the runs' own time limits
        rows.append(f"| cartpole-{algo} | {eps} | {min(steps)}-{max(steps)} | {s['wall_seconds']:.0f} s{prep} | "
                    f"{t.get('rss_gib', float('nan')):.1f} GiB | `{cmd}` |")
        found.append(algo)
    notes = [SHARED[a] for a in found if a in SHARED]
    return "\n".join(rows) + ("\n\n" + "\n".join(notes) if notes else ""), found


def refine_line():
    f = json.loads((HERE / "runs" / "cartpole-rpsr_dqn" / "filter_errors.json").read_text())
    ep = f["refine_epochs"]
    b, a = f["before_refine"]["horizon"], f["after_refine"]["horizon"]
    med = lambda v: sorted(v)[len(v) // 2]
    return (f"RPSR-DQN's filter (`runs/cartpole-rpsr_dqn/filter_errors.json`): {min(f['usable_episodes'])}-"
            f"{max(f['usable_episodes'])} usable exploration episodes of 1,000 a seed; refinement stopped after "
            f"{min(ep)}-{max(ep)} epochs, each seed on its own (on the CPU the seeds are a scan, `loop.over_seeds`, so a "
            f"device's preparation time is the sum of its seeds'); the 10-step "
            f"horizon prediction error fell from a median of {med(b):.2g} to {med(a):.2g} over the 8 seeds "
            f"(holding the last observation: {med(f['after_refine']['horizon_persistence']):.2g}).")


def claims(found):
    text = (HERE / "tables" / "claims.md").read_text()
    keep = []
    for block in text.split("\n## ")[1:]:
        title, _, body = block.partition("\n")
        lines = body.splitlines()
        at = [i for i, l in enumerate(lines) if l.startswith("- cartpole:")]
        if at:
            keep.append(f"- {title}: {lines[at[0]][len('- cartpole: '):]}")
            keep += [l for l in lines[at[0] + 1:] if l.startswith("  - ")][:2]  # its tests, if any
    return "\n".join(keep)


def main():
    table, found = runs()
    t2 = (HERE / "tables" / "table2.md").read_text().strip()
    t1 = (HERE / "tables" / "table1.md").read_text().strip()
    names = ", ".join(found)
    text = f"""# CartPole on the 2-core CPU at the paper's budget (2026-12-17)

Machine: this project's 2-core x86_64 CPU (no GPU, 24 GiB, jax 0.10.2 on the CPU), 2026-12-17,
the seeds split over 2 CPU devices (`train.cpu_devices`' default, one per core), one run at a
time. Runs: {names}; 8 seeds each, the paper's budget (`budget=paper`: 5,000 episodes of at most
200 steps a seed; RPSR-DQN explores 1,000 random episodes, fits and refines up to 100 BPTT
epochs first). Each command was run under GNU `time -v` and a time limit (`timeout`, not shown below; `logs/`).

{table}

{refine_line()}

Tables (`python -m experiments.table results/cartpole_cpu_2026-12-17/runs --out results/cartpole_cpu_2026-12-17/tables`):

{t2}

{t1}

{(HERE / "tables" / "speed.md").read_text().strip()}

Claims of SPEC section 8 on CartPole (`tables/claims.md`, Welch's t-test, level 0.05):

{claims(found)}

![CartPole: running mean of 25 episodes, mean and 95 % band over 8 seeds](tables/curves_cartpole_episodes.png)

Generated by `python results/cartpole_cpu_2026-12-17/make_readme.py` from the run files.
"""
    (HERE / "README.md").write_text(text)
    section = f"""{SECTION}

The paper's CartPole budget, 8 seeds a run, on this project's 2-core CPU (2026-12-17),
runs {names}: [`results/cartpole_cpu_2026-12-17/`](results/cartpole_cpu_2026-12-17/README.md)
has the commands, logs, per-episode CSVs and claims.

{table}

{t2}

Claims on CartPole:

{claims(found)}

![CartPole: running mean of 25 episodes, mean and 95 % band over 8 seeds](results/cartpole_cpu_2026-12-17/tables/curves_cartpole_episodes.png)

"""
    readme = (ROOT / "README.md").read_text()
    if SECTION in readme:
        start = readme.index(SECTION)
        end = readme.index("\n## ", start + 3) + 1
        readme = readme[:start] + section + readme[end:]
    else:
        at = readme.index("## Layout")
        readme = readme[:at] + section + readme[at:]
    (ROOT / "README.md").write_text(readme)


if __name__ == "__main__":
    main()
