"""The ``noise`` layout: a task at the paper's budget under observation noise, with the Q-input variants.

The runs (``python -m experiments.sequence``) sit beside the noiseless paper-setting runs
of another folder (``noiseless``); the tables are the description's ``[tables]``. The page
adds the read-out probes (``python -m experiments.noise_probe``, ``python -m
experiments.fit_probe``) where their tables are on disk. ``shared`` (by run name) says
what else ran on the machine during a run; ``velocities`` names the hidden velocities'
indices in the full state (the probe's ``STATE_NAMES``); ``step_limit_from`` is a run whose
``env.max_steps`` caps every return (CartPole's reward is at most 1 a step).
"""

from __future__ import annotations

import contextlib
import io
import json
import pathlib

from experiments.pages import description
from experiments.pages.description import Description
from experiments.pages.logs import TIME_V_RSS, TIME_V_WALL
from experiments.table import find_run_dirs, load_groups
from rpsr_jax.report import compare, metrics

# A probe run under filters/: the noiseless run's filters are not on disk, so they were fitted again.
FILTERS_NOTE = (
    " A run under `filters/` is a filters-only run (`algo=rpsr_dqn train.episodes=1`, the σ = 0 run's config and "
    "seed otherwise), made because the σ = 0 run's filters (`final_params.npz`) are not kept: its "
    "`filter_errors.json` differs from that run's in rounding (another commit and CPU): its filters stand in for "
    "that run's and are not the same to the bit."
)


def log_lines(desc: Description) -> list[str]:
    """One row per log; a log that holds several invocations gives the last one's wall time and peak."""
    here = desc.folder
    rows = ["| run | started (UTC), machine, commit | wall | peak RSS |", "|---|---|---|---|"]
    notes = []
    shared = desc.page.get("shared", {})
    for log in sorted((here / "logs").glob("*.log")):
        text = log.read_text(errors="replace")
        head = text.splitlines()[0].removeprefix("# started ") if text.startswith("# started") else "?"
        done = (here / "runs" / log.stem / "summary.json").exists()
        walls = TIME_V_WALL.findall(text)
        rss = TIME_V_RSS.findall(text)
        starts = text.count("\nrun directory: ")
        rows.append(
            f"| `{log.stem}` | {head} | {walls[-1] if walls and done else 'not finished'} | "
            f"{f'{int(rss[-1]) / 2**20:.2f} GiB' if rss and done else '—'} |"
        )
        if log.stem in shared:
            notes.append(f"`{log.stem}`: {shared[log.stem]}.")
        earlier = ", ".join(walls[:-1]) or "no GNU time record"
        if starts > 1 and "\nresumed " in text:
            notes.append(
                f"`logs/{log.stem}.log` holds {starts} invocations of the same command, the later resuming the run "
                "from its last checkpoint (`experiments.sequence`): the files under `runs/` are the whole run's, the "
                f"wall time and peak above the last invocation's (the earlier: {earlier})."
            )
        elif starts > 1:
            notes.append(
                f"`logs/{log.stem}.log` holds {starts} invocations of the same command, the later one started by "
                "the run script re-reading itself after an edit while it ran; with `overwrite=true` each replaced "
                "the run directory, so the files under `runs/` are the last one's, and so are the wall time and "
                f"peak above (the earlier: {earlier})."
            )
    return rows + ([""] + notes if notes else [])


def _names(runs: list[str]) -> str:
    return ", ".join(f"`{pathlib.Path(r).name}`" for r in runs)


def probe_lines(here: pathlib.Path) -> list[str]:
    """The read-out section from tables/probe.md (written by experiments.noise_probe), if it ran."""
    md, js = here / "tables" / "probe.md", here / "tables" / "probe.json"
    if not md.is_file():
        return ["## What each input tells of the hidden state", "", "Not measured: the probe has not run.", ""]
    runs = [r["run"] for r in json.loads(js.read_text())]
    return [
        "## What each input tells of the hidden state",
        "",
        "Held-out R² of a linear read-out (ridge) of each component of the true state from what each "
        "Q-network sees, on random-policy episodes of the task at that σ (`python -m experiments.noise_probe "
        "--help` says how; `tables/probe.json`). `q_t` is the filter of each seed of the RPSR-DQN runs "
        f"{_names(runs)} (mean ± standard deviation over seeds); the "
        f"frame inputs are one value. Command: `python -m experiments.noise_probe {' '.join(runs)}`."
        + (FILTERS_NOTE if any("/filters/" in r for r in runs) else ""),
        "",
        md.read_text().strip(),
        "",
    ]


def fit_probe_lines(here: pathlib.Path) -> list[str]:
    """The fit-settings section from tables/fit_probe.md (written by experiments.fit_probe), where it ran."""
    md, js = here / "tables" / "fit_probe.md", here / "tables" / "fit_probe.json"
    if not md.is_file():
        return []
    res = json.loads(js.read_text())
    lines = [
        "## What the fit keeps, per fit setting",
        "",
        "The same read-out from the state of filters fitted by two-stage regression alone (no refinement) "
        "under other fit settings, on the run's exploration budget and the probe's episodes "
        "(`python -m experiments.fit_probe --help` says how; `tables/fit_probe.json`). Command: "
        f"`python -m experiments.fit_probe --task {res['task']} --noise {res['obs_noise']:g} --seeds {res['seeds']}`.",
        "",
        md.read_text().strip(),
        "",
    ]
    for md in sorted((here / "tables").glob("probe_*.md")):  # noise_probe over a run of another fit setting
        runs = [r["run"] for r in json.loads(md.with_suffix(".json").read_text())]
        lines += [
            f"The refined filters of {_names(runs)} under the read-out above (`{md.name}`). Command: "
            f"`python -m experiments.noise_probe {' '.join(runs)} --out {description.rel(md.with_suffix(''))}`.",
            "",
            md.read_text().strip(),
            "",
        ]
    return lines


