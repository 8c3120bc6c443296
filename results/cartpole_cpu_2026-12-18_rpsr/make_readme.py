"""Writes this folder's README.md from the run files (no figure typed): RPSR-DQN on CartPole at the
paper's budget, 8 seeds, this project's 2-core CPU, after the refinement speed-ups of 2026-12-18,
beside the same run of 2026-12-17 (results/cartpole_cpu_2026-12-17).

    python results/cartpole_cpu_2026-12-18_rpsr/make_readme.py
"""

import json
import pathlib
import re

HERE = pathlib.Path(__file__).resolve().parent
BEFORE = HERE.parent / "cartpole_cpu_2026-12-17"
RUNS = {  # label -> (run folder, log, commit of the library)
    "2026-12-17 (before)": (
        BEFORE / "runs" / "cartpole-rpsr_dqn",
        BEFORE / "logs" / "run-cartpole-rpsr_dqn.log",
        "the library of 2026-12-17 (Cholesky solve, per-chunk cond, chunk 25)",
    ),
    "2026-12-18 05:20 UTC": (
        HERE / "run_51321c6",
        HERE / "logs" / "run_51321c6.log",
        "`51321c6` (the sweep-operator solve everywhere, prefix skip, chunk 10)",
    ),
    "2026-12-18 06:16 UTC": (
        HERE / "run_1167098",
        HERE / "logs" / "run_1167098.log",
        "`1167098` (the sweep solve in refinement only, the Cholesky solve unrolled by 1 "
        "for forward filtering; prefix skip, chunk 10)",
    ),
    "2026-12-18 08:21 UTC": (
        HERE / "run_ac6d7ef",
        HERE / "logs" / "run_ac6d7ef.log",
        "`ac6d7ef` (refinement: the inverse from LAPACK's Cholesky one matrix at a time, "
        "prefix lengths from chunk 5 growing by 1.25, `filter_scan`'s products arranged for the scan)",
    ),
}
if (HERE / "run_f2b9ced" / "summary.json").exists():  # the library of ac6d7ef again
    RUNS["2026-12-18 08:46 UTC"] = (
        HERE / "run_f2b9ced",
        HERE / "logs" / "run_f2b9ced.log",
        "`f2b9ced` (the library of ac6d7ef: f2b9ced only adds an option refinement does not use)",
    )
RUNS["2026-12-18 11:01 UTC"] = (
    HERE / "run_564403c",
    HERE / "logs" / "run_564403c.log",
    "`564403c` (preparation: the bandwidth percentile by radix selection, refinement's "
    "features a block of trajectories at a time)",
)
if (HERE / "run_3944980" / "summary.json").exists():
    RUNS["2026-12-18 11:23 UTC"] = (
        HERE / "run_3944980",
        HERE / "logs" / "run_3944980.log",
        "`3944980` (the library of 564403c, the preparation in two programs: exploration "
        "and fit over the 2 CPU devices, then refinement over 8, one a seed)",
    )
if (HERE / "run_b40621a" / "summary.json").exists():  # the library of 564403c again (after the revert)
    RUNS["2026-12-18 11:57 UTC"] = (
        HERE / "run_b40621a",
        HERE / "logs" / "run_b40621a.log",
        "`b40621a` (the library of 564403c: 3944980 reverted in 7331442)",
    )
if (HERE / "run_0bcc754" / "summary.json").exists():  # the library of 564403c a third time
    RUNS["2026-12-18 12:28 UTC"] = (
        HERE / "run_0bcc754",
        HERE / "logs" / "run_0bcc754.log",
        "`0bcc754` (the library of 564403c: since then comments, results and a benchmark)",
    )
if (HERE / "run_ee8378d" / "summary.json").exists():  # the training step's shortcuts
    RUNS["2026-12-18 14:06 UTC"] = (
        HERE / "run_ee8378d",
        HERE / "logs" / "run_ee8378d.log",
        "`ee8378d` (the library of 564403c with the DQN step's shortcuts: the action's "
        "random features a table over the two actions, episode starts only on steps with "
        "a reset; the same values)",
    )
if (HERE / "run_9b12585" / "summary.json").exists():  # the filter's observation step without the copy
    RUNS["2026-12-18 15:04 UTC"] = (
        HERE / "run_9b12585",
        HERE / "logs" / "run_9b12585.log",
        "`9b12585` (the library of ee8378d with the filter's observation step as the "
        "transposed basis times v: no copy of the basis at every step)",
    )
REVERTED = {"2026-12-18 11:23 UTC"}  # runs of a library change that was reverted (7331442)
LATEST = [k for k in RUNS if k not in REVERTED][-1]  # the latest run of the library as it stands
GOAL_S = 900  # issue 4: the paper's CartPole budget, 8 seeds, within 15 minutes on this CPU


