"""The batched filter update's variants, side by side in one process (CPU).

    python -m benchmarks.filter_variants [--batches 1024,4096] [--p 20] [--steps 200] [--reps 2] [--record]

Each variant is SPEC sec. 4's update for a batch of streams, scanned over
`--steps` steps; all are checked against `rpsr_jax.psr.filter_update` (vmapped)
on one step before timing. Rates are filter updates per second and, with the
flop count of `filter_throughput.flops_core`, fractions of the float32 matmul
rate measured in the same run.

* v0-columns: the first batched update: contractions over a middle axis
  (C_oo^T C_oo as "bki,bkj->bij") and a Cholesky kept as column slices
  [n - j, B] joined by concatenates.
* v1-minor: every batched product contracts the minor axis of both operands
  (C_efo,fa and C_oo formed transposed); v0's Cholesky.
* v2-planes: v1 with the Cholesky on scalar planes (every L[i, j] a [B]
  vector), each entry scaled by a multiply with 1 / L[j, j] - the library's
  `psr.filter_update_batched` from 2026-12-16 morning to afternoon.
* v5-divide: v2 with each entry divided by L[j, j] instead (XLA:CPU then
  computes every entry once instead of recomputing the substitution chains in
  each consumer's fusion: `psr.batched_cholesky_solve`'s docstring) - the
  library's since.
* v3-kron: v2 with C_oo's input c formed as kron(q, phi_a) @ W (one K = p K_a
  product instead of a product and a batched matrix-vector product).
* v4-batch-minor: the streams on the minor axis of every intermediate, the
  per-stream contractions as broadcast multiply-and-reduce over that layout.
* v2-blocked-<n>: v2 with the streams split into blocks of n, each block's
  whole scan run in turn (`lax.map`), so that a block's intermediates stay in
  cache.

Writes benchmarks/results/filter_variants_cpu.json; `--record` also writes the
"## Filter variants" section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._results import write_section
from benchmarks.filter_throughput import MATMUL_REPS, flops_core, params, state_norm, timeit
from rpsr_jax import psr
from rpsr_jax.psr import filter as filter_mod
from rpsr_jax.psr.filter import _sizes

SECTION = "## Filter variants"


def chol_columns(g, rhs):
    """v0's solve: Cholesky with L's columns as [n - j, B] slices."""
    n = g.shape[-1]
    gt, r = jnp.moveaxis(g, 0, -1), jnp.moveaxis(rhs, 0, -1)
    cols, diag = [], []
    for j in range(n):
        s = gt[j:, j]
        for k in range(j):
            s = s - cols[k][j - k:] * cols[k][j - k]
        d = jnp.sqrt(s[0])
        cols.append(jnp.concatenate([d[None], s[1:] / d], axis=0))
        diag.append(d)
    y = []
    for i in range(n):
        acc = r[i]
        for k in range(i):
            acc = acc - cols[k][i - k] * y[k]
        y.append(acc / diag[i])
    x = [None] * n
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - cols[i][k - i] * x[k]
        x[i] = acc / diag[i]
    return jnp.stack(x, axis=-1)


def chol_planes_mul(g, rhs):
    """v2's solve: scalar planes, scaled by multiplies with 1 / L[j, j]."""
    return filter_mod._planes_solve(g, rhs, divide=False)


def _first_products(P, q, o, a):
    """Sizes and the two products every variant starts with: q W_s2ex and phi_a U_efa."""
    bsz, p = q.shape
    k_o, k_a = o.shape[1], a.shape[1]
    k_efo, k_efa, k_fo, k_fa, k_oo = _sizes(P, k_o, k_a)
    c_ex = (q @ P.W_s2ex).reshape(bsz, k_efo, k_efa)
    bm = (a @ P.U_efa.reshape(k_a, k_fa * k_efa)).reshape(bsz, k_fa, k_efa)
    return (bsz, p, k_o, k_a, k_efo, k_efa, k_fo, k_fa, k_oo), c_ex, bm


def update_v0(P, q, o, a):
    (bsz, p, k_o, k_a, k_efo, k_efa, k_fo, k_fa, k_oo), c_ex, bm = _first_products(P, q, o, a)
    c_efo_fa = jnp.einsum("brs,bjs->brj", c_ex, bm)
    c = jnp.einsum("bri,bi->br", (q @ P.W_s2oo).reshape(bsz, k_oo, k_a), a)
    c_oo = (c @ P.U_oo.T).reshape(bsz, k_o, k_o)
    g = jnp.einsum("bki,bkj->bij", c_oo, c_oo) + P.reg * jnp.eye(k_o, dtype=q.dtype)
    v = chol_columns(g, jnp.einsum("bi,bij->bj", o, c_oo))
    u_efo = P.U_efo.reshape(k_fo, k_o, k_efo).transpose(1, 0, 2).reshape(k_o, k_fo * k_efo)
    m = jnp.einsum("bjr,brl->bjl", (v @ u_efo).reshape(bsz, k_fo, k_efo), c_efo_fa)
    return m.reshape(bsz, k_fo * k_fa) @ P.U_st


