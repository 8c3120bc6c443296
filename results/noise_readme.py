"""Writes results/<task>_noise_cpu's tables and README.md from its run files (no figure typed).

A task at the paper's budget, 8 seeds, on this project's 2-core CPU, with
observation noise (``env.obs_noise``) and the Q-input variants, beside the
noiseless paper-setting runs of results/<task>_cpu_2026-12-17.

    bash results/run_noise.sh cartpole                     # the runs (skips finished ones)
    python results/noise_readme.py cartpole --probe        # tables/, the read-out probe and README.md

``--probe`` first runs noise_probe.py over the RPSR-DQN runs whose filters are on disk
(``final_params.npz``, not committed); without it the committed tables/probe.* are used.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import re
import subprocess
import sys

RESULTS = pathlib.Path(__file__).resolve().parent
ROOT = RESULTS.parent
sys.path.insert(0, str(ROOT))
BASELINES = ("rpsr_dqn", "dqn_1frame", "dqn_kframes", "drqn")
TITLES = {"cartpole": "CartPole", "swimmer": "Swimmer", "reacher": "Reacher"}
# What else ran on the machine during a run (its wall time is then not a clean timing), per task.
SHARED = {
    "cartpole": {
        "noise0-dqn_kframes-input_norm": "the Swimmer greedy check (`results/swimmer_cpu_2026-12-17/greedy_check.py`, "
        "22:22-22:34 UTC) ran beside this run from its 15th second to its end",
        "noise0-rpsr_dqn-input_norm": "the Swimmer greedy check ran beside this run's first 8 minutes",
        "noise0.1-dqn_kframes": "`probe.py` (22:44:24-22:45:33 UTC) ran beside this run's last 10 seconds",
        "noise0.1-rpsr_dqn": "`probe.py` ran beside its first minute, and this folder's README scripts for about a minute twice",
        "noise0.1-rpsr_dqn-input_norm": "the Reacher run `noise0.3-rpsr_dqn` (results/reacher_noise_cpu) ran beside "
        "this run for its whole length, and small trials of `benchmarks/dqn_peer.py` from 23:38 to 23:54 UTC",
        "noise0.1-dqn_kframes-input_norm": "the Reacher run `noise0.3-rpsr_dqn` ran beside this run for its whole length",
        "noise0.1-rpsr_dqn-q_obs": "the Reacher runs `noise0.3-rpsr_dqn` and `noise0.3-dqn_kframes` ran beside this "
        "run for its whole length, and the Reacher probe from 00:22 to 00:40 UTC",
        "noise0-rpsr_dqn-q_obs": "the Reacher runs `noise0.3-dqn_kframes` and `noise0.3-rpsr_dqn-q_obs` ran beside this "
        "run for its whole length, and the Reacher probe until 00:40 UTC; the run was stopped (SIGSTOP) from "
        "00:50:21 to 00:52:04 UTC while `benchmarks/dqn_peer.py` measured",
        "noise0.1-drqn": "beside this run: compile-time experiments on the preparation (scripts not kept) from 08:50 "
        "to 09:08 UTC, the older results folders' tables regenerated (nice 19) until about 09:04, "
        "`results/fit_probe.py` from 09:08 to 09:17 and again from 09:35 UTC to this run's end, tests of the "
        "library (nice 5) from 09:19 to 09:33, and the Reacher run `noise0-rpsr_dqn-scale_components` "
        "(results/reacher_noise_cpu) from 09:34 UTC to this run's end",
    },
    "reacher": {
        "noise0.3-rpsr_dqn": "CartPole runs of results/cartpole_noise_cpu (σ = 0.1 `rpsr_dqn-input_norm`, "
        "`dqn_kframes-input_norm`, `rpsr_dqn-q_obs`) ran beside this run from 23:36 UTC to its end, and small "
        "trials of `benchmarks/dqn_peer.py` from 23:38 to 23:54 UTC",
        "noise0.3-dqn_kframes": "the CartPole runs σ = 0.1 `rpsr_dqn-q_obs` and σ = 0 `rpsr_dqn-q_obs` ran beside "
        "this run for its whole length, and this folder's probe from 00:22 to 00:40 UTC; the run was stopped "
        "(SIGSTOP) from 00:50:21 to 00:52:04 UTC while `benchmarks/dqn_peer.py` measured",
        "noise0.3-rpsr_dqn-q_obs": "the CartPole run σ = 0 `rpsr_dqn-q_obs` ran beside this run until 01:02 UTC",
        "noise0.3-dqn_1frame": "the σ = 0 filter fit `filters/noise0-rpsr_dqn` (at nice 10) ran beside this run from "
        "01:25 UTC to its end",
        "noise0.3-rpsr_dqn-input_norm": "the σ = 0 filter fit `filters/noise0-rpsr_dqn` (at nice 10) ran beside this run",
        "noise0-rpsr_dqn-input_norm": "compile-time and memory profiling of the preparation (scripts not kept, one "
        "process at a time) ran beside most of this run; the run was stopped (SIGSTOP) from 02:44:11 to "
        "02:46:01 UTC while compile times were measured",
        "noise0-dqn_kframes-input_norm": "the preparation's profiling ran beside this run's first 12 minutes and the "
        "project's test suite from 03:44 UTC to its end; the run was stopped (SIGSTOP) from 03:39:08 to 03:42:59 UTC "
        "while compile times were measured",
        "noise0-rpsr_dqn-scale_components": "the CartPole run σ = 0.1 `drqn` (results/cartpole_noise_cpu) ran beside "
        "this run from its start to 10:17 UTC, `results/fit_probe.py` from 09:35 UTC to its end, and the Reacher "
        "run `noise0.3-drqn` for its last minute; the run was started by hand with the command that "
        "`results/run_noise.sh` (which gained the setting after it) gives it",
        "noise0.3-drqn": "beside this run: the run `noise0-rpsr_dqn-scale_components` for its first minute, "
        "`results/fit_probe.py` until 10:27 UTC, this folder's probe of that run's filters from 10:28 to 10:34 UTC, "
        "and the project's CI (`.ci/run` in a fresh clone: install and test suite) from 10:34 to 10:56 UTC and "
        "again from 10:59 UTC",
        "noise0-rpsr_dqn-q_obs": "nothing ran beside this run; it was stopped (SIGSTOP) from 04:07:18 to 04:29:21 "
        "and from 04:32:44 to 04:38:51 UTC while `benchmarks/memory.py` measured",
    },
}
# The velocities each task's paper observation hides: {name: index in the full state} (noise_probe.STATE_NAMES).
VELOCITIES = {"cartpole": {"x_dot": 1, "theta_dot": 3}, "reacher": {"q1_dot": 6, "q2_dot": 7}}
# A probe run under filters/: the noiseless run's filters are not on disk, so they were fitted again.
FILTERS_NOTE = (
    " A run under `filters/` is a filters-only run (`algo=rpsr_dqn train.episodes=1`, the σ = 0 run's config and "
    "seed otherwise), made because the σ = 0 run's filters (`final_params.npz`) are not kept: its "
    "`filter_errors.json` differs from that run's in rounding (another commit and CPU): its filters stand in for "
    "that run's and are not the same to the bit."
)


def here(task: str) -> pathlib.Path:
    return RESULTS / f"{task}_noise_cpu"


def noiseless(task: str) -> pathlib.Path:
    return RESULTS / f"{task}_cpu_2026-12-17" / "runs"


def table_command(task: str) -> list[str]:
    """The table over the noiseless runs and this folder's finished runs (a run still going is left out)."""
    runs = [noiseless(task) / f"{task}-{a}" for a in BASELINES]
    mine = sorted(d for d in (here(task) / "runs").iterdir() if (d / "summary.json").is_file())
    if all((d / "summary.json").is_file() for d in (here(task) / "runs").iterdir() if d.is_dir()):
        mine = [here(task) / "runs"]
    return [
        sys.executable,
        "-m",
        "experiments.table",
        *(str(d.relative_to(ROOT)) for d in runs + mine),
        "--out",
        str((here(task) / "tables").relative_to(ROOT)),
    ]