def _log(path):
    text = path.read_text(errors="replace")
    elapsed = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", text).group(1)
    rss_kb = int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", text).group(1))
    rate = re.findall(r"steps_per_s=(\d+)", text)[-1]
    return elapsed, rss_kb / 2**20, rate


def rows():
    out = []
    for label, (run, log, code) in RUNS.items():
        s = json.loads((run / "summary.json").read_text())
        e = json.loads((run / "filter_errors.json").read_text())
        elapsed, rss, rate = _log(log)
        a = s["across_seeds"]
        out.append(
            {
                "label": label,
                "code": code,
                "wall": s["wall_seconds"],
                "prep": s["prepare_seconds"],
                "epochs": e["refine_epochs"],
                "elapsed": elapsed,
                "rss": rss,
                "rate": rate,
                "last25": (a["last25_mean"]["mean"], a["last25_mean"]["half_width"]),
                "best_rm": (a["best_running_mean"]["mean"], a["best_running_mean"]["half_width"]),
            }
        )
    return out


def main():
    r = rows()
    lines = [
        "# RPSR-DQN on CartPole, the paper's budget, 8 seeds, the 2-core CPU: before and after 2026-12-18's speed-ups",
        "",
        "Generated by `make_readme.py` from the runs' `summary.json`, `filter_errors.json` and GNU `time -v` logs.",
        "",
        "Command (every run): `python -m experiments.run seeds=8 budget=paper run_dir=...` under `/usr/bin/time -v "
        "timeout 2400`, on this project's 2-core CPU (2 JAX CPU devices, 4 seeds each; in the 11:23 UTC run only, refinement "
        "over 8 CPU devices (6 made beside the 2), one a seed: the epochs column's split by device then holds for the fit only), one run "
        "at a time, nothing else "
        "of this project running beside the 2026-12-18 runs except `device` calls (packing the working tree; at 05:21 and "
        "05:34 UTC beside the 05:20 run, at 06:14, 06:23, 06:27 and 06:35 UTC beside the 06:16 run, at 08:34 UTC beside "
        "the 08:21 run, in its training; at 08:55 UTC a call refused at once, beside the 08:46 run; none beside the 11:01 "
        "and 11:23 UTC runs; at 11:57 and 12:00 UTC two calls refused at once, beside the 11:57 run in its preparation; "
        "at 12:36 UTC one, beside the 12:28 run in its training; none beside the 14:06 and 15:04 UTC runs). "
        f"Issue 4's goal: within {GOAL_S} s, compile included.",
        "",
        "| run | library | wall s (summary.json) | preparation s | training s (wall - preparation) | GNU time elapsed | "
        "training steps/s a seed (last progress line) | refinement epochs per seed | epochs of seeds 0-3 / 4-7 (CPU device 0 / 1) | peak RSS GiB | last-25 mean ± 95 % CI | "
        "best running mean (100) ± 95 % CI |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for x in r:
        lines.append(
            f"| {x['label']} | {x['code']} | {x['wall']:.0f} | {x['prep']:.0f} | {x['wall'] - x['prep']:.0f} | "
            f"{x['elapsed']} | {x['rate']} | {x['epochs']} | {sum(x['epochs'][:4])} / {sum(x['epochs'][4:])} | {x['rss']:.1f} | "
            f"{x['last25'][0]:.4g} ± {x['last25'][1]:.4g} | {x['best_rm'][0]:.4g} ± {x['best_rm'][1]:.4g} |"
        )
    b = r[0]
    lines.append("")
    for a in r[1:]:
        lines.append(
            f"- {a['label']} against {b['label']}: wall {a['wall'] / b['wall']:.2f}, preparation "
            f"{a['prep'] / b['prep']:.2f}, training {(a['wall'] - a['prep']) / (b['wall'] - b['prep']):.2f}; "
            f"the goal of {GOAL_S} s is {'met' if a['wall'] <= GOAL_S else 'not met'} "
            f"({a['wall']:.0f} s is {a['wall'] / GOAL_S:.2f} times it)."
        )
    lines += [
        "",
        "The 05:20 and 06:16 UTC runs refine with the same code (their refinement epochs per seed and best validation "
        "losses agree exactly, `filter_errors.json`), so the difference of their preparation times is this machine's "
        "run-to-run noise; their training differs only by the forward solve. "
        "Side by side in one process, the training step of 8 seeds ran faster with the Cholesky solve (with 1 seed the "
        'two were close: benchmarks/RESULTS.md, "Filter solve in the training step"), which is why the library uses '
        "it there; these two end-to-end runs, one after the other, do not show that difference. From 08:21 UTC "
        "refinement's solve rounds differently again, so each seed's schedule (docs/method.md#refinement: a "
        "validation check every 5 epochs) can stop at another epoch: compare the epochs per seed with the "
        "preparation times. "
        + (
            "The 08:21 and 08:46 UTC runs ran the same library: their per-episode returns are identical ("
            + (
                "`episodes.csv` byte for byte"
                if (HERE / "run_ac6d7ef" / "episodes.csv").read_bytes()
                == (HERE / "run_f2b9ced" / "episodes.csv").read_bytes()
                else "NOT: `episodes.csv` differs"
            )
            + "), so their wall times differ by this machine's run-to-run noise alone."
            if (HERE / "run_f2b9ced" / "summary.json").exists()
            else ""
        ),
        "",
        (
            "The 11:01, 11:57 and 12:28 UTC runs ran the same library: their per-episode returns are "
            + (
                "identical (`episodes.csv` byte for byte)"
                if len({(HERE / f"run_{c}" / "episodes.csv").read_bytes() for c in ("564403c", "b40621a", "0bcc754")})
                == 1
                else "NOT identical (`episodes.csv` differs)"
            )
            + ", so their wall times differ by this machine's run-to-run noise alone."
            if (HERE / "run_0bcc754" / "summary.json").exists()
            else ""
        ),
        "",
        (
            "The 14:06 UTC run's training step takes two shortcuts that give the same values (the encoder's action "
            "features looked up in a table of the two actions, computed once outside the training scan; the second "
            "filter update of an episode start only on steps where some seed's episode ended); its per-episode returns "
            "are "
            + (
                "identical to the 11:01, 11:57 and 12:28 UTC runs' (`episodes.csv` byte for byte)"
                if (HERE / "run_ee8378d" / "episodes.csv").read_bytes()
                == (HERE / "run_0bcc754" / "episodes.csv").read_bytes()
                else "NOT those of the 12:28 UTC run"
            )
            + ", so the difference of its training time is the step's. The step side by side with the plain one in one "
            'process: benchmarks/RESULTS.md, "Training step".'
            if (HERE / "run_ee8378d" / "summary.json").exists()
            else ""
        ),
        "",
        (
            "The 15:04 UTC run's filter contracts v with U_efo's middle axis as U_efo's axes transposed (hoisted out of "
            "the scans by XLA) times v, where the einsum it replaced made XLA copy the transposed basis at every step of "
            "refinement's scans, forward and backward (the training step's compiled program still copies it at every "
            "step: XLA does not hoist the transpose there); its per-episode returns and filter errors are "
            + (
                "identical to the 14:06 UTC run's (`episodes.csv` and `filter_errors.json` byte for byte)"
                if all(
                    (HERE / "run_9b12585" / f).read_bytes() == (HERE / "run_ee8378d" / f).read_bytes()
                    for f in ("episodes.csv", "filter_errors.json")
                )
                else "NOT those of the 14:06 UTC run"
            )
            + '. The refinement side by side with the einsum in one process: benchmarks/RESULTS.md, "Preparation parts".'
            if (HERE / "run_9b12585" / "summary.json").exists()
            else ""
        ),
        "",
        "The 11:23 UTC run tried the preparation in two programs (commit 3944980, reverted in 7331442): refinement, one "
        "seed a CPU device over 8 devices on the 2 cores, so that the seeds still refining get the cores of those that "
        "stopped early. Its preparation took longer than the 11:01 UTC run's in one program (the refinement epochs of "
        "that run's two CPU devices were close to even, so there was little to balance, and 8 busy threads on 2 cores "
        "cost more per epoch), and its training, on 2 CPU devices with the 6 others idle, ran at half the steps per "
        "second (the load average stayed near 5 with one process on 2 cores). Its wall time is not the library's.",
        "",
        "The runs are not bit-for-bit the same run: the solves round differently, so the refined filters (2026-12-17 "
        "against 2026-12-18) and the filter states in training, and with them the learning curves, differ (as two float32 "
        "implementations of the same maths do). The refinement epochs each seed ran (the schedule of "
        "docs/method.md#refinement stops early) are in the table. The runs were on different days of this shared "
        "machine; the per-epoch ratios of "
        "the library's refinement variants measured side by side in one process are in benchmarks/RESULTS.md, "
        '"Refinement variants".',
        "",
        "Files: `run_<commit>/` (config, per-episode CSV, summary, filter errors, curves; the final parameters and "
        "checkpoints were not kept), `logs/run_<commit>.log` (the console log with GNU time).",
    ]
    (HERE / "README.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
