"""BPTT refinement (SPEC sec. 5) of a task's real model: the variants side by side.

    python -m benchmarks.refine_variants --task reacher --seeds 8 [--epochs 5] [--backend gpu]
        [--variants stepwise-u4,hoisted-u4,hoisted-ufull,hoisted-cusolver] [--record]

One process: the task's random-policy exploration data and its two-stage
regression fit (the experiment's defaults for the task, `budget=paper`), for
every seed, then `psr.refine` for all seeds at once (vmapped on an
accelerator, `lax.map` on the CPU, as `train.loop.over_seeds` does) with
`--epochs` epochs, once per variant: a first call (compile + run) and a warm
call, timed. Each variant is the same maths; the benchmark checks that every
variant's starting validation loss and best validation loss agree with the
first variant's before reporting it.

Variants, `<scan>-<solve>`:

* scan `stepwise`: `psr.filter_scan` (the per-step `filter_update`);
  `hoisted`: `psr.filter_scan_hoisted` (the products that do not depend on
  the state done for all steps before the scan).
* solve `lapack`: the library's (`filter.bptt_spd_solve`, `filter.BPTT_SOLVE_UNROLL`):
  `linalg.spd_solve_lapack`, the inverse from LAPACK's Cholesky, one matrix at
  a time (the sweep below under vmap and off the CPU); `sw1`:
  `linalg.spd_solve_sweep`, the inverse by the sweep operator, its loop not
  unrolled (the library's on 2026-12-18 before 08:00 UTC); `sw4` /
  `swfull`: unrolled by 4 / fully; `u4`: the Cholesky solve
  (`linalg.spd_solve`) with its column loops unrolled by 4 and its own VJP (two
  triangular solves with the saved factor), the library's before 2026-12-18;
  `u4ad`: the same forward, differentiated through every loop step (the
  library before 2026-12-16's custom VJP); `ufull`: fully unrolled; `cusolver`: `jax.scipy.linalg.cho_factor`/`cho_solve` (LAPACK on
  the CPU, where jaxlib 0.10.2's batched LAPACK solves deadlock on 2 cores:
  accelerators only); `planes`: `psr.batched_cholesky_solve` (every entry of
  the factor a scalar: elementwise operations only, which XLA can fuse).
* optional `-c<chunk>`: `RefineConfig.chunk` (the unroll in chunks of that many
  steps, chunks wholly past a trajectory's end skipped; 0 = one scan over all
  padded steps); without it, RefineConfig's default.
* optional `-prefix` or `-chunks` (after any `-c<chunk>`): `RefineConfig.skip`,
  how those chunks are skipped; without it, RefineConfig's default.
* optional `-g<growth>` (last): `RefineConfig.growth`, how the prefix lengths
  grow (`psr.refine.prefix_steps`); `-g2`: chunk, 2 chunk, 4 chunk, ... (the
  library's before 08:00 UTC on 2026-12-18).

Writes JSON (`--out`); `--record` also writes the "## Refinement variants"
section of benchmarks/RESULTS.md from it.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks._results import write_section
from rpsr_jax import psr
from rpsr_jax.agents import rpsr_dqn
from rpsr_jax.envs.rollout import random_episodes
from rpsr_jax.psr import filter as filter_mod
from rpsr_jax.psr import linalg
from rpsr_jax.train import loop
from rpsr_jax.train.config import from_dict, resolve

SECTION = "## Refinement variants"
DEFAULT_VARIANTS = "stepwise-u4,hoisted-u4,hoisted-ufull,hoisted-cusolver"


def _cusolver_solve(g, rhs, unroll=None):
    del unroll
    return jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(g, lower=True), rhs)


def _planes_solve(g, rhs, unroll=None):
    del unroll
    return filter_mod.batched_cholesky_solve(g[None], rhs[None])[0]


SOLVES = {"u4": (linalg.spd_solve, 4), "u4ad": (linalg.spd_solve_autodiff, 4), "ufull": (linalg.spd_solve, True),
          "sw1": (linalg.spd_solve_sweep, 1), "sw4": (linalg.spd_solve_sweep, 4), "swfull": (linalg.spd_solve_sweep, True),
          "lapack": (linalg.spd_solve_lapack, 1), "cusolver": (_cusolver_solve, 4),
          "planes": (_planes_solve, 4)}


def _set_solve(name: str):
    """Patch the filter module's solve (read at trace time) for variant `name`."""
    filter_mod.bptt_spd_solve, filter_mod.BPTT_SOLVE_UNROLL = SOLVES[name]


