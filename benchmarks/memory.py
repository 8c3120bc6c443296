"""Memory of a run: the compiled preparation's buffers and a real run's peak resident memory.

For each case (a task, a budget, an algorithm and a seed count):

* ``analysis``: XLA's ``memory_analysis()`` of the compiled preparation, per
  device (temporaries, arguments, outputs), and of the training chunk, with
  the run's peak estimate (``rpsr_jax.train.memory``), from
  ``experiments.run ... train.dry_run=true`` in a child process;
* ``run``: the peak resident set size of a real ``python -m experiments.run``
  in a child process, sampled every 0.2 s from ``/proc`` (Linux), each sample
  in the stage the run's output says it is in (start, compile, preparation,
  training); with ``--train-episodes N`` the training is cut to N episodes a
  seed (the replay buffers are allocated whole at the start, so the training
  stage's memory is already at its level), and the table says so.

Each measured case is kept in ``--out`` (JSON, by case name, with its command,
machine and date), so cases can be measured in separate invocations; with
``--record`` the "## Memory" section of benchmarks/RESULTS.md is rewritten from
every case in that file.

With ``--checkout DIR`` the runs use the project as checked out in DIR (say a
``git worktree`` of an older commit) instead of this one: a before/after pair
measured on the same machine on the same day. Such a case is kept as
``<case>@<commit>``; only its ``run`` part is measured (older code may have no
dry run), and stages the older code does not announce count in the one before.

    python -m benchmarks.memory --cases default,default_kframes [--record]
    python -m benchmarks.memory --cases cartpole_paper --train-episodes 100 --record
    git worktree add /tmp/before 9da0e97
    python -m benchmarks.memory --cases default --parts run --checkout /tmp/before --record
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
import threading
import time

from benchmarks._results import code_version, machine
from rpsr_jax.train import memory

SECTION = "## Memory"
OUT = "benchmarks/results/memory_cpu.json"

# name -> experiments.run overrides
CASES = {
    "default": [],
    "default_kframes": ["algo=dqn_kframes"],
    "cartpole_paper": ["budget=paper", "seeds=8"],
    "cartpole_paper_kframes": ["budget=paper", "seeds=8", "algo=dqn_kframes"],
    "reacher_paper": ["env=reacher", "budget=paper", "seeds=8"],
    "swimmer_paper": ["env=swimmer", "budget=paper", "seeds=8"],
    "reacher_paper_rpsp": ["env=reacher", "budget=paper", "seeds=8", "algo=rpsp"],
    "swimmer_paper_rpsp": ["env=swimmer", "budget=paper", "seeds=8", "algo=rpsp"],
}

# A line of experiments.run's output -> the stage that starts with it.
STAGES = (("compiling the run's programs", "compile"), ("preparing ", "preparation"), ("prepared in ", "training"))


def analysis(overrides: list[str]) -> dict:
    """``train.dry_run=true`` in a child process: the compiled programs' bytes and the estimate."""
    code = (
        "import json, sys\n"
        "from experiments.run import build_config\n"
        "from hydra import compose, initialize_config_module\n"
        "from omegaconf import OmegaConf\n"
        "with initialize_config_module('experiments.configs', version_base='1.3'):\n"
        "    d = OmegaConf.to_container(compose('config', overrides=sys.argv[1:]), resolve=True)\n"
        "d.pop('hydra', None)\n"
        "from rpsr_jax.train.config import from_dict, resolve\n"
        "from rpsr_jax.train.loop import dry_run\n"
        "out = dry_run(resolve(from_dict(d)))\n"
        "print('RESULT ' + json.dumps(out))\n"
    )
    p = subprocess.run([sys.executable, "-c", code, *overrides, "train.dry_run=true"], capture_output=True, text=True)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    if p.returncode != 0 or not lines:
        raise RuntimeError(f"dry run of {overrides} failed:\n{p.stdout[-2000:]}\n{p.stderr[-4000:]}")
    return json.loads(lines[-1][len("RESULT ") :])


