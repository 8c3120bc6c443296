"""The README of a folder of paper-budget CPU runs.

Every figure is read from the run files (`runs/<task>-<algo>/summary.json`,
`config.json`, `filter_errors.json`), the tables `python -m experiments.table`
wrote (`tables/`) and the GNU `time -v` lines at the end of each run's log
(`logs/run-<task>-<algo>.log`); nothing is typed. A folder's `make_readme.py`
calls `write(...)` with what differs between tasks (the budget's wording, what
else shared the machine during a run).
"""

from __future__ import annotations

import json
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
ORDER = ["rpsr_dqn", "dqn_1frame", "dqn_kframes", "dqn_full", "drqn", "rpsp"]


def time_v(log: str) -> dict:
    """Peak RSS, wall time (h:mm:ss) and the command from GNU time -v's lines at the end of a run log."""
    out = {}
    m = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", log)
    if m:
        out["wall"] = m[1]
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", log)
    if m:
        out["rss_gib"] = int(m[1]) / 2**20
    m = re.search(r"Command being timed: \"(.*)\"", log)
    if m:
        out["command"] = m[1]
    return out


def span(values) -> str:
    """``min-max`` of the values, or the one value when they are all equal."""
    lo, hi = min(values), max(values)
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


def seed_counts(here: pathlib.Path) -> str:
    """The runs' seed counts, from their config.json (e.g. "8")."""
    counts = {json.loads(c.read_text())["config"]["seeds"] for c in sorted(here.glob("runs/*/config.json"))}
    return " or ".join(str(n) for n in sorted(counts))


def first_part(log: str) -> tuple[float, int, float] | None:
    """(preparation s, episodes, progress-bar s at them) from the log of a run's killed first process.

    The bar starts after the preparation and is updated after each chunk's checkpoint, so its
    last reading is that process's training time up to its last checkpoint (or just after it).
    """
    prep = re.search(r"prepared in ([0-9.]+) s", log)
    bars = re.findall(r"\| (\d+)/\d+ \[(?:(\d+):)?(\d+):(\d+)<", log)
    if not prep or not bars:
        return None
    n, h, m, sec = bars[-1]
    return float(prep[1]), int(n), 3600 * int(h or 0) + 60 * int(m) + int(sec)


def wall(here: pathlib.Path, task: str, algo: str, s: dict) -> str:
    """The run table's "wall time (preparation)" cell: summary.json's, or for a run resumed from a
    checkpoint written before checkpoints kept the elapsed time (wall_seconds null), the resumed
    process's time plus what the first process's log (logs/run-<task>-<algo>.part1.log) shows of
    its time up to the checkpoint."""
    if s.get("wall_seconds") is not None:
        prep = f" ({s['prepare_seconds']:.0f} s)" if s.get("prepare_seconds") else ""
        return f"{s['wall_seconds']:.0f} s{prep}"
    this = f"{s['wall_seconds_this_process']:.0f} s resumed at chunk {s['resumed_at_chunk']}"
    part = here / "logs" / f"run-{task}-{algo}.part1.log"
    got = first_part(part.read_text()) if part.is_file() else None
    if got is None:
        return this + " (the first process's time is not known)"
    prep, n, bar = got
    return (
        f"&ge; {s['wall_seconds_this_process'] + prep + bar:.0f} s: {this}, after a first process's "
        f"{prep:.0f} s of preparation and {bar:.0f} s to episode {n} (`logs/{part.name}`; its time "
        f"before the preparation is not in the log)"
    )


