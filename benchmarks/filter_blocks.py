"""Block size and solver of `psr.filter_scan_batched(..., block=n)`, in one process.

For p = 20 and B streams (default 4096) scanned over --steps steps: the unblocked
scan and blocks of each --blocks size, with the unrolled and the LAPACK solve;
every configuration is timed --rounds times, interleaved, and the best kept, so
that the rows compare (this shared 2-core machine's speed drifts from minute to
minute). Parameters and inputs are filter_throughput's (non-collapsing states,
checked).

    python -m benchmarks.filter_blocks --record

Prints a table, writes JSON (--out) and, with --record, the "## Filter blocks"
section of benchmarks/RESULTS.md. It chose filter_throughput.BLOCK.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._results import write_section
from benchmarks.filter_throughput import MATMUL_REPS, flops_core, params, state_norm, timeit
from rpsr_jax import psr

SECTION = "## Filter blocks"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--blocks", default="8,16,32,64,256")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default="benchmarks/results/filter_blocks_cpu.json")
    ap.add_argument("--record", action="store_true", help="also write the RESULTS.md section")
    args = ap.parse_args(argv)
    p, B, T = 20, args.batch, args.steps
    P = params(p)
    rng = np.random.default_rng(1)
    po = jnp.asarray(rng.normal(size=(T, B, p)) / np.sqrt(p), jnp.float32)
    pa = jnp.asarray(rng.normal(size=(T, B, p)) / np.sqrt(p), jnp.float32)
    q0 = jnp.asarray(rng.normal(size=(B, p)) / np.sqrt(p), jnp.float32)
    configs = [(blk, solver) for blk in [None] + [int(b) for b in args.blocks.split(",") if b]
               for solver in ("unrolled", "lapack")]
    runs = {}
    for blk, solver in configs:
        f = jax.jit(lambda q, o, a, b=blk, s=solver: psr.filter_scan_batched(P, q, o, a, solver=s, block=b))
        runs[(blk, solver)] = (f, state_norm(f(q0, po, pa), f"block={blk} {solver}"))  # compiles, checks
    best = {k: np.inf for k in runs}
    for _ in range(args.rounds):
        for k, (f, _) in runs.items():
            t0 = time.perf_counter(); jax.block_until_ready(f(q0, po, pa))
            best[k] = min(best[k], time.perf_counter() - t0)
    n = 2048
    rate = 2 * n ** 3 / timeit(jax.jit(lambda x: x @ x), jnp.ones((n, n), jnp.float32), reps=MATMUL_REPS)
    fl = flops_core(p, *([p] * 7))
    rows = [dict(block=blk, solver=s, updates_per_s=B * T / best[(blk, s)],
                 frac_matmul=B * T / best[(blk, s)] * fl / rate, state_norm=runs[(blk, s)][1])
            for blk, s in configs]
    meta = dict(command="python -m benchmarks.filter_blocks " + " ".join(argv if argv is not None else sys.argv[1:]),
                date=datetime.datetime.now().isoformat(timespec="seconds"), cpus=os.cpu_count(),
                jax=jax.__version__, p=p, batch=B, steps=T, rounds=args.rounds, matmul_gflops=rate / 1e9)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=1)
    table = ["| block | solver | updates/s | fraction of matmul |", "|---|---|---|---|"]
    table += [f"| {r['block'] or 'none'} | {r['solver']} | {r['updates_per_s']:.3g} | {r['frac_matmul']:.1%} |"
              for r in rows]
    print("\n".join(table))
    if args.record:
        write_section(SECTION, [
            f"Command: `{meta['command']}`; {meta['cpus']} CPU cores, jax {meta['jax']}; date {meta['date']}. "
            f"Generated from `{args.out}`. p = {p}, B = {B}, {T} steps; best of {args.rounds} interleaved rounds "
            f"after a compile-and-check call. Float32 2048^2 matmul measured after the rounds (best of {MATMUL_REPS} calls): "
            f"{meta['matmul_gflops']:.1f} GFLOP/s. `psr.filter_scan_batched(..., solver, block)`; one JAX "
            "device (for the sharded path see 'Filter throughput').", "", *table])


if __name__ == "__main__":
    main()