def step_limit(desc: Description) -> int | None:
    """The largest return an episode can have (``step_limit_from``'s ``env.max_steps``), or None."""
    run = desc.page.get("step_limit_from")
    if run is None:
        return None
    return int(json.loads((desc.folder / run / "config.json").read_text())["config"]["env"]["max_steps"])


def goal_lines(desc: Description, comp: dict) -> list[str]:
    """Whether some RPSR-DQN setting is significantly above every frame-based baseline, per noise level."""
    recs = [b for b in comp.get("best_groups", []) if b["algo"] == "rpsr_dqn"]
    found = [b for b in recs if b["verdict"] == "holds"]
    limit = step_limit(desc)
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


def _groups(desc: Description) -> dict:
    """{(noise, algo, variant): Group} of the table's runs."""
    with contextlib.redirect_stdout(io.StringIO()):
        groups, _ = load_groups(find_run_dirs([str(description.ROOT / r) for r in desc.tables.runs]))
    return {(g.noise, g.algo, g.variant): g for g in groups.values()}


def _velocity_r2(desc: Description, r: dict) -> str:
    """The probe's held-out R² of the hidden velocities from q_t, the frames and o_t."""
    idx = desc.page["velocities"]
    frames = next(k for k in r["r2"] if k.endswith("frames"))

    def r2(inp: str, comp: str) -> str:
        v = [row[idx[comp]] for row in r["r2"][inp]]
        return f"{sum(v) / len(v):.3f}"

    return (
        f". Held-out linear read-out R² of the hidden velocities ({', '.join(idx)}): from q_t "
        + ", ".join(r2("q_t", c) for c in idx)
        + f"; from {frames} "
        + ", ".join(r2(frames, c) for c in idx)
        + "; from o_t "
        + ", ".join(r2("o_t", c) for c in idx)
    )


def reading_lines(desc: Description) -> list[str]:
    """RPSR-DQN against DQN-kframes (paper variants) per noise level, beside the probe's velocity R²."""
    groups = _groups(desc)
    probe_js = desc.folder / "tables" / "probe.json"
    probe = {r["obs_noise"]: r for r in json.loads(probe_js.read_text())} if probe_js.is_file() else {}
    window = metrics.authors_window(desc.page["task"])
    limit = step_limit(desc)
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
        best = vals["best episode"]
        at_limit = all(v == limit for v in best[0]) and all(v == limit for v in best[1])
        text = f"- σ = {noise:g}, RPSR-DQN against DQN-kframes (paper variants, n = {a.n} and {b.n}): " + "; ".join(
            tests
        )
        if at_limit:
            text += (
                f". Every seed of both reached the {limit}-step limit in its best episode, so the best-episode "
                "test cannot tell them apart"
            )
        if noise in probe:
            text += _velocity_r2(desc, probe[noise])
        lines.append(text + ".")
    return [*lines, ""]


def noise_page(desc: Description) -> str:
    """The page: runs, tables, claims, probes, where the predictive state pays, the reading."""
    p, here, rel = desc.page, desc.folder, desc.rel
    title, noiseless = p["title"], pathlib.Path(p["noiseless"]).name
    tables = description.ROOT / desc.tables.out
    scale = (
        ", and the fit option `algo.psr.scale_inputs=components` "
        "([docs/method.md#features](../../docs/method.md#features))"
        if any((here / "runs").glob("*-scale_components"))
        else ""
    )
    text = [
        f"# {title} under observation noise (paper budget, 8 seeds, CPU)",
        "",
        f"<!-- Generated by `python -m experiments.pages {rel}` from its results.toml: edit that, not this page. -->",
        "",
        f"The runs of `python -m experiments.sequence {rel}`: RPSR-DQN and the frame baselines on the "
        f"partially observable {title} at the paper's budget with `env.obs_noise` = σ "
        "([docs/method.md#tasks](../../docs/method.md#tasks)), and the Q-input variants "
        "`algo.dqn.input_norm=explore` and `algo.psr_input=q_obs` "
        f"([docs/method.md#q-learning](../../docs/method.md#q-learning)){scale}. σ = 0 is the noiseless paper-setting "
        f"runs of [{noiseless}](../{noiseless}). A setting whose run is missing below was not run.",
        "",
        f"Tables: `python -m experiments.table {' '.join(desc.tables.argv())}`.",
        "",
        "## Runs",
        "",
        *log_lines(desc),
        "",
        (tables / "table2.md").read_text().strip(),
        "",
        (tables / "table1.md").read_text().strip(),
        "",
        (tables / "claims.md").read_text().strip(),
        "",
        *probe_lines(here),
        *fit_probe_lines(here),
        *goal_lines(desc, json.loads((tables / "comparison.json").read_text())),
        *reading_lines(desc),
    ]
    return "\n".join(text)