def log_lines(task: str) -> list[str]:
    """One row per log; a log that holds several invocations gives the last one's wall time and peak."""
    rows = ["| run | started (UTC), machine, commit | wall | peak RSS |", "|---|---|---|---|"]
    notes = []
    shared = SHARED.get(task, {})
    for log in sorted((here(task) / "logs").glob("*.log")):
        text = log.read_text(errors="replace")
        head = text.splitlines()[0].removeprefix("# started ") if text.startswith("# started") else "?"
        done = (here(task) / "runs" / log.stem / "summary.json").exists()
        walls = re.findall(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", text)
        rss = re.findall(r"Maximum resident set size \(kbytes\): (\d+)", text)
        starts = text.count("\nrun directory: ")
        rows.append(
            f"| `{log.stem}` | {head} | {walls[-1] if walls and done else 'not finished'} | "
            f"{f'{int(rss[-1]) / 2**20:.2f} GiB' if rss and done else '—'} |"
        )
        if log.stem in shared:
            notes.append(f"`{log.stem}`: {shared[log.stem]}.")
        if starts > 1:
            notes.append(
                f"`logs/{log.stem}.log` holds {starts} invocations of the same command, the later one started by "
                "the run script re-reading itself after an edit while it ran; with `overwrite=true` each replaced "
                "the run directory, so the files under `runs/` are the last one's, and so are the wall time and "
                f"peak above (the earlier: {', '.join(walls[:-1]) or 'no GNU time record'})."
            )
    return rows + ([""] + notes if notes else [])


def probe_command(task: str) -> list[str]:
    """The probe over one RPSR-DQN run per noise level whose filters are here (``final_params.npz``).

    Every RPSR-DQN setting at one σ fits the same filters (the same preparation keys and fit; the
    variants change only the Q-network's input), so the paper variant's run is taken, else a variant's.
    """
    chosen: dict[float, pathlib.Path] = {}
    for suffix in ("rpsr_dqn", "rpsr_dqn-q_obs", "rpsr_dqn-input_norm"):
        for d in sorted((here(task) / "runs").glob(f"noise*-{suffix}")):
            sigma = float(d.name.removeprefix("noise").split("-")[0])
            if (d / "final_params.npz").is_file():
                chosen.setdefault(sigma, d)
    runs = [str(chosen[s].relative_to(ROOT)) for s in sorted(chosen)]
    if not runs:
        raise SystemExit(f"--probe: no RPSR-DQN run under {here(task) / 'runs'} has its filters (final_params.npz)")
    return [sys.executable, str((RESULTS / "noise_probe.py").relative_to(ROOT)), *runs]


def probe_lines(task: str) -> list[str]:
    """The read-out section from tables/probe.md (written by noise_probe.py), if it ran."""
    md, js = here(task) / "tables" / "probe.md", here(task) / "tables" / "probe.json"
    if not md.is_file():
        return ["## What each input tells of the hidden state", "", "Not measured: the probe has not run.", ""]
    runs = [r["run"] for r in json.loads(js.read_text())]
    return [
        "## What each input tells of the hidden state",
        "",
        "Held-out R² of a linear read-out (ridge) of each component of the true state from what each "
        "Q-network sees, on random-policy episodes of the task at that σ (`results/noise_probe.py`'s "
        "docstring says how; `tables/probe.json`). `q_t` is the filter of each seed of the RPSR-DQN runs "
        f"{', '.join(f'`{pathlib.Path(r).name}`' for r in runs)} (mean ± standard deviation over seeds); the "
        f"frame inputs are one value. Command: `python results/noise_probe.py {' '.join(runs)}`."
        + (FILTERS_NOTE if any("/filters/" in r for r in runs) else ""),
        "",
        md.read_text().strip(),
        "",
    ]


def fit_probe_lines(task: str) -> list[str]:
    """The fit-settings section from tables/fit_probe.md (written by fit_probe.py), where it ran."""
    md, js = here(task) / "tables" / "fit_probe.md", here(task) / "tables" / "fit_probe.json"
    if not md.is_file():
        return []
    res = json.loads(js.read_text())
    return [
        "## What the fit keeps, per fit setting",
        "",
        "The same read-out from the state of filters fitted by two-stage regression alone (no refinement) "
        "under other fit settings, on the run's exploration budget and the probe's episodes "
        "(`results/fit_probe.py`'s docstring says how; `tables/fit_probe.json`). Command: "
        f"`python results/fit_probe.py --task {res['task']} --noise {res['obs_noise']:g} --seeds {res['seeds']}`.",
        "",
        md.read_text().strip(),
        "",
        *extra_probe_lines(task),
    ]


def extra_probe_lines(task: str) -> list[str]:
    """tables/probe_<name>.md: noise_probe.py over a run whose fit setting differs (its --out)."""
    lines = []
    for md in sorted((here(task) / "tables").glob("probe_*.md")):
        runs = [r["run"] for r in json.loads(md.with_suffix(".json").read_text())]
        lines += [
            f"The refined filters of {', '.join(f'`{pathlib.Path(r).name}`' for r in runs)} under the read-out "
            f"above (`{md.name}`). Command: `python results/noise_probe.py {' '.join(runs)} --out "
            f"{md.with_suffix('').relative_to(ROOT)}`.",
            "",
            md.read_text().strip(),
            "",
        ]
    return lines


def step_limit(task: str) -> int | None:
    """CartPole's time limit in these runs (``env.max_steps``): the largest return an episode can have.

    None for a task whose return has no such ceiling (a reward of at most 1 per step is CartPole's alone)."""
    if task != "cartpole":
        return None
    return int(
        json.loads((noiseless(task) / "cartpole-rpsr_dqn" / "config.json").read_text())["config"]["env"]["max_steps"]
    )


def goal_lines(task: str, comp: dict) -> list[str]:
    """Whether some RPSR-DQN setting is significantly above every frame-based baseline, per noise level."""
    recs = [b for b in comp.get("best_groups", []) if b["algo"] == "rpsr_dqn"]
    found = [b for b in recs if b["verdict"] == "holds"]
    limit = step_limit(task)
    lines = ["## Where the predictive state pays", ""]
    separable = []
    for b in recs:
        last = [w for w in b["tests"] if w["metric"] == "last25_mean"]
        failed_best = [w for w in b["tests"] if w["metric"] == "best" and w["verdict"] != "holds"]
        ties = [w for w in failed_best if w["mean_a"] == w["mean_b"] == limit and w["note"]]
        text = (
            f"- σ = {b['noise']:g}: the best RPSR-DQN setting, {b['label']} (last-25 mean {b['last25_mean']:.4g}), "
            f"is significantly above every frame-based baseline setting at σ in both metrics: **{b['verdict']}**. "
            f"In the last-25 mean alone it is above {sum(w['verdict'] == 'holds' for w in last)} of {len(last)} "
            "(one-sided Welch, p < 0.05)"
        )
        if failed_best and limit is not None:
            text += (
                f"; of the {len(failed_best)} best-episode tests that fail, {len(ties)} compare seeds that all "
                f"reached the {limit}-step limit on both sides (no test can separate a tie at the limit)"
            )
        lines.append(text + ".")
        if last and all(w["verdict"] == "holds" for w in last) and len(ties) == len(failed_best):
            separable.append(b)
    lines += [
        "",
        (
            "Settings where RPSR-DQN is significantly above every frame-based baseline in both metrics: "
            + ", ".join(f"σ = {b['noise']:g} with {b['label']}" for b in found)
            + "."
            if found
            else "In this grid no RPSR-DQN setting is significantly above every frame-based baseline in both metrics."
        ),
        "",
    ]
    if separable and not found:
        lines += [
            "Settings where RPSR-DQN is significantly above every frame-based baseline in every test that can "
            "separate them (the last-25 mean everywhere, the best episode wherever it is not a tie at the "
            f"{limit}-step limit): " + ", ".join(f"σ = {b['noise']:g} with {b['label']}" for b in separable) + ".",
            "",
        ]
    return lines


def _groups(task: str) -> dict:
    """{(noise, algo, variant): Group} of the table's runs."""
    import contextlib
    import io

    from experiments.table import find_run_dirs, load_groups

    with contextlib.redirect_stdout(io.StringIO()):
        groups, _ = load_groups(find_run_dirs([str(ROOT / r) for r in table_command(task)[3:-2]]))
    return {(g.noise, g.algo, g.variant): g for g in groups.values()}


def reading_lines(task: str) -> list[str]:
    """RPSR-DQN against DQN-kframes (paper variants) per noise level, beside the probe's velocity R²."""
    from rpsr_jax.report import compare, metrics

    groups = _groups(task)
    probe_js = here(task) / "tables" / "probe.json"
    probe = {r["obs_noise"]: r for r in json.loads(probe_js.read_text())} if probe_js.is_file() else {}
    window = metrics.authors_window(task)
    limit = step_limit(task)
    lines = ["## Reading", ""]
    for noise in sorted({n for n, _, _ in groups}):
        a, b = groups.get((noise, "rpsr_dqn", "paper")), groups.get((noise, "dqn_kframes", "paper"))
        if a is None or b is None:
            continue
        vals = {
            "last-25 mean": [compare.per_seed(g.returns, "last25_mean") for g in (a, b)],
            f"best running mean ({window} episodes)": [
                [metrics.best_running_mean(r, window) for r in g.returns] for g in (a, b)
            ],
            "best episode": [compare.per_seed(g.returns, "best") for g in (a, b)],
        }
        tests = []
        for name, (x, y) in vals.items():
            w = compare.welch(x, y)
            tests.append(
                f"{name} {w['mean_a']:.4g} against {w['mean_b']:.4g} (difference {w['diff']:+.4g}, 95 % CI "
                f"{w['diff_lo']:+.4g} to {w['diff_hi']:+.4g}, two-sided Welch p = {w['p']:.2g})"
            )
        at_limit = all(v == limit for v in vals["best episode"][0]) and all(v == limit for v in vals["best episode"][1])
        text = f"- σ = {noise:g}, RPSR-DQN against DQN-kframes (paper variants, n = {a.n} and {b.n}): " + "; ".join(
            tests
        )
        if at_limit:
            text += (
                f". Every seed of both reached the {limit}-step limit in its best episode, so the best-episode "
                "test cannot tell them apart"
            )
        r = probe.get(noise)
        if r is not None:
            idx = VELOCITIES[task]
            frames = next(k for k in r["r2"] if k.endswith("frames"))

            def r2(inp: str, comp: str) -> str:
                v = [row[idx[comp]] for row in r["r2"][inp]]
                return f"{sum(v) / len(v):.3f}"

            text += (
                f". Held-out linear read-out R² of the hidden velocities ({', '.join(idx)}): from q_t "
                + ", ".join(r2("q_t", c) for c in idx)
                + f"; from {frames} "
                + ", ".join(r2(frames, c) for c in idx)
                + "; from o_t "
                + ", ".join(r2("o_t", c) for c in idx)
            )
        lines.append(text + ".")
    return [*lines, ""]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("task", choices=sorted(TITLES), help="the task: reads and writes results/<task>_noise_cpu")
    ap.add_argument("--probe", action="store_true", help="run noise_probe.py over the RPSR-DQN runs' filters first")
    args = ap.parse_args(argv)
    task = args.task
    if not (here(task) / "runs").is_dir():
        raise SystemExit(f"{here(task) / 'runs'}: no runs (bash results/run_noise.sh {task} makes them)")
    if args.probe:
        subprocess.run(probe_command(task), cwd=ROOT, check=True)
    cmd = table_command(task)
    subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    tables = here(task) / "tables"
    shown = " ".join(["python"] + cmd[1:])
    text = [
        f"# {TITLES[task]} under observation noise (paper budget, 8 seeds, CPU)",
        "",
        f"<!-- Generated by `python results/noise_readme.py {task}`: edit the script, not this page. -->",
        "",
        f"The runs of `bash results/run_noise.sh {task}`: RPSR-DQN and the frame baselines on the "
        f"partially observable {TITLES[task]} at the paper's budget with `env.obs_noise` = σ "
        "([docs/method.md#tasks](../../docs/method.md#tasks)), and the Q-input variants "
        "`algo.dqn.input_norm=explore` and `algo.psr_input=q_obs` "
        "([docs/method.md#q-learning](../../docs/method.md#q-learning))"
        + (
            ", and the fit option `algo.psr.scale_inputs=components` "
            "([docs/method.md#features](../../docs/method.md#features))"
            if any((here(task) / "runs").glob("*-scale_components"))
            else ""
        )
        + ". σ = 0 is the noiseless paper-setting "
        f"runs of [{noiseless(task).parent.name}](../{noiseless(task).parent.name}). A setting whose run is missing below "
        "was not run.",
        "",
        f"Tables: `{shown}`.",
        "",
        "## Runs",
        "",
        *log_lines(task),
        "",
        (tables / "table2.md").read_text().strip(),
        "",
        (tables / "table1.md").read_text().strip(),
        "",
        (tables / "claims.md").read_text().strip(),
        "",
        *probe_lines(task),
        *fit_probe_lines(task),
        *goal_lines(task, json.loads((tables / "comparison.json").read_text())),
        *reading_lines(task),
    ]
    (here(task) / "README.md").write_text("\n".join(text))
    print(f"wrote {here(task) / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
