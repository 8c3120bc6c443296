"""Runs a results folder's declared runs in order, skipping the finished ones.

    python -m experiments.sequence results/<folder>                 # every [[sequence]] of its results.toml
    python -m experiments.sequence results/<folder> checks full     # these sequences, in this order
    python -m experiments.sequence results/<folder> --only 'noise0.3-*' --dry-run

Each ``[[sequence]]`` of the folder's results.toml (``experiments.pages.description``) is a
command template over a grid: every assignment of the grid's axes, the first axis
outermost, less those its ``skip`` names, gives one run. A run whose ``done`` file
(default ``summary.json``) exists is finished and skipped; every other run is started in
turn from the repository root, its log (``log``) starting with one line (``# started
<UTC time> on <CPU>, <cores> cores, commit <hash>``) and holding the command's output and
GNU ``time -v``'s report. A leading ``python`` in a command is this interpreter. A run
that fails is reported and the next one starts.

A run stopped before its end (a killed process, a machine's session over) is resumed, not
started again: where its directory holds a checkpoint, its command's ``overwrite=true``
becomes ``resume=true``, so training goes on from the last checkpoint (``train.checkpoint_every``;
the preparation is in the first), or the preparation from its own last one where it is checkpointed
in parts (``train.prepare_checkpoint_every``). Its log is appended to, each invocation after its own
``# started`` line.

Exit status: 0 when every run is finished or ran, 1 when one failed, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import datetime
import fnmatch
import os
import pathlib
import shlex
import subprocess
import sys

from experiments.pages.description import ROOT, DescriptionError, Run, expand, load, rel
from rpsr_jax.train.results import CHECKPOINTS, PREPARE_CHECKPOINTS

TIME_V = ("/usr/bin/time", "-v")


def _header() -> str:
    """``# started <time> on <CPU>, <n> cores, commit <hash>``, the line each log starts with."""
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    model = "an unknown CPU"
    cpuinfo = pathlib.Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [
            line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")
        ]
        model = names[0] if names else model
    got = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    commit = got.stdout.strip() if got.returncode == 0 else "unknown"
    return f"# started {now} on {model}, {os.cpu_count()} cores, commit {commit}\n"


# A command's replacement of its run directory, and the same command continuing it from its last checkpoint.
OVERWRITE, RESUME = "overwrite=true", "resume=true"


def resumable(run: Run) -> bool:
    """Whether ``run``'s directory holds a checkpoint to resume from (a step orbax has finished writing), of
    its training or of its preparation in parts (``train.prepare_checkpoint_every``)."""
    dirs = (run.run_dir / CHECKPOINTS, run.run_dir / PREPARE_CHECKPOINTS)
    return any(d.is_dir() and any(p.name.isdigit() for p in d.iterdir()) for d in dirs)


def command(run: Run) -> list[str]:
    """``run``'s command line: a leading ``python`` is this interpreter; ``overwrite=true`` is ``resume=true``
    where the run is resumable."""
    argv = [sys.executable, *run.argv[1:]] if run.argv[:1] == ("python",) else list(run.argv)
    return [RESUME if a == OVERWRITE else a for a in argv] if resumable(run) else argv


def start(run: Run, wrap: tuple[str, ...]) -> int:
    """Runs ``command(run)`` from the repository root under ``wrap`` (e.g. GNU time -v), its output appended
    to its log."""
    argv = command(run)
    run.log.parent.mkdir(parents=True, exist_ok=True)
    with open(run.log, "a") as log:
        log.write(_header())
        log.flush()
        return subprocess.run([*wrap, *argv], cwd=ROOT, stdout=log, stderr=subprocess.STDOUT).returncode


def _selected(runs: list[Run], only: list[str]) -> list[Run]:
    if not only:
        return runs
    return [r for r in runs if any(fnmatch.fnmatch(r.name, p) or fnmatch.fnmatch(r.run_dir.name, p) for p in only)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.sequence",
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n", 2)[2],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("folder", type=pathlib.Path, help="a results folder with a results.toml")
    ap.add_argument("sequences", nargs="*", help="names of its [[sequence]] tables (default: every one, in order)")
    ap.add_argument(
        "--only", action="append", default=[], metavar="PATTERN", help="only the runs whose name matches (fnmatch)"
    )
    ap.add_argument("--dry-run", action="store_true", help="list what would run and what is finished; run nothing")
    ap.add_argument("--no-time", action="store_true", help=f"run without {' '.join(TIME_V)}")
    args = ap.parse_args(argv)
    try:
        desc = load(args.folder)
        by_name = {s.name: s for s in desc.sequences}
        unknown = [n for n in args.sequences if n not in by_name]
        if unknown or not by_name:
            raise DescriptionError(
                f"sequences: {', '.join(unknown) or 'none'} not in {desc.rel}/results.toml "
                f"(its sequences: {', '.join(by_name) or 'none'})"
            )
        runs = [r for n in args.sequences or list(by_name) for r in expand(desc.folder, by_name[n])]
    except DescriptionError as e:
        ap.error(str(e))
    wrap = () if args.no_time else TIME_V
    if wrap and not pathlib.Path(wrap[0]).is_file():
        ap.error(f"{wrap[0]} is not installed (GNU time); pass --no-time to run without it")
    failed = []
    for run in _selected(runs, args.only):
        if run.finished:
            print(f"finished: {run.name}")
            continue
        again = resumable(run)
        if args.dry_run:
            print(f"would {'resume' if again else 'run'}: {run.name}: {shlex.join(command(run))} >> {rel(run.log)}")
            continue
        print(f"{'resuming' if again else 'running'}: {run.name} (log {rel(run.log)})", flush=True)
        code = start(run, wrap)
        if code != 0:
            print(f"failed: {run.name}: exit status {code}, see {rel(run.log)}", file=sys.stderr)
            failed.append(run.name)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
