"""A/B of the Cholesky loop unrolling in the filter update, on the training step.

For each unroll value (``rpsr_jax.psr.filter.CHOLESKY_UNROLL``) and seed count,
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

from rpsr_jax.psr import filter as psr_filter
from rpsr_jax.train import loop
from rpsr_jax.train.config import from_dict, resolve

SECTION = "## Cholesky unrolling"


def measure(unroll: str, seeds: int, chunk_steps: int, chunks: int) -> dict:
    psr_filter.CHOLESKY_UNROLL = True if unroll == "full" else int(unroll)
    cfg = resolve(from_dict({
        "algo": {"name": "rpsr_dqn", "psr": {"explore_episodes": 40, "explore_max_len": 60, "refine": False}},
        "seeds": seeds, "train": {"chunk_steps": chunk_steps},
    }))
    setup = loop.build(cfg)
    kp, ka = loop.seed_keys(0, seeds)
    state = loop.make_init(setup)(ka, loop.make_prepare(setup)(kp)[0])
    chunk = loop.make_chunk(setup, chunk_steps)  # a new jit: traced with this unroll value
    t0 = time.perf_counter()
    state, _ = chunk(state)
    jax.block_until_ready(state)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(chunks):
        state, _ = chunk(state)
    jax.block_until_ready(state)
    rate = chunks * chunk_steps * seeds / (time.perf_counter() - t0)
    return {"unroll": unroll, "seeds": seeds, "first_chunk_s": first, "steps_per_s": rate}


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
        md = "benchmarks/RESULTS.md"
        text = open(md).read()
        block = "\n".join([SECTION, "", f"Command: `{meta['command']}`; devices {meta['devices']}, {meta['cpu_count']} CPU "
                           f"cores, jax {meta['jax']}; date {meta['date']}. Generated from `{args.out}`. CartPole "
                           "RPSR-DQN training chunks of "
                           f"{args.chunk_steps} steps (p = 20, K_o = 20), compile cache off, every variant in one process; "
                           "`full` unrolls all 20 iterations of each column loop.", ""] + table) + "\n"
        if SECTION + "\n" in text:
            head, rest = text.split(SECTION + "\n", 1)
            nxt = rest.find("\n## ")
            text = head + block + ("\n" + rest[nxt + 1:] if nxt >= 0 else "")
        else:
            text = text.rstrip("\n") + "\n\n" + block
        open(md, "w").write(text)


if __name__ == "__main__":
    main()