def run(overrides: list[str], run_dir: str, interval: float = 0.2, checkout: str | None = None) -> dict:
    """A real run in a child process, its resident memory sampled with the stage of each sample.

    ``checkout``: the project directory whose ``experiments.run`` and ``rpsr_jax`` run (default: this one's).
    """
    cmd = [
        sys.executable,
        "-m",
        "experiments.run",
        *overrides,
        f"run_dir={run_dir}",
        "overwrite=true",
        "train.progress=false",
    ]
    env = None
    if checkout is not None:
        env = {**os.environ, "PYTHONPATH": os.path.abspath(checkout)}
    t0 = time.time()
    p = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1, cwd=checkout, env=env
    )
    stage, log = ["start"], []

    def read():
        for line in p.stdout:
            log.append(line)
            for prefix, name in STAGES:
                if line.startswith(prefix):
                    stage[0] = name

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    peaks: dict[str, int] = {}
    seconds: dict[str, float] = {}
    last = time.time()
    while p.poll() is None:
        rss = memory.resident_bytes(p.pid)
        now = time.time()
        if rss is not None:
            peaks[stage[0]] = max(peaks.get(stage[0], 0), rss)
            seconds[stage[0]] = seconds.get(stage[0], 0.0) + (now - last)
        last = now
        time.sleep(interval)
    reader.join(timeout=5)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{''.join(log[-40:])}")
    summary = json.load(open(os.path.join(checkout or ".", run_dir, "summary.json")))
    return {
        "peak_rss_bytes": max(peaks.values()),
        "peak_rss_by_stage": peaks,
        "seconds_by_stage": seconds,
        "wall_seconds": time.time() - t0,
        "summary_wall_seconds": summary.get("wall_seconds"),
        "prepare_seconds": summary.get("prepare_seconds"),
        "compile_seconds": summary.get("compile_seconds"),
    }


def _gb(b) -> str:
    return "-" if b is None else f"{b / 1e9:.2f}"


def _s(seconds) -> str:
    return "-" if seconds is None else f"{seconds:.0f}"


def _ordered(cases: dict) -> list[tuple[str, dict]]:
    """The cases in CASES' order, each older checkout's ``<case>@<commit>`` just before its case."""
    order = list(CASES)

    def key(item):
        base, older, _ = item[0].partition("@")
        return (order.index(base) if base in order else len(order), 0 if older else 1)

    return sorted(cases.items(), key=key)


