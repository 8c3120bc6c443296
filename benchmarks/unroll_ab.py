"""A/B of the loop unrolling of the filter update's solve, on the training step.

For each unroll value (``rpsr_jax.psr.filter.SOLVE_UNROLL``) and seed count,
in one process: the compile-and-first-run time of a CartPole RPSR-DQN training
chunk (no persistent cache) and its steady rate over ``--chunks`` more chunks.

    python -m benchmarks.unroll_ab --unroll 1,4,full --seeds 1,8

Prints a table, writes JSON (``--out``) and, with ``--record``, the
"## Cholesky unrolling" section of benchmarks/RESULTS.md.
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

SECTION = "## Cholesky unrolling"
# Preparation cut down (it is not what is measured): 40 short exploration episodes, no refinement.
PREP = {"algo.psr.explore_episodes": 40, "algo.psr.explore_max_len": 60, "algo.psr.refine": False}


def measure(unroll: str, seeds: int, chunk_steps: int, chunks: int) -> dict:
    psr_filter.SOLVE_UNROLL = True if unroll == "full" else int(unroll)  # read when the chunk is traced
    r = train_throughput.measure("cartpole", seeds, "rpsr_dqn", chunk_steps, chunks, PREP)
    return {"unroll": unroll, "seeds": seeds, "first_chunk_s": r["first_chunk_s"], "steps_per_s": r["steps_per_s"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--unroll", default="1,4,full")
    ap.add_argument("--seeds", default="1,8")
    ap.add_argument("--chunk-steps", type=int, default=1000)
    ap.add_argument("--chunks", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/unroll_ab_cpu.json")
    ap.add_argument("--record", action="store_true", help="also write the RESULTS.md section")
    args = ap.parse_args(argv)
    jax.config.update("jax_enable_compilation_cache", False)  # compile times are part of the measurement
    rows = []
    for s in [int(x) for x in args.seeds.split(",")]:
        for u in args.unroll.split(","):
            r = measure(u, s, args.chunk_steps, args.chunks)
            rows.append(r)
            print(f"seeds={s} unroll={u:>4}: first chunk {r['first_chunk_s']:6.1f} s, {r['steps_per_s']:8.0f} env steps/s",
                  flush=True)
    meta = {"command": "python -m benchmarks.unroll_ab " + " ".join(argv if argv is not None else __import__("sys").argv[1:]),
            "date": datetime.datetime.now().isoformat(timespec="seconds"), "devices": [str(d) for d in jax.devices()],
            "cpu_count": os.cpu_count(), "jax": jax.__version__}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    table = ["| seeds | unroll | first chunk (compile + run) s | env steps/s |", "|---|---|---|---|"]
    table += [f"| {r['seeds']} | {r['unroll']} | {r['first_chunk_s']:.1f} | {r['steps_per_s']:.0f} |" for r in rows]
    print("\n" + "\n".join(table))
    if args.record:
        write_section(SECTION, [
            f"Command: `{meta['command']}`; devices {meta['devices']}, {meta['cpu_count']} CPU cores, jax {meta['jax']}; "
            f"date {meta['date']}. Generated from `{args.out}`. CartPole RPSR-DQN training chunks of {args.chunk_steps} "
            "steps (p = 20, K_o = 20), compile cache off, every variant in one process; `full` unrolls all 20 "
            "iterations of each column loop.", "", *table])

if __name__ == "__main__":
    main()
