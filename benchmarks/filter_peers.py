"""Batched forms of the filter update, the peers `filter_throughput` measures.

The same maths as `rpsr_jax.psr.filter.filter_update` (docs/method.md#filter),
restructured for throughput: large matrix products over a batch of streams and a
batched Cholesky solve written on scalar planes, optionally in blocks of streams
and sharded over devices. No training or evaluation path uses them; tests check
them against ``vmap(filter_update)`` (tests/benchmarks/test_filter_peers.py).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np

from rpsr_jax.psr.filter import FilterParams, _check_params, _sizes


def batched_cholesky_solve(g: jax.Array, rhs: jax.Array) -> jax.Array:
    """Solve g x = rhs for a batch of small SPD matrices, batch on the minor axis.

    An unrolled Cholesky-Banachiewicz factorisation and two triangular solves
    written on scalar planes: every entry of L is a [B] vector and every
    operation is elementwise over the batch, which XLA:CPU fuses and
    vectorises (LAPACK's per-matrix calls cost microseconds each at n = 20).

    Every L[i, j], y[i] and x[i] ends in a divide by L[j, j], not a multiply
    by its reciprocal: XLA:CPU's fusion duplicates cheap elementwise
    producers into each of their consumers, so with multiplies every x[i]'s
    fusion would recompute the whole substitution chain below it; a divide
    counts as expensive and is not duplicated, so each entry is computed once.

    Args:
      g: [B, n, n] SPD.
      rhs: [B, n].
    Returns:
      [B, n].
    """
    return _planes_solve(g, rhs)


def _planes_solve(g: jax.Array, rhs: jax.Array) -> jax.Array:
    """`batched_cholesky_solve`'s factorisation and substitutions, entry by entry."""
    n = g.shape[-1]
    gt = jnp.moveaxis(g, 0, -1)  # [n, n, B]
    r = jnp.moveaxis(rhs, 0, -1)  # [n, B]
    low = [[None] * n for _ in range(n)]  # low[i][j]: L[i, j], i >= j, each [B]
    scale = lambda v, j: v / low[j][j]
    for j in range(n):
        s = gt[j, j]
        for k in range(j):
            s = s - low[j][k] * low[j][k]
        low[j][j] = jnp.sqrt(s)
        for i in range(j + 1, n):
            s = gt[i, j]
            for k in range(j):
                s = s - low[i][k] * low[j][k]
            low[i][j] = scale(s, j)
    y = [None] * n  # forward: L y = r
    for i in range(n):
        acc = r[i]
        for k in range(i):
            acc = acc - low[i][k] * y[k]
        y[i] = scale(acc, i)
    x = [None] * n  # backward: L^T x = y
    for i in reversed(range(n)):
        acc = y[i]
        for k in range(i + 1, n):
            acc = acc - low[k][i] * x[k]
        x[i] = scale(acc, i)
    return jnp.stack(x, axis=-1)  # [B, n]


def filter_update_batched(
    params: FilterParams, q: jax.Array, obs_feat: jax.Array, act_feat: jax.Array, *, solver: str = "unrolled"
) -> jax.Array:
    """filter_update for a batch of streams, as large matrix products.

    Same maths as `filter_update` (docs/method.md#filter); the shared weight products
    (q W_s2ex, phi_a U_efa, q W_s2oo, c U_oo^T, v U_efo, vec(.) U_st) become
    [B, .] @ [., .] matrix products.

    Args:
      q: [B, p]; obs_feat: [B, K_o]; act_feat: [B, K_a].
      solver: "unrolled" (batched_cholesky_solve) or "lapack" (jnp cho_solve).
        "lapack" run on several CPU devices at once (one's own shard_map or pmap)
        can deadlock with jaxlib 0.10.2 for 512+ streams a device: see
        `filter_scan_sharded`, which refuses that case.
    Returns:
      [B, p].
    """
    chex.assert_rank([q, obs_feat, act_feat], 2)
    bsz, p = q.shape
    k_o, k_a = obs_feat.shape[1], act_feat.shape[1]
    _check_params(params, p, k_o, k_a)
    k_efo, k_efa, k_fo, k_fa, k_oo = _sizes(params, k_o, k_a)
    # Every batched product contracts the minor axis of both operands (XLA:CPU's
    # fast form; a middle-axis contraction transposes first): hence C_efo,fa and
    # C_oo are formed transposed.
    c_ex = (q @ params.W_s2ex).reshape(bsz, k_efo, k_efa)
    bm = (act_feat @ params.U_efa.reshape(k_a, k_fa * k_efa)).reshape(bsz, k_fa, k_efa)
    c_fa_efo = jnp.einsum("bjs,brs->bjr", bm, c_ex)  # [B, K_fa, K_efo] = C_efo,fa^T
    wq = (q @ params.W_s2oo).reshape(bsz, k_oo, k_a)
    c = jnp.einsum("bri,bi->br", wq, act_feat)
    u_oo_t = params.U_oo.reshape(k_o, k_o, k_oo).transpose(1, 0, 2).reshape(k_o * k_o, k_oo)
    c_oo_t = (c @ u_oo_t.T).reshape(bsz, k_o, k_o)  # [B, i, k] = C_oo[k, i]
    g = jnp.einsum("bik,bjk->bij", c_oo_t, c_oo_t) + params.reg * jnp.eye(k_o, dtype=q.dtype)
    rhs = jnp.einsum("bjk,bk->bj", c_oo_t, obs_feat)
    if solver == "unrolled":
        v = batched_cholesky_solve(g, rhs)
    elif solver == "lapack":
        v = jax.vmap(lambda gg, rr: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(gg, lower=True), rr))(g, rhs)
    else:
        raise ValueError(f"solver must be 'unrolled' or 'lapack', got {solver!r}")
    u_efo = params.U_efo.reshape(k_fo, k_o, k_efo).transpose(1, 0, 2).reshape(k_o, k_fo * k_efo)
    a = (v @ u_efo).reshape(bsz, k_fo, k_efo)
    m = jnp.einsum("bjr,blr->bjl", a, c_fa_efo)
    return m.reshape(bsz, k_fo * k_fa) @ params.U_st


