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
SHARED: dict[str, str] = {
    "dqn_kframes": "DQN-kframes ran in two processes: the first (2026-12-17, 15:23-15:52 UTC) was stopped at "
    "the end of that session after its checkpoint at episode 250; the second resumed it "
    "(`resume=true`, 16:36-18:10 UTC). Its checkpoints predate the elapsed time kept in "
    "checkpoints, so summary.json's wall_seconds is null and the row adds the first log's "
    "figures. From 16:46 to 16:54 UTC an 8-minute CartPole measurement of checkpoint cost ran "
    "beside the second process on the same 2 cores, so its wall time is not a clean timing.",
    "drqn": "DRQN ran in four processes, each stopped by SIGTERM a few seconds after a checkpoint had been "
    "committed and resumed from it (`resume=true`): 2026-12-17 18:11-19:16 UTC (to episode 280), "
    "19:37-20:04 (to 380), 21:53-22:19 (to 490) and 22:34 to 2026-12-18 00:08 UTC (to 1,000); their "
    "logs are `run-swimmer-drqn.part1.log` to `.part3.log` and `run-swimmer-drqn.log`. summary.json's "
    "wall_seconds adds each process's time up to its last checkpoint (kept in the checkpoints), so it "
    "leaves out the episodes run after a checkpoint and lost at each stop. For about 20 s from 21:53 UTC "
    "the DQN-full filing (`experiments.table`, the README scripts) ran beside the third process; the "
    "`device` tool's calls (packing the working tree) ran beside the second to fourth, and short "
    "`ls`/`tail` checks beside all four.",
    "rpsp": "RPSP ran in two processes: the first (2026-12-18, 00:10-01:15 UTC) was stopped by SIGTERM at the "
    "end of that session after its checkpoint at episode 720 had been committed; the second resumed it "
    "(`resume=true`, from 01:30 UTC). Their logs are `run-swimmer-rpsp.part1.log` and "
    "`run-swimmer-rpsp.log`. summary.json's wall_seconds adds each process's time up to its last "
    "checkpoint (kept in the checkpoints), so it leaves out the episodes lost at the stop. During the "
    "first process's first 10 minutes the DRQN filing's `git` commands, a `duplicates` check, a "
    "one-off `python3 -c` over a CSV and two `device` calls (packing the working tree) ran beside it, "
    "and at 00:36 UTC the README scripts for a few seconds; `device` calls ran beside the second "
    "process (starting 01:31, 01:36 and 01:48 UTC); short `ls`/`tail`/`grep` checks ran beside both.",
}


def _episodes(run: str) -> list[dict]:
    """The rows of `run`/episodes.csv."""
    import csv

    with open(HERE / run / "episodes.csv") as fh:
        return list(csv.DictReader(fh))