def table(cases: dict) -> list[str]:
    rows = [
        "| case | overrides | preparation temp / args / outputs per device (GB) | chunk temp (GB) | "
        "estimated peak (GB) | peak RSS (GB): compile / preparation / training | peak RSS (GB) | "
        "wall s (preparation s, of it compiling s) | training episodes | date, commit |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, c in _ordered(cases):
        a, r = c.get("analysis"), c.get("run")
        prep = a["memory"]["prepare"] if a else None
        prep_s = "-" if prep is None else f"{_gb(prep['temp'])} / {_gb(prep['argument'])} / {_gb(prep['output'])}"
        chunk_s = _gb(a["memory"]["chunk"]["temp"]) if a else "-"
        est = _gb(a["memory_estimate_bytes"]) if a else "-"
        if r:
            st = r["peak_rss_by_stage"]
            by = " / ".join(_gb(st.get(k)) for k in ("compile", "preparation", "training"))
            peak = _gb(r["peak_rss_bytes"])
            wall = (
                f"{r['summary_wall_seconds']:.0f} ({r['prepare_seconds']:.0f}, {_s(r['compile_seconds'])})"
                if r.get("summary_wall_seconds") is not None
                else "-"
            )
        else:
            by = peak = wall = "-"
        eps = c.get("train_episodes") or "all"
        rows.append(
            f"| {name} | `{' '.join(c['overrides']) or '(none)'}` | {prep_s} | {chunk_s} | {est} | {by} | "
            f"{peak} | {wall} | {eps} | {c['date']}, {c['commit']} |"
        )
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="default,default_kframes", help=f"comma-separated, of: {', '.join(CASES)}")
    ap.add_argument("--parts", default="analysis,run", help="analysis, run or both")
    ap.add_argument(
        "--train-episodes",
        type=int,
        default=None,
        help="cut each run's training to this many episodes a seed (default: the budget's)",
    )
    ap.add_argument("--run-root", default="/tmp/rpsr_memory_runs")
    ap.add_argument("--out", default=OUT)
    ap.add_argument("--record", action="store_true", help="rewrite RESULTS.md's section from --out")
    ap.add_argument(
        "--checkout",
        default=None,
        help="run the cases with the project checked out in this directory (e.g. a git worktree of an older "
        "commit); kept as <case>@<commit>, run part only",
    )
    args = ap.parse_args(argv)
    argv = sys.argv[1:] if argv is None else argv
    cases = json.load(open(args.out)) if os.path.exists(args.out) else {}
    parts = set(args.parts.split(","))
    if args.checkout is not None:
        if not os.path.isfile(os.path.join(args.checkout, "experiments", "run.py")):
            ap.error(f"--checkout {args.checkout}: no experiments/run.py there (a checkout of this project?)")
        if parts != {"run"}:
            ap.error("--checkout measures the run part only: add --parts run")
    commit = code_version(args.checkout or ".")  # "+changes": the code run differed from the commit's
    for name in [c for c in args.cases.split(",") if c]:
        if name not in CASES:
            ap.error(f"unknown case {name!r}; choose from {', '.join(CASES)}")
        ov = list(CASES[name])
        if args.train_episodes is not None:
            ov.append(f"train.episodes={args.train_episodes}")
        entry = {
            "overrides": ov,
            "command": "python -m benchmarks.memory " + " ".join(argv),
            "machine": machine(),
            "date": datetime.date.today().isoformat(),
            "commit": commit,
            "train_episodes": args.train_episodes,
        }
        if "analysis" in parts:
            print(f"[{name}] dry run", flush=True)
            entry["analysis"] = analysis(ov)
        key = name if args.checkout is None else f"{name}@{commit}"
        if "run" in parts:
            print(f"[{key}] run", flush=True)
            entry["run"] = run(ov, os.path.join(args.run_root, key), checkout=args.checkout)
        cases[key] = {**cases.get(key, {}), **entry}
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        with open(args.out, "w") as f:  # after every case: nothing measured is lost
            json.dump(cases, f, indent=2)
    rows = table(cases)
    print("\n" + "\n".join(rows))
    if args.record:
        from benchmarks._results import write_section

        machines = sorted({c["machine"] for c in cases.values()})
        commands = sorted({c["command"] for c in cases.values()})
        write_section(
            SECTION,
            [
                f"Generated by `benchmarks/memory.py` from `{args.out}`; commands: "
                + "; ".join(f"`{c}`" for c in commands)
                + f"; machine: {'; '.join(machines)}.",
                "Preparation and chunk bytes: XLA's `memory_analysis()` of the compiled programs, per device "
                "(`train.dry_run=true`); estimated peak: the run's preflight estimate (rpsr_jax/train/memory.py). "
                "Peak RSS: the run's child process sampled every 0.2 s, by the stage its output was in; wall, "
                "preparation (compile included) and compile seconds from its summary.json. "
                "'training episodes': the training cut to that many episodes a seed (the replay buffers are "
                "allocated whole at its start), or the budget's. A case named `<case>@<commit>` is that case run "
                "with `--checkout` on a git worktree of that commit (the project as it was then), on the date "
                "given: its before/after pair with the case below it.",
                "",
                *rows,
            ],
        )


if __name__ == "__main__":
    main()
