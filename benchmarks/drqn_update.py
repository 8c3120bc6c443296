"""DRQN's update taken apart, beside DQN-kframes' update: where its time goes and what its arithmetic allows.

    python -m benchmarks.drqn_update                          # CartPole's default config, 2 seeds, one CPU device
    python -m benchmarks.drqn_update --rounds 5 --record

Each row is one jitted program: ``--updates`` calls of its work in a ``lax.scan``, vmapped
over ``--seeds`` seeds on one CPU device, timed ``--rounds`` times interleaved with the
other rows (the median kept), in µs per update per seed. The learners are the run's
(``train.loop.build`` of ``experiments.run``'s CPU default config, ``algo`` set), each
replay buffer filled to its capacity with random values, as it is after the first
50,000 steps:

* ``learn``: the learner's ``learn`` (the replay sample, the TD loss's gradient, Adam).
* ``sample``: the replay sample alone (DRQN: 64 sequences of 8 steps from the per-env ring).
* DRQN's parts, each on a batch it samples (so each includes ``sample``), from
  ``agents.drqn``'s functions: ``sample + unroll fwd+bwd``, the gradient of the online
  network's unroll (``drqn.unroll``) over the batch; ``sample + unroll fwd``, that unroll
  alone; ``sample + LSTM products``, its matrix products alone (``[B, H] @ [H, 4H]`` and
  ``[B, d] @ [d, 4H]`` for each of the T steps).

Floating-point operations of one update come from the shapes (a multiply-add counts 2;
``flops``). Prints a table, writes JSON (``--out``); ``--record`` writes RESULTS.md's section.
"""

from __future__ import annotations

import argparse
import functools
import json
import time

from benchmarks._results import RESULTS_MD, provenance, run_meta, save_and_print, write_section

SECTION = "## DRQN's update taken apart"
OUT = "benchmarks/results/drqn_update_cpu.json"


def flops(algo: str, batch: int, d: int, hidden: int, actions: int, seq_len: int = 8) -> int:
    """Multiply-adds x 2 of one update from the shapes.

    DRQN: 2 B (d + H) 4H for an LSTM step and 2 B H A for the head, over the T steps of the online
    unroll, the target's, the target's step on each stored next input, and twice the online unroll's
    for its backward pass (5 unrolls). DQN: 2 B (d H + H A) for a forward pass of the one-hidden-layer
    network, online, target, and twice for the backward pass (4 passes).
    """
    if algo == "drqn":
        return 5 * seq_len * 2 * batch * ((d + hidden) * 4 * hidden + hidden * actions)
    return 4 * 2 * batch * (d * hidden + hidden * actions)