def greedy_note() -> str:
    """The DQN-full diagnostic (`greedy_check.py` -> tables/greedy_check.json, the runs' files), no figure typed."""
    import json
    import statistics

    g = json.loads((HERE / "tables" / "greedy_check.json").read_text())
    full_run, one_run = "runs/swimmer-dqn_full", "runs/swimmer-dqn_1frame"
    base, low, long = (
        "checks/swimmer-dqn_full-150ep",
        "checks/swimmer-dqn_full-150ep-lr1e-5",
        "checks/swimmer-dqn_full-lr1e-5",
    )

    def med(run: str) -> float:
        return statistics.median(g[run]["by_epsilon"]["0.0"]["max_q_at_start"])

    def q(run: str, spread: bool = False) -> str:
        row = g[run]["by_epsilon"]["0.0"]
        qs = row["max_q_at_start"]
        rng = f" (range {min(qs):.4g} to {max(qs):.4g})" if spread else ""
        return f"{med(run):.4g}{rng} against {statistics.median(row['discounted_return_from_start']):.3g}"

    def mean_return(run: str, lo: int, hi: int) -> str:
        return f"{statistics.mean(float(r['return']) for r in _episodes(run) if lo <= int(r['episode']) < hi):.3g}"

    def cell(run: str, metric: str) -> str:
        a = json.loads((HERE / run / "summary.json").read_text())["across_seeds"][metric]
        return f"{a['mean']:.4g} ± {a['half_width']:.3g} (n={a['n']})"

    full = g[full_run]
    assert all(g[r]["key"] == full["key"] and g[r]["gamma"] == full["gamma"] for r in (one_run, base, low, long))
    start = int(
        json.loads((HERE / full_run / "config.json").read_text())["config"]["algo"]["dqn"]["learning_starts_episodes"]
    )
    n = g[base]["episodes"]
    key = lambda r: (r["seed"], r["episode"], r["return"])  # noqa: E731
    same = [key(r) for r in _episodes(base)] == [key(r) for r in _episodes(full_run) if int(r["episode"]) < n]
    rows = [
        (f"DQN-full, lr {g[long]['lr']:g} (`checks/`)", long),
        ("DQN-full, the paper's lr 1e-4", full_run),
        ("DQN-1frame", one_run),
    ]
    table = "\n".join(f"| {name} | {cell(p, 'last25_mean')} | {cell(p, 'best')} |" for name, p in rows)
    return (
        "**DQN-full on Swimmer is no upper bound here: its Q-values diverged.** "
        "`python results/swimmer_cpu_2026-12-17/greedy_check.py` rolls each seed's final Q-network out for one "
        f"episode of {full['steps']:,} steps from a fresh reset with epsilon 0 (`tables/greedy_check.json`, the "
        "same rollout keys for every run; the final parameters are in `runs/swimmer-dqn_{full,1frame}/final_params.npz`). "
        f"The largest Q-value at the first state, median over the {full['seeds']} seeds, against the median "
        f"discounted return (gamma {full['gamma']}) then collected from that state: DQN-full {q(full_run, True)}; "
        f"DQN-1frame {q(one_run, True)}. DQN-full fell behind as soon as learning started: its across-seed "
        f"mean return over the 50 episodes after `learning_starts_episodes` is {mean_return(full_run, start, 2 * start)}, "
        f"DQN-1frame's {mean_return(one_run, start, 2 * start)} (the first 50 random-policy episodes are the same "
        "for both). Its observation adds the five velocities, unscaled as gymnasium gives them, to the three angles; "
        "the DQN settings are the paper's for every algorithm (squared TD loss, no input scaling). "
        f"Two short runs of {n} episodes (`checks/`, the same 8 seeds and config but `train.episodes={n}`, one "
        f"with `algo.dqn.lr={g[low]['lr']:g}`) look at its start. At the paper's learning rate "
        f"({g[base]['lr']:g}) the short run's episodes are "
        + (
            "identical to the paper-budget run's first ones (same config and seeds, CPU)"
            if same
            else "NOT identical to the paper-budget run's first ones"
        )
        + f"; after {n} episodes its median max Q at the first state is already {q(base)} (the discounted return "
        f"collected, as above). At lr {g[low]['lr']:g}: {q(low)}, and a mean return over episodes {n - 50}-{n - 1} "
        f"of {mean_return(low, n - 50, n)} against {mean_return(base, n - 50, n)}. So at the paper's learning rate "
        f"DQN-full's values run away within its first {n} episodes; the smaller rate keeps the median max Q at the "
        f"first state {med(base) / med(low):.3g} times lower there, still above the returns it collects. Both short "
        "runs ran on this 2-core CPU on 2026-12-18, one after the other (`logs/check-*.log`). "
        f"DQN-full at lr {g[long]['lr']:g} and the paper's budget ({g[long]['episodes']:,} episodes, otherwise "
        "the same command; `logs/check-swimmer-dqn_full-lr1e-5.log`) ends with a median max Q at the first "
        f"state of {q(long)}:\n\n| run (Swimmer, 8 seeds) | last-25 mean ± 95 % CI | best ± 95 % CI |\n"
        f"|---|---|---|\n{table}\n\nIt is a check of one setting, not a row of the paper's tables."
        + loss_note(g, base, med, q, mean_return)
    )


# What else ran on the machine during a TD-option run at the paper's budget (its wall time is then not a clean timing).
TD_SHARED = {
    "huber": "2026-12-22, 11:35-13:18 UTC; it was stopped (SIGSTOP) for about 4 minutes for clean compile "
    "measurements, and compile, training-step and test measurements of the library ran beside it on the same 2 cores",
    "double": "2026-12-22, 14:14-15:58 UTC; it was stopped (SIGSTOP) eight times, about 21 minutes in all, for clean "
    "compile and time-to-first-step measurements, and the library's tests, compile measurements and three default "
    "CartPole runs ran beside it on the same 2 cores",
}

LOSS_CHECKS = {
    "huber": "the Huber TD loss (`algo.dqn.loss=huber`)",
    "double": "double Q-learning (`algo.dqn.double=true`)",
}