def update_minor(P, q, o, a, solve, kron=False):
    (bsz, p, k_o, k_a, k_efo, k_efa, k_fo, k_fa, k_oo), c_ex, bm = _first_products(P, q, o, a)
    c_t = jnp.einsum("bjs,brs->bjr", bm, c_ex)
    if kron:
        w2 = P.W_s2oo.reshape(p, k_oo, k_a).transpose(0, 2, 1).reshape(p * k_a, k_oo)
        c = (q[:, :, None] * a[:, None, :]).reshape(bsz, p * k_a) @ w2
    else:
        c = jnp.einsum("bri,bi->br", (q @ P.W_s2oo).reshape(bsz, k_oo, k_a), a)
    u_t = P.U_oo.reshape(k_o, k_o, k_oo).transpose(1, 0, 2).reshape(k_o * k_o, k_oo)
    coo_t = (c @ u_t.T).reshape(bsz, k_o, k_o)
    g = jnp.einsum("bik,bjk->bij", coo_t, coo_t) + P.reg * jnp.eye(k_o, dtype=q.dtype)
    v = solve(g, jnp.einsum("bjk,bk->bj", coo_t, o))
    u_efo = P.U_efo.reshape(k_fo, k_o, k_efo).transpose(1, 0, 2).reshape(k_o, k_fo * k_efo)
    m = jnp.einsum("bjr,blr->bjl", (v @ u_efo).reshape(bsz, k_fo, k_efo), c_t)
    return m.reshape(bsz, k_fo * k_fa) @ P.U_st


def update_batch_minor(P, q, o, a):
    """v4: the streams on the minor axis of every intermediate ([., B]); the per-stream
    contractions as broadcast multiply-and-reduce (vectorised over B), the weight products
    as W^T @ [., B]."""
    bsz, p = q.shape
    k_o, k_a = o.shape[1], a.shape[1]
    k_efo, k_efa, k_fo, k_fa, k_oo = _sizes(P, k_o, k_a)
    qt, ot, at = q.T, o.T, a.T
    c_ex = (P.W_s2ex.T @ qt).reshape(k_efo, k_efa, bsz)
    bm = (P.U_efa.reshape(k_a, k_fa * k_efa).T @ at).reshape(k_fa, k_efa, bsz)
    cfe = jnp.sum(bm[:, None] * c_ex[None], axis=2)  # [K_fa, K_efo, B] = C_efo,fa^T
    c = jnp.sum((P.W_s2oo.T @ qt).reshape(k_oo, k_a, bsz) * at[None], axis=1)
    c_oo = (P.U_oo @ c).reshape(k_o, k_o, bsz)
    g = jnp.sum(c_oo[:, :, None] * c_oo[:, None, :], axis=0) + P.reg * jnp.eye(k_o, dtype=q.dtype)[:, :, None]
    rhs = jnp.sum(c_oo * ot[:, None], axis=0)
    v = psr.batched_cholesky_solve(jnp.moveaxis(g, -1, 0), rhs.T).T
    u_efo = P.U_efo.reshape(k_fo, k_o, k_efo).transpose(0, 2, 1).reshape(k_fo * k_efo, k_o)
    am = (u_efo @ v).reshape(k_fo, k_efo, bsz)
    m = jnp.sum(am[:, None] * cfe[None], axis=2)
    return (P.U_st.T @ m.reshape(k_fo * k_fa, bsz)).T


VARIANTS = {
    "v0-columns": update_v0,
    "v1-minor": lambda P, q, o, a: update_minor(P, q, o, a, chol_columns),
    "v2-planes": lambda P, q, o, a: update_minor(P, q, o, a, chol_planes_mul),
    "v3-kron": lambda P, q, o, a: update_minor(P, q, o, a, chol_planes_mul, kron=True),
    "v4-batch-minor": update_batch_minor,
    "v5-divide": lambda P, q, o, a: update_minor(P, q, o, a, psr.batched_cholesky_solve),
    "library": psr.filter_update_batched,
}


def scan_of(update, P):
    def run(q0, o, a):
        return jax.lax.scan(lambda q, x: (update(P, q, x[0], x[1]), None), q0, (o, a))[0]
    return run


