"""A/B of two parts of RPSR-DQN's preparation, the library's against its peer, in one process.

* ``bandwidth``: ``psr.features.percentile_bandwidth`` (the exact percentile of
  pairwise squared distances of up to ``max_bandwidth_rows`` rows; five maps a
  fit) with the library's radix selection against the bisection of 33 counting
  passes it replaced on 2026-12-18 (kept here as the peer, ``_bisection_order_stats``),
  on ``--rows`` random rows; the two must give the same bandwidth.
* ``refine``: ``psr.refine`` of one seed's real fitted CartPole model
  (``budget=paper``: 1000 exploration episodes of up to 200 steps) for
  ``--epochs`` epochs, with refinement's features computed a block of
  trajectories at a time (``features.apply_features_blocked``, the library's)
  against all at once (``features.apply_features``, before 2026-12-18 11:00
  UTC); also the compiled temporaries of each. The two must give the same
  validation losses.
* ``obsproj``: the same refinement with the filter's observation step
  (``psr.filter._condition_on_obs``) as the library has it (U_efo's axes
  transposed by ``jnp.transpose`` before its product with v, which XLA hoists
  out of the scan) against the ``einsum`` over U_efo's middle axis it replaced on
  2026-12-18 15:00 UTC (XLA then copied the transposed basis at every step of
  the scan and of its backward pass). The same validation losses up to float32
  rounding (rtol 1e-5).

Every variant is compiled first and then run ``--rounds`` times, interleaved
(A, B, A, B, ...), on one CPU device; the table gives each round's seconds.

    python -m benchmarks.prepare_parts [--parts bandwidth,refine,obsproj] [--rounds 3] [--epochs 5] [--rows 10000] [--record]

Prints a table, writes JSON (``--out``) and, with ``--record``, the
"## Preparation parts" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import json
import os
import sys
import time

import jax

jax.config.update("jax_num_cpu_devices", 1)  # before anything touches a device

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks._results import write_section  # noqa: E402
from rpsr_jax.psr import features  # noqa: E402

SECTION = "## Preparation parts"
refine_mod = importlib.import_module("rpsr_jax.psr.refine")  # psr.refine is the function


def _bisection_order_stats(vals, valid, rank):
    """The peer: ``features._masked_order_stats`` as it was before 2026-12-18 (bisection over
    the float32 bit patterns, 33 counting passes)."""
    bits = jax.lax.bitcast_convert_type(vals.astype(jnp.float32), jnp.int32)
    inf = jnp.int32(0x7F800000)
    bits = jnp.where(valid, jnp.maximum(bits, 0), inf)

    def body(_, lohi):
        lo, hi = lohi
        mid = lo + (hi - lo) // 2
        ok = jnp.sum(bits <= mid, dtype=jnp.int32) > rank
        return jnp.where(ok, lo, mid + 1), jnp.where(ok, mid, hi)

    lo, _ = jax.lax.fori_loop(0, 32, body, (jnp.int32(0), inf))
    n_le = jnp.sum(bits <= lo, dtype=jnp.int32)
    n_valid = jnp.sum(valid, dtype=jnp.int32)
    nxt = jnp.min(jnp.where(bits > lo, bits, inf))
    hi = jnp.where((n_le > rank + 1) | (rank + 1 >= n_valid), lo, nxt)
    return jax.lax.bitcast_convert_type(jnp.stack([lo, hi]), jnp.float32)


def _condition_on_obs_einsum(params, c_efo_fa, c_oo, obs_feat, bptt=False):
    """The peer: ``filter._condition_on_obs`` as it was before 2026-12-18 15:00 UTC (U_efo
    contracted over its middle axis by ``einsum``: XLA transposed the basis, a copy, at every
    step of a scan and of its backward pass)."""
    from rpsr_jax.psr import filter as pf

    k_o = obs_feat.shape[0]
    k_efo = params.U_efo.shape[1]
    k_fo = params.U_efo.shape[0] // k_o
    g = c_oo.T @ c_oo + params.reg * jnp.eye(k_o, dtype=c_oo.dtype)
    rhs = obs_feat @ c_oo
    v = pf.bptt_spd_solve(g, rhs, unroll=pf.BPTT_SOLVE_UNROLL) if bptt else pf.spd_solve(g, rhs, unroll=pf.SOLVE_UNROLL)
    a = jnp.einsum("jir,i->jr", params.U_efo.reshape(k_fo, k_o, k_efo), v)
    return (a @ c_efo_fa).reshape(-1) @ params.U_st


def _compile(fn, *args):
    c = jax.jit(fn).lower(*args).compile()
    return c, c.memory_analysis().temp_size_in_bytes


def bandwidth_variants(rows: int):
    key = jax.random.PRNGKey(0)
    x = jax.random.normal(key, (int(rows * 1.6), 30))  # a past-window-like input; max_rows subsamples
    mask = jax.random.uniform(jax.random.PRNGKey(1), (x.shape[0],)) < 0.95
    out = {}
    for name, stats in (("radix (library)", features._masked_order_stats), ("bisection (peer)", _bisection_order_stats)):
        orig = features._masked_order_stats
        features._masked_order_stats = stats  # read at trace time
        try:
            c, temp = _compile(lambda k, x, m: features.percentile_bandwidth(k, x, m, 90.0, rows), key, x, mask)
        finally:
            features._masked_order_stats = orig
        out[name] = (c, (key, x, mask), temp)
    return out


def refine_variants(epochs: int, part: str = "refine"):
    import dataclasses

    from rpsr_jax import psr
    from rpsr_jax.agents import rpsr_dqn
    from rpsr_jax.envs.rollout import random_episodes
    from rpsr_jax.train import loop
    from rpsr_jax.train.config import from_dict, resolve

    cfg = resolve(from_dict({"env": {"name": "cartpole"}, "algo": {"name": "rpsr_dqn"}, "seeds": 1, "budget": "paper"}))
    env = loop.build(cfg).env.without_time_limit()
    fit_cfg = rpsr_dqn.psr_config(cfg)
    rcfg = dataclasses.replace(rpsr_dqn.refine_config(cfg), max_epochs=epochs)
    n, t = int(cfg.algo.psr.explore_episodes), int(cfg.algo.psr.explore_max_len)
    key = loop.seed_keys(cfg.seed, 1)[0][0]

    def explore_fit(key):
        k_explore, _, k_fit = jax.random.split(key, 3)
        data = random_episodes(env, k_explore, n, t)
        return psr.fit(k_fit, data.obs, data.act, data.lengths, fit_cfg), data

    model, data = jax.block_until_ready(jax.jit(explore_fit)(key))
    args = (model, data.obs, data.act, data.lengths)
    out = {}

    def run(m, o, a, ln):  # each variant compiles its own `lambda *a: run(*a)`: jax.jit caches
        return psr.refine(m, o, a, ln, rcfg)[1]  # traces by function, and the patches act at trace time
    if part == "obsproj":
        from rpsr_jax.psr import filter as pf

        lib = pf._condition_on_obs
        for name, cond in (("basis transposed outside the scan (library)", lib),
                           ("einsum over the middle axis (peer)", _condition_on_obs_einsum)):
            pf._condition_on_obs = cond  # read at trace time
            try:
                c, temp = _compile(lambda *a: run(*a), *args)
            finally:
                pf._condition_on_obs = lib
            out[name] = (c, args, temp)
        return out
    for name, feats in (("features in blocks (library)", features.apply_features_blocked),
                        ("features all at once (peer)", features.apply_features)):
        refine_mod.apply_features_blocked = feats  # read at trace time
        try:
            c, temp = _compile(lambda *a: run(*a), *args)
        finally:
            refine_mod.apply_features_blocked = features.apply_features_blocked
        out[name] = (c, args, temp)
    return out


def run_rounds(variants: dict, rounds: int, check) -> list[dict]:
    times = {k: [] for k in variants}
    results = {}
    for _ in range(rounds):
        for name, (c, args, _) in variants.items():
            t0 = time.perf_counter()
            results[name] = jax.block_until_ready(c(*args))
            times[name].append(time.perf_counter() - t0)
    check(results)
    return [{"variant": k, "seconds": v, "temp_bytes": int(variants[k][2])} for k, v in times.items()]


def _same_bandwidth(res):
    vals = {k: float(v) for k, v in res.items()}
    if len(set(vals.values())) != 1:
        raise SystemExit(f"bandwidths differ: {vals}")


def _same_refinement(res):
    vals = {k: (float(h.val_init), float(h.best_val), int(h.num_epochs)) for k, h in res.items()}
    first = next(iter(vals.values()))
    for k, v in vals.items():
        if v[2] != first[2] or not np.allclose(v[:2], first[:2], rtol=1e-5):
            raise SystemExit(f"refinements differ: {vals}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--parts", default="bandwidth,refine,obsproj")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--epochs", type=int, default=5, help="refinement epochs a call")
    ap.add_argument("--rows", type=int, default=10000, help="bandwidth subsample (max_bandwidth_rows)")
    ap.add_argument("--out", default="benchmarks/results/prepare_parts_cpu.json")
    ap.add_argument("--record", action="store_true", help="also write the RESULTS.md section")
    args = ap.parse_args(argv)
    parts = args.parts.split(",")
    if any(p not in ("bandwidth", "refine", "obsproj") for p in parts) or args.rounds < 1 or args.epochs < 1:
        ap.error("--parts from bandwidth,refine,obsproj; --rounds and --epochs >= 1")
    jax.config.update("jax_enable_compilation_cache", False)
    rows = []
    if "bandwidth" in parts:
        for r in run_rounds(bandwidth_variants(args.rows), args.rounds, _same_bandwidth):
            rows.append({"part": f"bandwidth, {args.rows} rows", **r})
    if "refine" in parts:
        for r in run_rounds(refine_variants(args.epochs), args.rounds, _same_refinement):
            rows.append({"part": f"refine, CartPole, 1 seed, {args.epochs} epochs", **r})
    if "obsproj" in parts:
        for r in run_rounds(refine_variants(args.epochs, "obsproj"), args.rounds, _same_refinement):
            rows.append({"part": f"refine's observation step, CartPole, 1 seed, {args.epochs} epochs", **r})
    meta = {"command": "python -m benchmarks.prepare_parts " + " ".join(argv if argv is not None else sys.argv[1:]),
            "date": datetime.datetime.now().isoformat(timespec="seconds"), "devices": [str(d) for d in jax.devices()],
            "cpu_count": os.cpu_count(), "jax": jax.__version__}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=2)
    table = ["| part | variant | seconds per call, each round | best | best / library's best | compiled temporaries MiB |",
             "|---|---|---|---|---|---|"]
    best_lib = {}
    for r in rows:
        best_lib.setdefault(r["part"], min(r["seconds"]))  # the library's variant comes first
        table.append(f"| {r['part']} | {r['variant']} | {', '.join(f'{s:.2f}' for s in r['seconds'])} | "
                     f"{min(r['seconds']):.2f} | {min(r['seconds']) / best_lib[r['part']]:.2f} | "
                     f"{r['temp_bytes'] / 2**20:.0f} |")
    print("\n" + "\n".join(table))
    if args.record:
        write_section(SECTION, [
            f"Command: `{meta['command']}`; devices {meta['devices']}, {meta['cpu_count']} CPU cores, jax {meta['jax']}; "
            f"date {meta['date']}. Generated from `{args.out}`. Each part's variants compiled first, then run in "
            "interleaved rounds in one process (compile cache off); the peers are the library's code before "
            "2026-12-18 11:00 UTC (bandwidth, refine's features) and before 15:00 UTC (refine's observation "
            "step: `filter._condition_on_obs`); each part checks that its variants give the same result first "
            "(refinement: validation losses within rtol 1e-5, the same epochs).", "", *table])


if __name__ == "__main__":
    main()
