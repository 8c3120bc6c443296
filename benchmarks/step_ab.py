"""A/B of the DQN agent's training step: the library's against the plain step, in one process.

The library's step (``rpsr_jax.agents.dqn_agent``, since 2026-12-18 14:00 UTC)
takes two shortcuts that give the same values:

* ``EMBED_ACTIONS``: the encoder's action embedding (RPSR-DQN: the action's
  random features phi_a) as a table over the discrete actions, computed once
  outside the training scan, instead of at every step;
* ``SKIP_IDLE_RESETS``: the encoder's episode-start states (RPSR-DQN: a second
  filter update) only on steps where an environment of some seed reset.

The peer is the plain step (both switched off: the library's step before).
Both are compiled for the same start state (after ``--warm`` chunks of
training), checked to give bit-identical states after ``--chunks`` chunks,
then timed in ``--rounds`` interleaved rounds (A, B, A, B, ...) of
``--chunks`` chunks each from that start. Seeds split over ``--devices`` JAX
CPU devices, as ``experiments.run`` does (the default: one per core).

    python -m benchmarks.step_ab [--tasks cartpole] [--seeds 8] [--devices 2] [--rounds 5] [--record]

Prints a table, writes JSON (``--out``) and, with ``--record``, the
"## Training step" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
import time


def _args(argv):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default="cartpole", help="comma-separated: cartpole, swimmer, reacher")
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--devices", type=int, default=2, help="JAX CPU devices the seeds split over")
    ap.add_argument("--chunk-steps", type=int, default=1000)
    ap.add_argument("--warm", type=int, default=6, help="training chunks before the measured start state")
    ap.add_argument("--chunks", type=int, default=3, help="chunks a round, per variant")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--out", default="benchmarks/results/step_ab_cpu.json")
    ap.add_argument("--record", action="store_true", help="also write the RESULTS.md section")
    args = ap.parse_args(argv)
    for name in ("seeds", "devices", "chunk_steps", "chunks", "rounds"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1")
    if args.warm < 0:
        ap.error("--warm must be >= 0")
    return args


SECTION = "## Training step"
# Preparation cut down (it is not what is measured): 40 short exploration episodes, no refinement.
PREP = {"explore_episodes": 40, "explore_max_len": 60, "refine": False}
VARIANTS = {"library": (True, True), "plain (peer)": (False, False)}  # (EMBED_ACTIONS, SKIP_IDLE_RESETS)


def measure(task: str, args) -> list[dict]:
    import jax
    import numpy as np

    from rpsr_jax.agents import algorithms, dqn_agent
    from rpsr_jax.train import distributed, loop
    from rpsr_jax.train.config import from_dict, resolve

    cfg = resolve(from_dict({"env": {"name": task}, "algo": {"name": "rpsr_dqn", "psr": PREP},
                             "seeds": args.seeds, "train": {"chunk_steps": args.chunk_steps}}))
    setup = loop.build(cfg)
    mesh = distributed.seed_mesh(args.seeds, args.devices)
    k_prep, k_agent = distributed.put(loop.seed_keys(cfg.seed, args.seeds), mesh)
    enc, _ = loop.make_prepare(setup, mesh)(k_prep)
    start = loop.make_init(setup, mesh)(k_agent, enc)
    chunk = loop.make_chunk(setup, args.chunk_steps, mesh)
    for _ in range(args.warm):
        start, _ = chunk(start)
    jax.block_until_ready(start)

    chunks, finals, resets = {}, {}, {}
    saved = dqn_agent.EMBED_ACTIONS, dqn_agent.SKIP_IDLE_RESETS
    try:
        for name, (embed, skip) in VARIANTS.items():
            dqn_agent.EMBED_ACTIONS, dqn_agent.SKIP_IDLE_RESETS = embed, skip  # read when traced
            agent = dqn_agent.make_agent(setup.venv, setup.spec.encoder, algorithms.agent_hyper(cfg))
            f = loop.make_chunk(setup._replace(agent=agent), args.chunk_steps, mesh)
            s, n_reset = start, 0
            t0 = time.perf_counter()
            for _ in range(args.chunks):  # compiles, then the check run
                s, m = f(s)
                n_reset += int(np.asarray(m.done).any(axis=(0, 2)).sum())
            jax.block_until_ready(s)
            print(f"{task} {name}: compile + first {args.chunks} chunks {time.perf_counter() - t0:.1f} s", flush=True)
            chunks[name], finals[name], resets[name] = f, s, n_reset
    finally:
        dqn_agent.EMBED_ACTIONS, dqn_agent.SKIP_IDLE_RESETS = saved
    ref = finals["plain (peer)"]
    same = all(np.array_equal(np.asarray(a), np.asarray(b))
               for a, b in zip(jax.tree.leaves(finals["library"]), jax.tree.leaves(ref)))
    if not same:
        raise SystemExit(f"{task}: the library's step and the plain step gave different states")
    times = {name: [] for name in chunks}
    for _ in range(args.rounds):
        for name, f in chunks.items():
            s = start
            t0 = time.perf_counter()
            for _ in range(args.chunks):
                s, _ = f(s)
            jax.block_until_ready(s)
            times[name].append((time.perf_counter() - t0) / args.chunks)
    steps = args.chunks * args.chunk_steps
    ep0, ep1 = np.asarray(start.episodes), np.asarray(ref.episodes)
    base = float(np.median(times["plain (peer)"]))
    rows = []
    for name, ts in times.items():
        rows.append({
            "task": task, "variant": name, "seeds": args.seeds, "devices": mesh.size,
            "seconds_per_chunk": ts, "median_s": float(np.median(ts)), "best_s": float(min(ts)),
            "peer_median_over_this": base / float(np.median(ts)),
            "env_steps_per_s_per_seed": args.chunk_steps * cfg.env.num_envs / float(np.median(ts)),
            "steps_with_a_reset": resets[name], "steps": steps,
            "mean_episode_length": float(steps * cfg.env.num_envs * args.seeds / max(int((ep1 - ep0).sum()), 1)),
            "bit_identical": same,
        })
    return rows


def main(argv=None):
    args = _args(argv)
    import jax

    jax.config.update("jax_num_cpu_devices", args.devices)  # before anything touches a device
    jax.config.update("jax_enable_compilation_cache", False)
    from benchmarks._results import write_section

    rows = []
    for task in args.tasks.split(","):
        rows += measure(task.strip(), args)
    meta = {"command": "python -m benchmarks.step_ab " + " ".join(argv if argv is not None else sys.argv[1:]),
            "date": datetime.datetime.now().isoformat(timespec="seconds"),
            "devices": [str(d) for d in jax.devices()], "cpu_count": os.cpu_count(), "jax": jax.__version__}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    table = ["| task | variant | s per chunk, each round | median | peer's median / this | env steps/s a seed "
             "(median) | steps with a reset | mean episode length |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        table.append(f"| {r['task']} | {r['variant']} | {', '.join(f'{t:.3f}' for t in r['seconds_per_chunk'])} | "
                     f"{r['median_s']:.3f} | {r['peer_median_over_this']:.2f} | {r['env_steps_per_s_per_seed']:.0f} | "
                     f"{r['steps_with_a_reset']} of {r['steps']} | {r['mean_episode_length']:.1f} |")
    print("\n" + "\n".join(table))
    if args.record:
        write_section(SECTION, [
            f"Command: `{meta['command']}`; devices {meta['devices']}, {meta['cpu_count']} CPU cores, "
            f"jax {meta['jax']}; date {meta['date']}. Generated from `{args.out}`. RPSR-DQN training chunks of "
            f"{args.chunk_steps} steps, {args.seeds} seeds split over the devices, from the state after "
            f"{args.warm} chunks of training (exploration cut down to {PREP}; it is not measured); compile "
            "cache off. `library`: the step with the encoder's action embedding as a table over the discrete "
            "actions and episode starts only on steps with a reset (rpsr_jax/agents/dqn_agent.py, "
            "EMBED_ACTIONS and SKIP_IDLE_RESETS); `plain (peer)`: both off, the library's step before "
            "2026-12-18 14:00 UTC. The two gave bit-identical states after the chunks of a round (checked "
            f"first). {args.rounds} interleaved rounds of {args.chunks} chunks each. 'steps with a reset': "
            "steps on which an environment of some seed ended its episode (the library's step computes "
            "episode starts on these only); early in training episodes are short, so later chunks (CartPole's "
            "episodes grow to 200 steps) skip more.",
            "",
            *table,
        ])


if __name__ == "__main__":
    main()