def prepare_data(task: str, seeds: int, backend: str):
    cfg = resolve(from_dict({"env": {"name": task}, "algo": {"name": "rpsr_dqn"}, "seeds": seeds,
                             "budget": "paper"}))
    setup = loop.build(cfg)
    fit_cfg = rpsr_dqn.psr_config(cfg)
    n, t = int(cfg.algo.psr.explore_episodes), int(cfg.algo.psr.explore_max_len)
    keys, _ = loop.seed_keys(cfg.seed, seeds)

    env = setup.env.without_time_limit()  # as rpsr_dqn.make explores

    def one(key):
        k_explore, _, k_fit = jax.random.split(key, 3)
        data = random_episodes(env, k_explore, n, t)
        return psr.fit(k_fit, data.obs, data.act, data.lengths, fit_cfg), data

    t0 = time.perf_counter()
    model, data = jax.jit(loop.over_seeds(one, backend))(keys)
    jax.block_until_ready(model)
    return cfg, model, data, time.perf_counter() - t0


def _growth(part: str) -> float | None:
    try:
        return float(part[1:]) if part[:1] == "g" and float(part[1:]) > 1 else None
    except ValueError:
        return None


def parse_variant(name: str) -> tuple[str, str, int | None, str | None, float | None]:
    """``<scan>-<solve>[-c<chunk>][-<skip>][-g<growth>]`` -> (scan, solve, chunk, skip, growth);
    None: RefineConfig's default."""
    parts = name.split("-")
    scan, solve = (parts + [""])[:2]
    chunk = skip = growth = None
    rest = parts[2:]
    if rest and rest[0][:1] == "c" and rest[0][1:].isdigit():
        chunk = int(rest.pop(0)[1:])
    if rest and rest[0] in psr.refine_skips():
        skip = rest.pop(0)
    if rest and _growth(rest[0]) is not None:
        growth = _growth(rest.pop(0))
    if rest or scan not in ("stepwise", "hoisted") or solve not in SOLVES:
        raise ValueError(f"unknown variant {name!r}: <stepwise|hoisted>-<{'|'.join(SOLVES)}>[-c<chunk>]"
                         f"[-<{'|'.join(psr.refine_skips())}>][-g<growth above 1>]")
    return scan, solve, chunk, skip, growth