def filter_scan_batched(
    params: FilterParams,
    q0: jax.Array,
    obs_feats: jax.Array,
    act_feats: jax.Array,
    *,
    solver: str = "unrolled",
    block: int | None = None,
) -> jax.Array:
    """Batched scan. q0 [B, p]; obs_feats [T, B, K_o]; act_feats [T, B, K_a] -> final [B, p].

    solver: as in `filter_update_batched`.
    block: None scans all B streams at once. An int runs them in blocks of `block`
      streams, one block's whole scan after another (`lax.map`; the last block is
      padded with zero streams, whose results are dropped). Same maths, per stream;
      a small block keeps each step's intermediates in cache.
    """
    chex.assert_rank([q0, obs_feats, act_feats], [2, 3, 3])

    def scan(q, o, a):
        def step(q, x):
            return filter_update_batched(params, q, x[0], x[1], solver=solver), None

        return jax.lax.scan(step, q, (o, a))[0]

    if block is None:
        return scan(q0, obs_feats, act_feats)
    if isinstance(block, bool) or not isinstance(block, int) or block < 1:
        raise ValueError(f"block must be None or an int >= 1, got {block!r}")
    bsz = q0.shape[0]
    q0, obs_feats, act_feats = _pad_streams(q0, obs_feats, act_feats, block)
    nb = q0.shape[0] // block
    split = lambda x: x.reshape(x.shape[0], nb, block, x.shape[-1]).swapaxes(0, 1)
    out = jax.lax.map(lambda xs: scan(*xs), (q0.reshape(nb, block, -1), split(obs_feats), split(act_feats)))
    return out.reshape(nb * block, -1)[:bsz]


def _pad_streams(q0, obs_feats, act_feats, multiple: int):
    """Pads the stream axis (q0's 0, the features' 1) with zero streams to a multiple of `multiple`."""
    pad = (-q0.shape[0]) % multiple
    if not pad:
        return q0, obs_feats, act_feats
    return (
        jnp.pad(q0, ((0, pad), (0, 0))),
        jnp.pad(obs_feats, ((0, 0), (0, pad), (0, 0))),
        jnp.pad(act_feats, ((0, 0), (0, pad), (0, 0))),
    )


# Largest block of streams for solver="lapack" sharded over several CPU devices (see
# filter_scan_sharded); blocks of 4 and 16 ran in tests and benchmarks.
_LAPACK_SHARDED_MAX_BLOCK = 64


def filter_scan_sharded(
    params: FilterParams, q0: jax.Array, obs_feats: jax.Array, act_feats: jax.Array, *, devices=None, **kw
) -> jax.Array:
    """`filter_scan_batched` with the streams split evenly across devices.

    One `jax.shard_map` program over a 1-D mesh of `devices` (default: all of
    `jax.devices()`): each device scans its share of the streams with
    `filter_scan_batched(..., **kw)` (solver, block); the parameters are replicated.
    B is padded with zero streams to a multiple of the device count and the padding
    dropped. Per stream the result is `filter_scan_batched`'s.

    A CPU is one JAX device, and XLA:CPU runs most of this scan on one core;
    `XLA_FLAGS=--xla_force_host_platform_device_count=N`, set before JAX starts,
    makes N host devices, and with N = the cores each core scans a share.
    benchmarks/filter_throughput.py measures it in a child process so started
    (benchmarks/RESULTS.md, "Filter throughput").

    Several CPU devices and solver="lapack" need `block` <= 64: with jaxlib 0.10.2 the
    LAPACK Cholesky batched over 512 or more streams per device inside the scan
    deadlocked there (no CPU use, no end), so that case is refused.

    Args: as `filter_scan_batched`; devices: a sequence of devices, or None.
    Returns: [B, p].
    """
    from jax.sharding import Mesh
    from jax.sharding import PartitionSpec as P

    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("devices is empty")
    block = kw.get("block")
    if (
        kw.get("solver") == "lapack"
        and len(devs) > 1
        and any(d.platform == "cpu" for d in devs)
        and (block is None or block > _LAPACK_SHARDED_MAX_BLOCK)
    ):
        raise ValueError(
            f"filter_scan_sharded: solver='lapack' across {len(devs)} CPU devices needs block <= "
            f"{_LAPACK_SHARDED_MAX_BLOCK}, got block={block!r} (a batched LAPACK Cholesky of 512+ "
            "streams a device deadlocked under jaxlib 0.10.2); use the default solver='unrolled', "
            "the faster one sharded, or a small block"
        )
    bsz = q0.shape[0]
    q0, obs_feats, act_feats = _pad_streams(q0, obs_feats, act_feats, len(devs))
    mesh = Mesh(np.array(devs), ("stream",))
    run = jax.shard_map(
        lambda q, o, a: filter_scan_batched(params, q, o, a, **kw),
        mesh=mesh,
        in_specs=(P("stream"), P(None, "stream"), P(None, "stream")),
        out_specs=P("stream"),
        check_vma=False,
    )
    return run(q0, obs_feats, act_feats)[:bsz]