def _filled(state, key, capacity: int):
    """``state`` with every floating replay leaf random and the buffer full (its size ``capacity``)."""
    import jax
    import jax.numpy as jnp

    rep = state.learner.replay
    leaves, tree = jax.tree.flatten(rep.data)
    keys = jax.random.split(key, len(leaves))
    data = [
        jax.random.normal(k, x.shape, jnp.float32).astype(x.dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
        for k, x in zip(keys, leaves)
    ]
    rep = rep._replace(data=jax.tree.unflatten(tree, data), size=jnp.full_like(rep.size, capacity))
    return state._replace(learner=state.learner._replace(replay=rep))


def _rows(algo: str, seeds: int, updates: int):
    """``({row: (program, args)}, flops of one update)`` for ``algo``'s learner at the CPU default config."""
    import jax
    import jax.numpy as jnp

    from rpsr_jax.agents import drqn
    from rpsr_jax.agents import sequence_replay as srb
    from rpsr_jax.agents.replay import sample as flat_sample
    from rpsr_jax.train import loop
    from rpsr_jax.train.config import from_dict, resolve

    cfg = resolve(from_dict({"algo": {"name": algo}, "seeds": seeds, "train": {"progress": False}}))
    setup = loop.build(cfg)
    learner, hp = setup.learner, cfg.algo.dqn
    k_prep, k_agent = loop.seed_keys(cfg.seed, seeds)
    prepared, _ = loop.make_prepare(setup)(k_prep)
    state = loop.make_init(setup)(k_agent, prepared)
    fill = functools.partial(_filled, capacity=hp.buffer_capacity)
    state = jax.vmap(fill)(state, jax.random.split(jax.random.key(1), seeds))
    keys = jax.vmap(lambda k: jax.random.split(k, updates))(jax.random.split(jax.random.key(2), seeds))
    many = jnp.int32(10**6)  # every learning-starts threshold passed

    def scanned(one):  # one(learner state, key) -> value, run `updates` times, vmapped over seeds
        def run(ls, ks):
            return jax.lax.scan(lambda c, k: (c, one(c, k)), ls, ks)[1]

        return jax.jit(jax.vmap(run))

    def learn_loop(ls, ks):
        return jax.lax.scan(lambda c, k: learner.learn(c, many, k), ls, ks)[1]

    obs_dim = jax.tree.leaves(state.learner.replay.data)[0].shape[-1]
    n_act = int(setup.env.action_values.shape[0])
    rows = {"learn": (jax.jit(jax.vmap(learn_loop)), (state.learner, keys))}
    if algo != "drqn":
        sample = scanned(lambda ls, k: flat_sample(ls.replay, k, hp.batch_size))
        rows["sample"] = (sample, (state.learner, keys))
        return rows, flops(algo, hp.batch_size, obs_dim, hp.hidden[0], n_act)
    dh = cfg.algo.drqn
    size = int(hp.hidden[0])

    def batch_of(ls, k):  # the learner's sample: batch_size sequences of burn_in + seq_len steps
        return srb.sample(ls.replay, k, hp.batch_size, dh.burn_in + dh.seq_len)

    def online(params, seq):  # the online network's unroll over one sequence: [T, A]
        return drqn.unroll(drqn.fused_apply, params, drqn.zero_carry(size, seq.x.dtype), seq.x, seq.start)[2]

    def fwd_bwd(ls, k):
        seqs = batch_of(ls, k)
        return jax.grad(lambda p: jnp.mean(jax.vmap(lambda s: online(p, s))(seqs)))(ls.dqn.params)

    def fwd(ls, k):
        return jax.vmap(lambda s: online(ls.dqn.params, s))(batch_of(ls, k))

    def products(ls, k):  # the unroll's matrix products alone, batch-major
        seqs, lstm = batch_of(ls, k), ls.dqn.params["lstm"]
        xs = jnp.swapaxes(seqs.x, 0, 1)  # [T, B, d]

        def step(h, x):
            z = jnp.dot(h, lstm["kernel_h"]) + jnp.dot(x, lstm["kernel_i"])
            return z[:, :size], None

        return jax.lax.scan(step, jnp.zeros((hp.batch_size, size), xs.dtype), xs)[0]

    parts = (
        ("sample", batch_of),
        ("sample + unroll fwd+bwd", fwd_bwd),
        ("sample + unroll fwd", fwd),
        ("sample + LSTM products", products),
    )
    for name, fn in parts:
        rows[name] = (scanned(fn), (state.learner, keys))
    return rows, flops(algo, hp.batch_size, obs_dim, size, n_act, dh.seq_len)


def measure(seeds: int, updates: int, rounds: int) -> dict:
    import jax
    import numpy as np

    from rpsr_jax.train.xla import cpu_threefry_unrolled

    progs, work = {}, {}
    with cpu_threefry_unrolled():  # the run's lowering (train.loop.compile_programs)
        for algo in ("dqn_kframes", "drqn"):
            rows, work[algo] = _rows(algo, seeds, updates)
            for name, (fn, args) in rows.items():
                t0 = time.perf_counter()
                compiled = fn.lower(*args).compile()
                jax.block_until_ready(compiled(*args))
                progs[(algo, name)] = (compiled, args, time.perf_counter() - t0)
    times = {k: [] for k in progs}
    for _ in range(rounds):
        for k, (compiled, args, _) in progs.items():
            t0 = time.perf_counter()
            jax.block_until_ready(compiled(*args))
            times[k].append((time.perf_counter() - t0) / updates / seeds * 1e6)
    base = float(np.median(times[("dqn_kframes", "learn")]))
    out = []
    for (algo, name), ts in times.items():
        med = float(np.median(ts))
        row = {"algo": algo, "part": name, "us_per_update": ts, "median_us": med, "of_dqn_kframes_learn": med / base}
        if name == "learn":
            row.update(flops=work[algo], gflops=work[algo] / med / 1e3)
        row["first_call_s"] = progs[(algo, name)][2]
        out.append(row)
    return {"rows": out, "seeds": seeds, "updates": updates, "rounds": rounds}


def table(res: dict) -> list[str]:
    lines = [
        "| algo | part | µs per update per seed, each round | median | ÷ DQN-kframes' learn | flops per update | GFLOP/s |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in res["rows"]:
        each = ", ".join(f"{t:.1f}" for t in r["us_per_update"])
        fl, gf = (f"{r['flops']:,}", f"{r['gflops']:.1f}") if "flops" in r else ("", "")
        lines.append(
            f"| {r['algo']} | {r['part']} | {each} | {r['median_us']:.1f} | {r['of_dqn_kframes_learn']:.1f} | {fl} | {gf} |"
        )
    return lines


def record(json_path: str, md_path: str = RESULTS_MD) -> None:
    with open(json_path) as f:
        res = json.load(f)
    m = res["meta"]
    lines = [
        provenance(m, json_path),
        f"{res['seeds']} seeds vmapped on one CPU device, {res['updates']} updates a program call, "
        f"{res['rounds']} interleaved rounds; the rows and flops as `benchmarks/drqn_update.py`'s docstring "
        "defines them. The ratio column is of DQN-kframes' `learn`; issue 44's goal is a DRQN training step "
        "within 3 times DQN-kframes', and the rows below `sample` give what parts of DRQN's update cost alone.",
        "",
        *table(res),
    ]
    write_section(SECTION, lines, md_path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--updates", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--out", default=OUT)
    ap.add_argument("--record", action="store_true", help="write RESULTS.md's section from --out after measuring")
    args = ap.parse_args(argv)
    res = measure(args.seeds, args.updates, args.rounds)
    res["meta"] = run_meta("benchmarks.drqn_update", argv)
    save_and_print(res, args.out, table(res), record if args.record else None)


if __name__ == "__main__":
    main()