def runs(here: pathlib.Path, task: str, shared: dict[str, str]) -> tuple[str, list[str]]:
    """The table of runs (episodes, env steps, wall time, RSS, command) and the algorithms found."""
    rows = [
        "| run | episodes a seed | env steps a seed (min-max) | wall time (preparation) | peak RSS | command |",
        "|---|---|---|---|---|---|",
    ]
    found = []
    for algo in ORDER:
        d = here / "runs" / f"{task}-{algo}"
        if not (d / "summary.json").is_file():
            continue
        s = json.loads((d / "summary.json").read_text())
        t = time_v((here / "logs" / f"run-{task}-{algo}.log").read_text())
        steps = [int(v) for v in s["env_steps_per_seed"].values()]
        eps = json.loads((d / "config.json").read_text())["config"]["train"]["episodes"]
        cmd = re.sub(r"^timeout \d+ ", "", t.get("command", "?"))  # the runs' own time limits
        # the run directory as this folder holds it, not the path of the machine it ran on
        cmd = re.sub(r"run_dir=\S+", f"run_dir=runs/{task}-{algo}", cmd)
        rows.append(
            f"| {task}-{algo} | {eps} | {span(steps)} | {wall(here, task, algo, s)} | "
            f"{t.get('rss_gib', float('nan')):.1f} GiB | `{cmd}` |"
        )
        found.append(algo)
    notes = [shared[a] for a in found if a in shared]
    return "\n".join(rows) + ("\n\n" + "\n".join(notes) if notes else ""), found