def blocked(run, block):
    def f(q0, o, a):
        b = q0.shape[0]
        nb = b // block
        split = lambda x: x.reshape(x.shape[0], nb, block, -1).swapaxes(0, 1)
        out = jax.lax.map(lambda xs: run(*xs), (q0.reshape(nb, block, -1), split(o), split(a)))
        return out.reshape(b, -1)
    return f


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", default="1024,4096")
    ap.add_argument("--p", type=int, default=20)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--blocks", default="512,1024", help="block sizes for v2-blocked")
    ap.add_argument("--out", default="benchmarks/results/filter_variants_cpu.json")
    ap.add_argument("--record", action="store_true", help="also write the RESULTS.md section")
    args = ap.parse_args(argv)
    p, T = args.p, args.steps
    P = params(p)
    fl = flops_core(p, *([p] * 7))
    n = 2048
    rate = 2 * n ** 3 / timeit(jax.jit(lambda x: x @ x), jnp.ones((n, n), jnp.float32), reps=MATMUL_REPS)
    print(f"float32 matmul {n}^2: {rate / 1e9:.1f} GFLOP/s", flush=True)
    rng = np.random.default_rng(1)
    mk = lambda *s: jnp.asarray(rng.normal(size=s) / np.sqrt(p), jnp.float32)
    q, o, a = mk(64, p), mk(64, p), mk(64, p)
    P1 = params(p, w_scale=1.0)  # well-conditioned, for the check (see params)
    want = jax.vmap(psr.filter_update, in_axes=(None, 0, 0, 0))(P1, q, o, a)
    for name, upd in VARIANTS.items():  # every variant is the same maths
        err = float(jnp.max(jnp.abs(jax.jit(upd)(P1, q, o, a) - want)) / jnp.max(jnp.abs(want)))
        if not err < 1e-4:
            raise AssertionError(f"{name} differs from filter_update: relative error {err:.2e}")
    rows = []
    for B in [int(x) for x in args.batches.split(",")]:
        q0, po, pa = mk(B, p), mk(T, B, p), mk(T, B, p)
        runs = {name: scan_of(upd, P) for name, upd in VARIANTS.items()}
        for blk in [int(x) for x in args.blocks.split(",") if x]:
            if blk < B and B % blk == 0:
                runs[f"v2-blocked-{blk}"] = blocked(scan_of(VARIANTS["v2-planes"], P), blk)
        for name, run in runs.items():
            f = jax.jit(run)
            t = timeit(f, q0, po, pa, reps=args.reps)
            r = dict(p=p, batch=B, steps=T, variant=name, updates_per_s=B * T / t,
                     state_norm=state_norm(f(q0, po, pa), f"B={B} {name}"))
            r["frac_matmul"] = r["updates_per_s"] * fl / rate
            rows.append(r)
            print(f"p={p} B={B:5d} {name:18s} {r['updates_per_s']:.3g} updates/s ({r['frac_matmul']:.1%})", flush=True)
    meta = dict(command="python -m benchmarks.filter_variants " + " ".join(argv if argv is not None else sys.argv[1:]),
                date=datetime.datetime.now().isoformat(timespec="seconds"), cpus=os.cpu_count(), jax=jax.__version__,
                devices=[str(d) for d in jax.devices()], matmul_gflops=rate / 1e9, flops_per_update=fl)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=1)
    print("\n" + "\n".join(_table(rows)))
    if args.record:
        record(meta, rows, args.out)


def _table(rows):
    table = ["| p | B | variant | updates/s | fraction of matmul |", "|---|---|---|---|---|"]
    return table + [f"| {r['p']} | {r['batch']} | {r['variant']} | {r['updates_per_s']:.3g} | {r['frac_matmul']:.1%} |"
                    for r in rows]


def record(meta, rows, path):
    """Writes RESULTS.md's "## Filter variants" section (also: python -c 'from benchmarks.filter_variants
    import record_json; record_json()' from the saved JSON)."""
    write_section(SECTION, [
        f"Command: `{meta['command']}`; devices {meta['devices']}, {meta['cpus']} CPU cores, jax {meta['jax']}; "
        f"date {meta['date']}. Generated from `{path}`. Measured float32 2048^2 matmul in the same run: "
        f"{meta['matmul_gflops']:.1f} GFLOP/s; {meta['flops_per_update']:.0f} flops per update (every feature "
        "size p). Variants (benchmarks/filter_variants.py's docstring): v0-columns is the first batched update, "
        "v1-minor contracts minor axes only, v2-planes adds the scalar-plane Cholesky, "
        "v3-kron forms C_oo's input as one kron product, v4-batch-minor keeps the streams on the minor axis of "
        "every intermediate, v5-divide is v2 with divides instead of multiplies by reciprocals (the library's "
        "filter_update_batched, `library`, is the same code: the two rows differ by this machine's noise), "
        "v2-blocked-n runs v2's streams in blocks of n. Every "
        "variant is checked against filter_update before timing (at the well-conditioned parameter scale; "
        "filter_throughput.params). The timed parameters keep the states non-trivial: the median final state "
        "norm of every timed run lies in "
        + ("[{:.2f}, {:.2f}]".format(min(r["state_norm"] for r in rows), max(r["state_norm"] for r in rows))
           if all("state_norm" in r for r in rows) else "(not recorded: a run before 2026-12-16 evening, "
           "whose states had collapsed to 0)") + ". Compare rows of this table with each other: "
        "this shared machine's matmul rate varies markedly from run to run, so fractions from different runs "
        "do not compare.", "", *_table(rows)])


def record_json(path="benchmarks/results/filter_variants_cpu.json"):
    with open(path) as f:
        d = json.load(f)
    record(d["meta"], d["rows"], path)

if __name__ == "__main__":
    main()