def time_variant(model, data, name: str, epochs: int, backend: str) -> dict:
    scan, solve, chunk, skip, growth = parse_variant(name)
    _set_solve(solve)
    rcfg = psr.RefineConfig(max_epochs=epochs, scan=scan)
    if chunk is not None:
        rcfg = dataclasses.replace(rcfg, chunk=chunk)
    if skip is not None:
        rcfg = dataclasses.replace(rcfg, skip=skip)
    if growth is not None:
        rcfg = dataclasses.replace(rcfg, growth=growth)
    fn = jax.jit(loop.over_seeds(lambda m, o, a, ln: psr.refine(m, o, a, ln, rcfg)[1], backend))
    t0 = time.perf_counter()
    hist = jax.block_until_ready(fn(model, data.obs, data.act, data.lengths))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    hist = jax.block_until_ready(fn(model, data.obs, data.act, data.lengths))
    warm = time.perf_counter() - t0
    ran = np.asarray(hist.num_epochs)
    return {"variant": name, "first_call_s": first, "warm_s": warm,
            "epochs_run": ran.tolist(), "s_per_epoch": warm / float(np.max(ran)),
            "val_init": np.asarray(hist.val_init).tolist(),
            "best_val": np.asarray(hist.best_val).tolist()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", default="reacher", choices=("cartpole", "swimmer", "reacher"))
    ap.add_argument("--seeds", type=int, default=8)
    ap.add_argument("--epochs", type=int, default=5, help="refinement epochs per timed call")
    ap.add_argument("--backend", default=None, help="cpu or gpu (default: JAX's default)")
    ap.add_argument("--variants", default=None,
                    help=f"comma list (default {DEFAULT_VARIANTS}; no cusolver on the CPU)")
    ap.add_argument("--rtol", type=float, default=1e-3,
                    help="allowed relative difference of validation losses between variants")
    ap.add_argument("--out", default=None)
    ap.add_argument("--record", action="store_true", help="also write the RESULTS.md section")
    args = ap.parse_args(argv)
    if args.seeds < 1 or args.epochs < 1:
        ap.error("--seeds and --epochs must be at least 1")
    backend = args.backend or jax.default_backend()
    names = (args.variants or DEFAULT_VARIANTS).split(",")
    if backend == "cpu" and args.variants is None:
        names = [v for v in names if not v.endswith("cusolver")]
    for v in names:
        try:
            parse_variant(v)
        except ValueError as e:
            ap.error(str(e))
    out = args.out or f"benchmarks/results/refine_variants_{args.task}_{backend}.json"
    with jax.default_device(jax.devices(backend)[0]):
        cfg, model, data, prep_s = prepare_data(args.task, args.seeds, backend)
        lengths = np.asarray(data.lengths)
        print(f"{args.task}: {args.seeds} seed(s), {lengths.shape[1]} trajectories of at most "
              f"{data.obs.shape[2]} steps (mean length {lengths.mean():.1f}), p={cfg.algo.psr.p}; "
              f"exploration + fit {prep_s:.1f} s", flush=True)
        rows = []
        meta = _meta(argv, args, backend, cfg, data, lengths, prep_s)
        for v in names:
            r = time_variant(model, data, v, args.epochs, backend)
            ref = rows[0] if rows else r
            for key in ("val_init", "best_val"):
                a, b = np.asarray(r[key]), np.asarray(ref[key])
                if not np.allclose(a, b, rtol=args.rtol, atol=0):
                    sys.exit(f"{v}: {key} {a} differs from {ref['variant']}'s {b}")
            rows.append(r)
            _write(out, meta, rows)  # after every variant: a time limit keeps what ran
            print(f"  {v:18s} first call {r['first_call_s']:7.1f} s  warm {r['warm_s']:7.2f} s  "
                  f"{r['s_per_epoch']:.3f} s/epoch", flush=True)
    print(f"wrote {out}")
    if args.record:
        record_files([out])


def _meta(argv, args, backend, cfg, data, lengths, prep_s) -> dict:
    return {"command": "python -m benchmarks.refine_variants " + " ".join(argv or sys.argv[1:]),
            "date": datetime.datetime.now().isoformat(timespec="seconds"),
            "devices": [str(d) for d in jax.devices(backend)], "jax": jax.__version__,
            "cpu_count": os.cpu_count(), "machine": platform.machine(), "task": args.task,
            "seeds": args.seeds, "epochs": args.epochs, "backend": backend,
            "trajectories": int(lengths.shape[1]), "t_max": int(data.obs.shape[2]),
            "mean_length": float(lengths.mean()), "p": int(cfg.algo.psr.p),
            "explore_fit_s": prep_s, "variants_requested": args.variants or DEFAULT_VARIANTS}


def _write(out: str, meta: dict, rows: list) -> None:
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
    with open(out + ".tmp", "w") as f:
        json.dump({"meta": meta, "rows": rows}, f, indent=1)
    os.replace(out + ".tmp", out)


def record_files(paths: list[str], notes: list[str] = ()) -> None:
    """Writes the RESULTS.md section from saved JSON files (one table per file) and `notes` lines."""
    lines = ["Generated by `benchmarks/refine_variants.py` (`record_files`) from "
             + ", ".join(f"`{p}`" for p in paths) + ". Each table is one process: the "
             "variants (the script's docstring) refine the same fitted models; their "
             "validation losses agree (checked by the script). Compare rows within a table.", ""]
    for p in paths:
        with open(p) as f:
            d = json.load(f)
        m = d["meta"]
        lines += [f"Command: `{m['command']}`; devices {m['devices']}, {m['cpu_count']} CPU cores, "
                  f"jax {m['jax']}; date {m['date']}. {m['task']}: {m['seeds']} seed(s), "
                  f"{m['trajectories']} trajectories (mean length {m['mean_length']:.1f} of "
                  f"{m['t_max']}), p = {m['p']}, {m['epochs']} epochs a call.", "",
                  "| variant | first call (compile + run) s | warm call s | s per epoch | "
                  "vs first row |", "|---|---|---|---|---|"]
        base = d["rows"][0]["s_per_epoch"]
        for r in d["rows"]:
            lines.append(f"| {r['variant']} | {r['first_call_s']:.1f} | {r['warm_s']:.2f} | "
                         f"{r['s_per_epoch']:.3f} | {base / r['s_per_epoch']:.2f}x |")
        lines.append("")
    lines += [*notes] + ([""] if notes else [])
    write_section(SECTION, lines)


if __name__ == "__main__":
    main()