def loss_note(g: dict, base: str, med, q, mean_return) -> str:
    """The Huber-loss and double-Q short runs beside the squared loss's (`run_loss_checks.sh`), where they ran."""
    runs = {k: f"{base}-{k}" for k in LOSS_CHECKS if f"{base}-{k}" in g}
    missing = [LOSS_CHECKS[k] for k in LOSS_CHECKS if k not in runs]
    n = g[base]["episodes"]
    parts = []
    if runs:
        assert all(g[r]["key"] == g[base]["key"] and g[r]["lr"] == g[base]["lr"] for r in runs.values())
        each = "; ".join(
            f"{LOSS_CHECKS[k]}: {q(r)}, {med(base) / med(r):.3g} times lower than the squared loss's, mean "
            f"return over episodes {n - 50}-{n - 1} {mean_return(r, n - 50, n)}"
            for k, r in runs.items()
        )
        parts.append(
            f"\n\nThe same short run of {n} episodes at the paper's learning rate ({g[base]['lr']:g}) with each "
            "TD option in turn (`bash results/swimmer_cpu_2026-12-17/run_loss_checks.sh`, `logs/check-*.log`; "
            f"the squared loss's run, above, ran at an earlier commit): median max Q at the first state against "
            f"the discounted return collected, as above, with {each} (squared loss: {q(base)}, "
            f"{mean_return(base, n - 50, n)})."
        )
    if missing:
        parts.append(f" Not run: {' and '.join(missing)}.")
    parts.append(full_loss_note(g, q))
    parts.append(" Input scaling (`algo.dqn.input_norm=explore`) was not tried on Swimmer.")
    return "".join(parts)


def full_loss_note(g: dict, q) -> str:
    """The TD options at the paper's budget (`run_loss_checks.sh full` -> `td_options/`) against the squared loss's
    paper-budget run: last-25 mean and best with 95 % CIs, two-sided Welch tests, and the greedy check."""
    import json
    import re

    from rpsr_jax.report.compare import welch

    base = "runs/swimmer-dqn_full"
    runs = {k: f"td_options/swimmer-dqn_full-{k}" for k in LOSS_CHECKS}
    done = {k: r for k, r in runs.items() if (HERE / r / "summary.json").is_file()}
    missing = [LOSS_CHECKS[k] for k in LOSS_CHECKS if k not in done]
    if not done:
        return f" At the paper's budget neither TD option was run ({' and '.join(missing)})."

    def summary(run: str) -> dict:
        return json.loads((HERE / run / "summary.json").read_text())

    def against(run: str, metric: str) -> str:
        s, b = summary(run), summary(base)
        a = s["across_seeds"][metric]
        w = welch(*([v[metric] for v in x["per_seed"].values()] for x in (s, b)))
        return f"{a['mean']:.4g} ± {a['half_width']:.3g} (p = {w['p']:.2g})"

    each = []
    for k, r in done.items():
        t = cpu_readme.time_v((HERE / "logs" / f"run-swimmer-dqn_full-{k}.log").read_text())
        greedy = f"; median max Q at the first state {q(r)}" if r in g else "; not in the greedy check"
        ran_in = re.search(r"run_dir=(\S+)", t.get("command", ""))
        moved = (
            f", run with `run_dir={ran_in[1]}` and moved here"
            if ran_in and ran_in[1] != (HERE / r).relative_to(HERE.parent.parent).as_posix()
            else ""
        )
        each.append(
            f"{LOSS_CHECKS[k]} (`{r}`{moved}, {t.get('wall', '?')} wall"
            + (f": {TD_SHARED[k]}" if k in TD_SHARED else "")
            + f"): last-25 mean {against(r, 'last25_mean')}, "
            f"best {against(r, 'best')}{greedy}"
        )
    b = summary(base)["across_seeds"]
    text = (
        "\n\nAt the paper's budget (1,000 episodes, the same 8 seeds and config; "
        "`bash results/swimmer_cpu_2026-12-17/run_loss_checks.sh full`, `logs/run-swimmer-dqn_full-*.log`): "
        + "; ".join(each)
        + ". p: two-sided Welch test against the squared loss's paper-budget run, whose last-25 mean is "
        f"{b['last25_mean']['mean']:.4g} ± {b['last25_mean']['half_width']:.3g}, "
        f"best {b['best']['mean']:.4g} ± {b['best']['half_width']:.3g}, median max Q at the first state {q(base)}."
    )
    if missing:
        text += f" Not run at the paper's budget: {' and '.join(missing)}."
    return text


if __name__ == "__main__":
    cpu_readme.write(
        HERE,
        task="swimmer",
        title="Swimmer",
        date="2026-12-17",
        horizon=10,
        budget="`budget=paper`: 1,000 episodes of 1,000 steps a seed, one environment a seed and one gradient "
        "update an environment step; RPSR-DQN explores 50 random episodes of 500 steps, fits and "
        "refines up to 100 BPTT epochs first",
        section="## Results so far: Swimmer on the 2-core CPU (RPSR-DQN, DQN-1frame, DQN-kframes, DQN-full, DRQN and RPSP)",
        shared=SHARED,
        before="## Results so far: Reacher on the 2-core CPU",
        fixed_length=True,
        notes=greedy_note(),
    )