def refine_line(here: pathlib.Path, task: str, horizon: int) -> str:
    """What RPSR-DQN's refinement did, from its filter_errors.json ('' if there is no such run)."""
    path = here / "runs" / f"{task}-rpsr_dqn" / "filter_errors.json"
    if not path.is_file():
        return ""
    f = json.loads(path.read_text())
    ep = f["refine_epochs"]
    b, a = f["before_refine"]["horizon"], f["after_refine"]["horizon"]
    med = lambda v: sorted(v)[len(v) // 2]
    n = len(ep)
    return (
        f"RPSR-DQN's filter (`runs/{task}-rpsr_dqn/filter_errors.json`): {span(f['usable_episodes'])}"
        f" usable exploration episodes of {max(f['explore_episodes']):,} a seed; "
        f"refinement stopped after "
        f"{span(ep)} epochs, each seed on its own (on the CPU the seeds are a scan, `loop.over_seeds`, so a "
        f"device's preparation time is the sum of its seeds'); the {horizon}-step "
        f"horizon prediction error fell from a median of {med(b):.2g} to {med(a):.2g} over the {n} seeds "
        f"(holding the last observation: {med(f['after_refine']['horizon_persistence']):.2g})."
    )


def epsilon_line(here: pathlib.Path, task: str) -> str:
    """Where the epsilon schedule ends, in episodes, for a task whose episodes all have the same length."""
    c = json.loads((here / "runs" / f"{task}-rpsr_dqn" / "config.json").read_text())["config"]
    d, env = c["algo"]["dqn"], c["env"]
    per_episode = env["max_steps"] * d["replay_ratio"]  # updates a seed makes per episode of each env
    end = d["learning_starts_episodes"] + d["eps_decay_updates"] / per_episode
    return (
        f"Every {task} episode lasts {env['max_steps']} steps, so the DQN-family algorithms' epsilon "
        f"schedule (from 1 to {d['eps_min']:g} over {d['eps_decay_updates']:,} updates, after "
        f"{d['learning_starts_episodes']} episodes, {d['replay_ratio']} update a step) ends at episode "
        f"{end:,.0f}: until then the curves mostly follow the schedule, and the episodes to the threshold "
        f"below measure it as much as the algorithms."
    )


def claims(here: pathlib.Path, task: str) -> str:
    """The task's lines of tables/claims.md: the verdict per claim and its first two tests."""
    text = (here / "tables" / "claims.md").read_text()
    keep = []
    for block in text.split("\n## ")[1:]:
        title, _, body = block.partition("\n")
        lines = body.splitlines()
        at = [i for i, l in enumerate(lines) if l.startswith(f"- {task}:")]
        if at:
            keep.append(f"- {title}: {lines[at[0]][len(f'- {task}: ') :]}")
            keep += [l for l in lines[at[0] + 1 :] if l.startswith("  - ")][:2]  # its tests, if any
    return "\n".join(keep)


def write(
    here: pathlib.Path,
    *,
    task: str,
    title: str,
    date: str,
    budget: str,
    horizon: int,
    section: str,
    shared: dict[str, str] | None = None,
    before: str = "## Layout",
    fixed_length: bool = False,
    notes: str = "",
) -> None:
    """Writes `here`/README.md (the project README's summary is results/make_summary.py's).

    ``fixed_length``: the task's episodes never end early (Reacher), so where the epsilon
    schedule ends is stated in episodes. ``notes``: Markdown put after the claims in both
    (built by the caller from files, no figure typed).
    """
    shared = shared or {}
    rel = here.relative_to(ROOT).as_posix()
    table, found = runs(here, task, shared)
    t2 = (here / "tables" / "table2.md").read_text().strip()
    t1 = (here / "tables" / "table1.md").read_text().strip()
    names = ", ".join(found)
    refine = refine_line(here, task, horizon)
    seeds = seed_counts(here)
    figure = f"{title}: running mean of 25 episodes, mean and 95 % band over {seeds} seeds"
    text = f"""# {title} on the 2-core CPU at the paper's budget ({date})

Machine: this project's 2-core x86_64 CPU (no GPU, 24 GiB, jax 0.10.2 on the CPU), {date},
the seeds split over 2 CPU devices (`train.cpu_devices`' default, one per core), one run at a
time. Runs: {names}; {seeds} seeds each, the paper's budget ({budget}). Each command was run under GNU `time -v` and a time limit (`timeout`, not shown below; `logs/`).

{table}
{chr(10) + refine + chr(10) if refine else ""}
Tables (`python -m experiments.table {rel}/runs --out {rel}/tables`):

{t2}

{t1}

{epsilon_line(here, task) + chr(10) + chr(10) if fixed_length else ""}{(here / "tables" / "speed.md").read_text().strip()}

The paper's claims ([docs/method.md](../../docs/method.md#metrics)) on {title} (`tables/claims.md`, Welch's t-test, level 0.05):

{claims(here, task)}
{chr(10) + notes.strip() + chr(10) if notes else ""}
![{figure}](tables/curves_{task}_episodes.png)

Generated by `python {rel}/make_readme.py` from the run files.
"""
    (here / "README.md").write_text(text)


def claim_summary(here: pathlib.Path) -> str:
    """A table of the claims in `here`/comparison.json: per claim and task, the verdict and each test's p."""
    side = {"less": "lower", "greater": "higher"}
    rows = ["| claim | task | verdict | tests (one-sided Welch p, its alternative) |", "|---|---|---|---|"]
    for c in json.loads((here / "comparison.json").read_text())["claims"]:
        verdict = c["verdict"] + (f" ({c['reason']})" if c["reason"] else "")
        tests = "; ".join(
            f"{t['metric']}: {t['verdict']} (p = {t['p']:.3g} for RPSR-DQN {side[t['alternative']]})"
            for t in c["tests"]
        )
        rows.append(f"| Claim {c['claim']}: {c['statement']} | {c['task']} | {verdict} | {tests} |")
    return "\n".join(rows)


def write_combined(here: pathlib.Path, *, folders: list[str], date: str, section: str, before: str) -> None:
    """`here`/README.md: the paper's Tables 1 and 2 over several task folders' CPU runs.

    ``here`` holds ``python -m experiments.table <folder>/runs ... --out here``'s output.
    """
    rel = here.relative_to(ROOT).as_posix()
    seeds = " or ".join(sorted({seed_counts(ROOT / f) for f in folders}))
    links = ", ".join(f"[`{f}/`]({f}/README.md)" for f in folders)
    cmd = "python -m experiments.table " + " ".join(f"{f}/runs" for f in folders) + f" --out {rel}"
    block = f"""# {section.lstrip("# ")}

The paper's Tables 1 and 2 over every run at the paper's budget on this project's 2-core CPU
({date}, {seeds} seeds a run; commands, wall times and per-episode CSVs in {links}), regenerated by

```bash
{cmd}
```

{(here / "table2.md").read_text().strip()}

{(here / "table1.md").read_text().strip()}

Where the paper's claims ([docs/method.md](../../docs/method.md#metrics)) stand on these runs (`{rel}/claims.md` has every test;
Welch's t-test, level 0.05). A "beats" or "faster" claim holds where the one-sided test in its
direction has p < 0.05 (claims 3-5 need both tests); claim 2, "at least as high", holds unless
RPSR-DQN is significantly lower, so its p is that of "RPSR-DQN lower":

{claim_summary(here)}

Generated by `python {rel}/make_readme.py` from the tables.
"""
    (here / "README.md").write_text(block)
