"""A/B of the filter update's solve and its loop unrolling, on the training step.

For each variant ``<solve>:<unroll>`` (``rpsr_jax.psr.filter.spd_solve`` and
``SOLVE_UNROLL``; solve ``cholesky`` = ``linalg.spd_solve``, the library's,
``sweep`` = ``linalg.spd_solve_sweep``; ``lapack`` = ``linalg.spd_solve_lapack``,
the library's for BPTT (under vmap: the sweep); ``lapackmap``: the same with
``batched="map"`` (under vmap: LAPACK matrix by matrix in a ``lax.map``);
``planes`` = ``psr.batched_cholesky_solve`` (unrolled, elementwise over the
batch of seeds; no loop, so its unroll is ignored);
unroll 1, 4 or ``full``, of the loops where there are any) and seed count, in one process: the compile-and-first-run time of
a CartPole RPSR-DQN training chunk (no persistent cache) and its steady rate
over ``--chunks`` more chunks.

    python -m benchmarks.unroll_ab --variants cholesky:1,cholesky:4,sweep:1,sweep:4 --seeds 1,8

Prints a table, writes JSON (``--out``) and, with ``--record``, the
"## Filter solve in the training step" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import time

import jax

from benchmarks import train_throughput
from benchmarks._results import write_section
from rpsr_jax.psr import filter as psr_filter
from rpsr_jax.psr import linalg

SECTION = "## Filter solve in the training step"
SOLVES = {"sweep": linalg.spd_solve_sweep, "cholesky": linalg.spd_solve,
          "lapack": linalg.spd_solve_lapack,
          "lapackmap": lambda g, r, unroll=False: linalg.spd_solve_lapack(g, r, unroll, batched="map"),
          "planes": lambda g, r, unroll=False: psr_filter.batched_cholesky_solve(g[None], r[None])[0]}
# Preparation cut down (it is not what is measured): 40 short exploration episodes, no refinement.
PREP = {"algo.psr.explore_episodes": 40, "algo.psr.explore_max_len": 60, "algo.psr.refine": False}


def parse_variant(v: str) -> tuple[str, str]:
    solve, _, unroll = v.partition(":")
    if solve not in SOLVES or not (unroll == "full" or unroll.isdigit() and int(unroll) >= 1):
        raise ValueError(f"unknown variant {v!r}: <{'|'.join(SOLVES)}>:<1|4|...|full>")
    return solve, unroll


def measure(variant: str, seeds: int, chunk_steps: int, chunks: int) -> dict:
    solve, unroll = parse_variant(variant)
    saved = psr_filter.spd_solve, psr_filter.SOLVE_UNROLL
    # read when the chunk is traced
    psr_filter.spd_solve, psr_filter.SOLVE_UNROLL = SOLVES[solve], True if unroll == "full" else int(unroll)
    try:
        r = train_throughput.measure("cartpole", seeds, "rpsr_dqn", chunk_steps, chunks, PREP)
    finally:
        psr_filter.spd_solve, psr_filter.SOLVE_UNROLL = saved
    return {"variant": variant, "seeds": seeds, "first_chunk_s": r["first_chunk_s"], "steps_per_s": r["steps_per_s"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", default="cholesky:1,cholesky:4,sweep:1,sweep:4")
    ap.add_argument("--seeds", default="1,8")
    ap.add_argument("--chunk-steps", type=int, default=1000)
    ap.add_argument("--chunks", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/unroll_ab_cpu.json")
    ap.add_argument("--record", action="store_true", help="also write the RESULTS.md section")
    args = ap.parse_args(argv)
    for v in args.variants.split(","):
        try:
            parse_variant(v)
        except ValueError as e:
            ap.error(str(e))
    jax.config.update("jax_enable_compilation_cache", False)  # compile times are part of the measurement
    rows = []
    for s in [int(x) for x in args.seeds.split(",")]:
        for v in args.variants.split(","):
            r = measure(v, s, args.chunk_steps, args.chunks)
            rows.append(r)
            print(f"seeds={s} {v:>13}: first chunk {r['first_chunk_s']:6.1f} s, {r['steps_per_s']:8.0f} env steps/s",
                  flush=True)
    meta = {"command": "python -m benchmarks.unroll_ab " + " ".join(argv if argv is not None else __import__("sys").argv[1:]),
            "date": datetime.datetime.now().isoformat(timespec="seconds"), "devices": [str(d) for d in jax.devices()],
            "cpu_count": os.cpu_count(), "jax": jax.__version__}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    table = ["| seeds | solve:unroll | first chunk (compile + run) s | env steps/s |", "|---|---|---|---|"]
    table += [f"| {r['seeds']} | {r['variant']} | {r['first_chunk_s']:.1f} | {r['steps_per_s']:.0f} |" for r in rows]
    print("\n" + "\n".join(table))
    if args.record:
        write_section(SECTION, [
            f"Command: `{meta['command']}`; devices {meta['devices']}, {meta['cpu_count']} CPU cores, jax {meta['jax']}; "
            f"date {meta['date']}. Generated from `{args.out}`. CartPole RPSR-DQN training chunks of {args.chunk_steps} "
            "steps (p = 20, K_o = 20), compile cache off, every variant in one process; `full` unrolls every "
            "iteration of the solve's loops; the first row of each seed count is the library's default. The "
            "section replaces 'Cholesky unrolling' (2026-12-13, the Cholesky solve at unroll 1, 4 and full: "
            "in this file's git history).", "", *table])

if __name__ == "__main__":
    main()
