"""Filter throughput (SPEC sec. 4) on CPU: JAX scan vs the float64-style NumPy peer.

Run from the repo root: python -m benchmarks.filter_throughput [--quick]
Writes benchmarks/results/filter_throughput_cpu.json. Figures printed by this run only.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import resource
import time

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_compilation_cache_dir",
                  os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                               ".jax_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)

from rpsr_jax import psr  # noqa: E402
from rpsr_jax.psr import reference as ref  # noqa: E402
from rpsr_jax.psr.features import lowertri_index  # noqa: E402


def flops_core(p, k_o, k_a, k_fo, k_fa, k_efo, k_efa, k_oo):
    """2 * multiply-adds of SPEC sec. 4, counted from shapes (+ n^3/3 Cholesky, 2 n^2 solves)."""
    mac = (p * k_efo * k_efa + k_a * k_fa * k_efa + k_efo * k_efa * k_fa + p * k_oo * k_a
           + k_oo * k_a + k_o * k_o * k_oo + k_o * k_o + k_o ** 3 + k_fo * k_o * k_efo
           + k_fo * k_efo * k_fa + k_fo * k_fa * p)
    return 2 * mac + k_o ** 3 / 3 + 2 * k_o ** 2


def flops_feats(d_o, d_a, D, k_o, k_a):
    return 2 * (d_o * D + 2 * D * k_o + d_a * D + 2 * D * k_a)


def params(p, seed=0):
    rng = np.random.default_rng(seed)
    orth = lambda m, n: np.linalg.qr(rng.normal(size=(m, n)))[0]
    _, _, ex = lowertri_index(p)
    P = psr.FilterParams(W_s2ex=rng.normal(size=(p, p * p)) / p, W_s2oo=rng.normal(size=(p, p * p)) / np.sqrt(p),
                         U_efa=orth(p * p, p), U_efo=orth(p * p, p), U_oo=orth(p * (p + 1) // 2, p)[ex],
                         U_st=orth(p * p, p), reg=0.01)
    return P._replace(**{f: jnp.asarray(getattr(P, f), jnp.float32) for f in P._fields[:6]})


def timeit(f, *a, reps=3):
    jax.block_until_ready(f(*a))
    best = np.inf
    for _ in range(reps):
        t0 = time.perf_counter(); jax.block_until_ready(f(*a)); best = min(best, time.perf_counter() - t0)
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--steps", type=int, default=200)
    args = ap.parse_args()
    T = args.steps
    n = 2048
    x = jnp.ones((n, n), jnp.float32)
    mm = jax.jit(lambda a: a @ a)
    rate = 2 * n ** 3 / timeit(mm, x)
    print(f"float32 matmul {n}^2: {rate / 1e9:.1f} GFLOP/s")
    rows = []
    batches = [1, 64, 1024, 4096, 8192] if not args.quick else [1, 64, 4096]
    for p in (10, 20):
        P = params(p)
        Pn = {f: np.asarray(getattr(P, f), np.float64) for f in P._fields[:6]}; Pn["reg"] = 0.01
        Pn32 = {f: v.astype(np.float32) if f != "reg" else v for f, v in Pn.items()}
        fl = flops_core(p, *([p] * 7))
        rng = np.random.default_rng(1)
        for B in batches:
            po = jnp.asarray(rng.normal(size=(T, B, p)) / np.sqrt(p), jnp.float32)
            pa = jnp.asarray(rng.normal(size=(T, B, p)) / np.sqrt(p), jnp.float32)
            q0 = jnp.asarray(rng.normal(size=(B, p)) / np.sqrt(p), jnp.float32)
            res = dict(p=p, batch=B, steps=T, flops_per_update=fl)
            vm = jax.jit(lambda q, o, a: jax.vmap(psr.filter_scan, in_axes=(None, 0, 1, 1))(P, q, o, a)[:, -1])
            res["jax_vmap_scan"] = B * T / timeit(vm, q0, po, pa)
            for solver in ("unrolled", "lapack"):
                fb = jax.jit(lambda q, o, a, s=solver: psr.filter_scan_batched(P, q, o, a, solver=s))
                res[f"jax_batched_{solver}"] = B * T / timeit(fb, q0, po, pa)
            # NumPy: one stream at a time (authors' way), few streams/steps, normalised per update
            ns, nt = min(B, 2), min(T, 20)
            t0 = time.perf_counter()
            for s in range(ns):
                q = np.asarray(q0[s], np.float64)
                for t in range(nt):
                    q = ref.filter_update_ref(Pn, q, np.asarray(po[t, s]), np.asarray(pa[t, s]))
            res["numpy_one_stream"] = ns * nt / (time.perf_counter() - t0)
            nt_b = min(T, 20)
            po_n, pa_n, q_n = np.asarray(po[:nt_b]), np.asarray(pa[:nt_b]), np.asarray(q0)
            t0 = time.perf_counter(); ref.filter_scan_ref_batched(Pn32, q_n, po_n, pa_n)
            res["numpy_batched_f32"] = B * nt_b / (time.perf_counter() - t0)
            # with feature maps (raw obs/act in): d_o = 2, d_a = 1, D = 1000
            if p == 20 and B in (64, 4096):
                D = 1000
                V_o = jnp.asarray(rng.normal(size=(2, D)), jnp.float32); U_o = jnp.asarray(np.linalg.qr(rng.normal(size=(2 * D, p)))[0], jnp.float32)
                V_a = jnp.asarray(rng.normal(size=(1, D)), jnp.float32); U_a = jnp.asarray(np.linalg.qr(rng.normal(size=(2 * D, p)))[0], jnp.float32)
                fo, fa = psr.FeatureMap(V_o, U_o, jnp.float32(1)), psr.FeatureMap(V_a, U_a, jnp.float32(1))
                ro = jnp.asarray(rng.normal(size=(T, B, 2)), jnp.float32); ra = jnp.asarray(rng.normal(size=(T, B, 1)), jnp.float32)

                def with_feats(q, o, a):
                    def step(q, xs):
                        return psr.filter_update_batched(P, q, psr.apply_features(fo, xs[0]), psr.apply_features(fa, xs[1])), None
                    return jax.lax.scan(step, q, (o, a))[0]
                res["jax_batched_with_features"] = B * T / timeit(jax.jit(with_feats), q0, ro, ra)
                res["flops_per_update_with_features"] = fl + flops_feats(2, 1, D, p, p)
            for k, v in list(res.items()):
                if k.startswith(("jax_", "numpy_")):
                    f = res["flops_per_update_with_features"] if k.endswith("features") else fl
                    res[k + "_frac_matmul"] = v * f / rate
            rows.append(res)
            print(f"p={p:2d} B={B:5d} vmap {res['jax_vmap_scan']:.3g}/s ({res['jax_vmap_scan_frac_matmul']:.1%})  "
                  f"batched-unrolled {res['jax_batched_unrolled']:.3g}/s ({res['jax_batched_unrolled_frac_matmul']:.1%})  "
                  f"batched-lapack {res['jax_batched_lapack']:.3g}/s  np-1 {res['numpy_one_stream']:.3g}/s  "
                  f"np-batched {res['numpy_batched_f32']:.3g}/s", flush=True)
    out = dict(date=datetime.datetime.now().isoformat(timespec="seconds"), machine=platform.processor() or platform.machine(),
               cpus=os.cpu_count(), jax=jax.__version__, matmul_gflops=rate / 1e9, rows=rows,
               peak_rss_mib=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
               notes="numpy_one_stream: 2 streams x 20 steps float64 (reference); numpy_batched: 20 steps float32; "
                     "JAX: full scan of `steps`. Rates are filter updates per second.")
    os.makedirs("benchmarks/results", exist_ok=True)
    with open("benchmarks/results/filter_throughput_cpu.json", "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps({k: v for k, v in out.items() if k != "rows"}))


if __name__ == "__main__":
    main()
