"""The kernel-Bayes-rule filter update q' = f(q, o, a) (SPEC sec. 4).

`filter_update` is the one-stream maths; callers add batch/seed axes with
`jax.vmap`. `filter_update_batched` is the same maths restructured into
large matrix products plus a batched Cholesky solve, for throughput (tested
against `vmap(filter_update)`).

Non-finite states. Inside a jitted training loop, carry the cheap flag
returned by `model_update_checked` / `checked_filter_scan` (a bool or the
first bad step index, an int32 with -1 for "all finite") and inspect it
outside jit at chunk boundaries. For debugging or one-off evaluation use
`checkify_filter_scan`, which raises a `checkify` error naming the step.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify

from rpsr_jax.psr.features import apply_features, kron_rows
from rpsr_jax.psr import linalg


class FilterParams(NamedTuple):
    """Parameters of the filter (SPEC sec. 3-4). Sizes: K_efo = K_efa = K_oo = p by default."""

    W_s2ex: jax.Array  # [p, K_efo*K_efa]: state -> extended state
    W_s2oo: jax.Array  # [p, K_oo*K_a]: state -> obs second moment given action
    U_efa: jax.Array  # [K_a*K_fa, K_efa]: extended future action basis (phi_a major)
    U_efo: jax.Array  # [K_fo*K_o, K_efo]: extended future obs basis (shifted future major)
    U_oo: jax.Array  # [K_o*K_o, K_oo]: expanded (symmetric) obs second-moment basis
    U_st: jax.Array  # [K_fo*K_fa, p]: predictive state basis
    reg: float = 0.01  # lam of the regularised solve


def _sizes(params: FilterParams, k_o: int, k_a: int):
    k_efa = params.U_efa.shape[1]
    k_fa = params.U_efa.shape[0] // k_a
    k_efo = params.U_efo.shape[1]
    k_fo = params.U_efo.shape[0] // k_o
    k_oo = params.U_oo.shape[1]
    return k_efo, k_efa, k_fo, k_fa, k_oo


def _check_params(params: FilterParams, p: int, k_o: int, k_a: int) -> None:
    k_efo, k_efa, k_fo, k_fa, k_oo = _sizes(params, k_o, k_a)
    chex.assert_shape(params.W_s2ex, (p, k_efo * k_efa))
    chex.assert_shape(params.W_s2oo, (p, k_oo * k_a))
    chex.assert_shape(params.U_efa, (k_a * k_fa, k_efa))
    chex.assert_shape(params.U_efo, (k_fo * k_o, k_efo))
    chex.assert_shape(params.U_oo, (k_o * k_o, k_oo))
    chex.assert_shape(params.U_st, (k_fo * k_fa, p))


# The solves of step 4 (read at trace time; benchmarks and tests swap them).
# Forward filtering (training, evaluation): the Cholesky solve, `linalg.spd_solve`,
# its loops not unrolled; `python -m benchmarks.unroll_ab` measures the training
# step with it and with the sweep below (benchmarks/RESULTS.md, "Filter solve in
# the training step"): with 8 seeds the Cholesky solve was the faster, with 1
# seed the two were close.
spd_solve = linalg.spd_solve
SOLVE_UNROLL = 1
# Under reverse-mode differentiation (refinement's BPTT, ``bptt=True``):
# `linalg.spd_solve_lapack`, the inverse from LAPACK's Cholesky one matrix at a
# time on the CPU (the sweep operator's under vmap and on other platforms), whose
# VJP needs no loop; it refines faster than the sweep and the Cholesky loops
# (`python -m benchmarks.refine_variants`, benchmarks/RESULTS.md, "Refinement
# variants").
bptt_spd_solve = linalg.spd_solve_lapack
BPTT_SOLVE_UNROLL = 1


def filter_update(params: FilterParams, q: jax.Array, obs_feat: jax.Array,
                  act_feat: jax.Array, bptt: bool = False) -> jax.Array:
    """One filter step for ONE stream, exactly SPEC sec. 4.

    Conditions on the action a_t, then on the observation o_t it produced.

    Args:
      params: FilterParams.
      q: [p] state.
      obs_feat: [K_o] phi_o(o_t).
      act_feat: [K_a] phi_a(a_t).
      bptt: True where the update is differentiated in reverse mode (the
        solve of step 4: see ``bptt_spd_solve`` above); the same maths.
    Returns:
      [p] next state.
    """
    chex.assert_rank([q, obs_feat, act_feat], 1)
    p, k_o, k_a = q.shape[0], obs_feat.shape[0], act_feat.shape[0]
    _check_params(params, p, k_o, k_a)
    k_efo, k_efa, k_fo, k_fa, k_oo = _sizes(params, k_o, k_a)
    # 1. extended state, rows efo, columns efa.
    c_ex = (q @ params.W_s2ex).reshape(k_efo, k_efa)
    # 2. condition on the action.
    b = jnp.einsum("ijr,i->rj", params.U_efa.reshape(k_a, k_fa, k_efa), act_feat)
    c_efo_fa = c_ex @ b  # [K_efo, K_fa]
    # 3. observation covariance after the action (symmetric by construction).
    c = (q @ params.W_s2oo).reshape(k_oo, k_a) @ act_feat  # [K_oo]
    c_oo = (params.U_oo @ c).reshape(k_o, k_o)
    return _condition_on_obs(params, c_efo_fa, c_oo, obs_feat, bptt)


def _condition_on_obs(params: FilterParams, c_efo_fa: jax.Array, c_oo: jax.Array,
                      obs_feat: jax.Array, bptt: bool = False) -> jax.Array:
    """Steps 4-6 of SPEC sec. 4 for one stream: c_efo_fa [K_efo, K_fa], c_oo [K_o, K_o] -> [p]."""
    k_o = obs_feat.shape[0]
    k_efo = params.U_efo.shape[1]
    k_fo = params.U_efo.shape[0] // k_o
    # 4. condition on the observation: v = (phi_o C)(C^T C + lam I)^{-1}.
    g = c_oo.T @ c_oo + params.reg * jnp.eye(k_o, dtype=c_oo.dtype)
    rhs = obs_feat @ c_oo
    # G is SPD (lam > 0): the solves above.
    if bptt:
        v = bptt_spd_solve(g, rhs, unroll=BPTT_SOLVE_UNROLL)
    else:
        v = spd_solve(g, rhs, unroll=SOLVE_UNROLL)
    # 5.-6. project the shifted future and read the new state.
    # v contracted with U_efo's middle axis, as U_efo's axes transposed times v: XLA hoists
    # the transpose out of refinement's scans (U_efo is frozen there), where the einsum over
    # the middle axis it replaced made XLA copy the transposed basis at every step, forward
    # and backward (benchmarks/RESULTS.md, "Preparation parts", part obsproj). The training
    # step's scan (the agent's, vmapped over seeds) still copies it at every step.
    u_t = jnp.transpose(params.U_efo.reshape(k_fo, k_o, k_efo), (0, 2, 1))  # [K_fo, K_efo, K_o]
    a = u_t @ v  # [K_fo, K_efo]
    return (a @ c_efo_fa).reshape(-1) @ params.U_st


def filter_scan(params: FilterParams, q0: jax.Array, obs_feats: jax.Array,
                act_feats: jax.Array, bptt: bool = False) -> jax.Array:
    """Run the filter over one stream with lax.scan.

    Each step is `filter_update`'s maths, with two of its products arranged for
    a scan: phi_a(a_t) U_efa (no state in it) for all t before the scan, and
    q W_s2ex and q W_s2oo as one product with the two weights side by side
    (fewer operations a step: refinement's BPTT runs this scan; tested against
    the float64 reference).

    Args:
      q0: [p] initial state.
      obs_feats: [T, K_o]; act_feats: [T, K_a] (step t conditions on a_t then o_t).
      bptt: as `filter_update`'s.
    Returns:
      states [T+1, p]: states[0] = q0, states[t+1] = f(states[t], o_t, a_t).
    """
    chex.assert_rank([q0, obs_feats, act_feats], [1, 2, 2])
    k_o, k_a = obs_feats.shape[1], act_feats.shape[1]
    _check_params(params, q0.shape[0], k_o, k_a)
    k_efo, k_efa, k_fo, k_fa, k_oo = _sizes(params, k_o, k_a)
    bs = jnp.einsum("ijr,ti->trj", params.U_efa.reshape(k_a, k_fa, k_efa), act_feats)
    w = jnp.concatenate([params.W_s2ex, params.W_s2oo], axis=1)  # [p, K_efo*K_efa + K_oo*K_a]
    n_ex = k_efo * k_efa

    def step(q, x):
        obs_feat, act_feat, b = x
        y = q @ w
        c_efo_fa = y[:n_ex].reshape(k_efo, k_efa) @ b  # steps 1-2
        c_oo = (params.U_oo @ (y[n_ex:].reshape(k_oo, k_a) @ act_feat)).reshape(k_o, k_o)  # 3
        q1 = _condition_on_obs(params, c_efo_fa, c_oo, obs_feat, bptt)
        return q1, q1

    _, qs = jax.lax.scan(step, q0, (obs_feats, act_feats, bs))
    return jnp.concatenate([q0[None], qs], axis=0)


def hoisted_inputs(params: FilterParams, act_feats: jax.Array, k_o: int) -> tuple[jax.Array, jax.Array]:
    """The state-independent factors of every step of a known action sequence.

    SPEC sec. 4's C_efo,fa and C_oo are linear in q for a fixed action, so
    C_efo,fa(t) = q @ P_t and vec C_oo(t) = q @ N_t with

        P_t = W_s2ex (as [p, K_efo, K_efa]) contracted with phi_a(a_t) U_efa,
        N_t = W_s2oo (as [p, K_oo, K_a]) contracted with phi_a(a_t), then U_oo^T.

    Computed for all t at once (large products, outside any scan).

    Args:
      act_feats: [T, K_a].
      k_o: K_o, the observation feature size.
    Returns:
      (P [T, p, K_efo*K_fa], N [T, p, K_o*K_o]).
    """
    t = act_feats.shape[0]
    p = params.W_s2ex.shape[0]
    k_a = act_feats.shape[1]
    k_efo, k_efa, k_fo, k_fa, k_oo = _sizes(params, k_o, k_a)
    b = jnp.einsum("ijr,ti->trj", params.U_efa.reshape(k_a, k_fa, k_efa), act_feats)
    pm = jnp.einsum("mrc,tcf->tmrf", params.W_s2ex.reshape(p, k_efo, k_efa), b)
    wa = jnp.einsum("mlk,tk->tml", params.W_s2oo.reshape(p, k_oo, k_a), act_feats)
    nm = jnp.einsum("tml,nl->tmn", wa, params.U_oo)
    return pm.reshape(t, p, k_efo * k_fa), nm


def filter_update_hoisted(params: FilterParams, q: jax.Array, obs_feat: jax.Array,
                          p_t: jax.Array, n_t: jax.Array, bptt: bool = False) -> jax.Array:
    """filter_update given step t's hoisted factors (`hoisted_inputs`): same maths.

    Steps 1-3 of `filter_update` become two vector-matrix products; steps 4-6
    are `filter_update`'s own. p_t [p, K_efo*K_fa], n_t [p, K_o*K_o].
    """
    k_o = obs_feat.shape[0]
    c_efo_fa = (q @ p_t).reshape(params.U_efo.shape[1], -1)
    c_oo = (q @ n_t).reshape(k_o, k_o)
    return _condition_on_obs(params, c_efo_fa, c_oo, obs_feat, bptt)


def filter_scan_hoisted(params: FilterParams, q0: jax.Array, obs_feats: jax.Array,
                        act_feats: jax.Array, bptt: bool = False) -> jax.Array:
    """filter_scan with the state-independent products hoisted out of the scan.

    The same states as `filter_scan` (up to float rounding; tested). Fewer,
    smaller operations run in sequence, which is what bounds a scan of one
    stream on an accelerator (refinement's BPTT); the hoisted products cost
    memory [T, p, K_efo*K_fa + K_o^2] and some more flops, done in parallel.

    Args / Returns: as `filter_scan`.
    """
    chex.assert_rank([q0, obs_feats, act_feats], [1, 2, 2])
    _check_params(params, q0.shape[0], obs_feats.shape[1], act_feats.shape[1])
    pm, nm = hoisted_inputs(params, act_feats, obs_feats.shape[1])

    def step(q, x):
        q1 = filter_update_hoisted(params, q, *x, bptt=bptt)
        return q1, q1

    _, qs = jax.lax.scan(step, q0, (obs_feats, pm, nm))
    return jnp.concatenate([q0[None], qs], axis=0)


def checked_filter_scan(params: FilterParams, q0: jax.Array, obs_feats: jax.Array,
                        act_feats: jax.Array) -> tuple[jax.Array, jax.Array]:
    """filter_scan plus the first step whose output is non-finite.

    Cheap and jittable; carry the index out of a jitted loop and raise outside.

    Returns:
      (states [T+1, p], first_bad int32 []): first_bad = t such that
      states[t+1] = f(states[t], o_t, a_t) is the first non-finite state, -1 if none
      (a non-finite q0 reports 0 as well).
    """
    states = filter_scan(params, q0, obs_feats, act_feats)
    bad = ~jnp.all(jnp.isfinite(states[1:]), axis=-1)
    bad = bad.at[0].set(bad[0] | ~jnp.all(jnp.isfinite(q0)))
    first = jnp.where(jnp.any(bad), jnp.argmax(bad), -1).astype(jnp.int32)
    return states, first


def _checkify_scan(params, q0, obs_feats, act_feats):
    def step(carry, x):
        q, t = carry
        q1 = filter_update(params, q, x[0], x[1])
        checkify.check(jnp.all(jnp.isfinite(q1)), "non-finite filter state at step {t}", t=t)
        return (q1, t + 1), q1

    _, qs = jax.lax.scan(step, (q0, jnp.int32(0)), (obs_feats, act_feats))
    return jnp.concatenate([q0[None], qs], axis=0)


def checkify_filter_scan(params: FilterParams, q0: jax.Array, obs_feats: jax.Array,
                         act_feats: jax.Array) -> jax.Array:
    """filter_scan that raises (checkify) with the first step giving a non-finite state.

    For debugging/evaluation outside the hot loop; jit-compiled internally.
    Raises:
      checkify.JaxRuntimeError: "non-finite filter state at step t".
    """
    err, states = jax.jit(checkify.checkify(_checkify_scan))(params, q0, obs_feats, act_feats)
    err.throw()
    return states


# ----------------------------------------------------------------------------
# Batched fast path: same maths as filter_update, restructured.


def batched_cholesky_solve(g: jax.Array, rhs: jax.Array) -> jax.Array:
    """Solve g x = rhs for a batch of small SPD matrices, batch on the minor axis.

    An unrolled Cholesky-Banachiewicz factorisation and two triangular solves
    written on scalar planes: every entry of L is a [B] vector and every
    operation is elementwise over the batch, which XLA:CPU fuses and
    vectorises (LAPACK's per-matrix calls cost microseconds each at n = 20).
    An earlier version kept L as column slices [n - j, B] joined by
    concatenates; `python -m benchmarks.filter_variants` measures both
    (v1-minor against v2-planes, benchmarks/RESULTS.md "Filter variants").

    Every L[i, j], y[i] and x[i] ends in a divide by L[j, j], not a multiply
    by its reciprocal: XLA:CPU's fusion duplicates cheap elementwise
    producers into each of their consumers, so with multiplies every x[i]'s
    fusion recomputed the whole substitution chain below it; a divide
    counts as expensive and is not duplicated, so each entry is computed
    once. Multiplies in the compiled scan step, n = 20, B = 4096: 7,471
    with reciprocals against 1,922 with divides for the solve alone, 2,940
    against 1,731 inside `filter_update_batched` (timings: v2-planes
    against v5-divide in filter_variants).

    Args:
      g: [B, n, n] SPD.
      rhs: [B, n].
    Returns:
      [B, n].
    """
    return _planes_solve(g, rhs, divide=True)


def _planes_solve(g: jax.Array, rhs: jax.Array, divide: bool) -> jax.Array:
    """`batched_cholesky_solve`; divide=False scales by multiplies with 1 / L[j, j] instead
    (the library's solve before 2026-12-16 afternoon, kept for benchmarks.filter_variants)."""
    n = g.shape[-1]
    gt = jnp.moveaxis(g, 0, -1)  # [n, n, B]
    r = jnp.moveaxis(rhs, 0, -1)  # [n, B]
    low = [[None] * n for _ in range(n)]  # low[i][j]: L[i, j], i >= j, each [B]
    inv = [None] * n  # 1 / L[j, j], only with divide=False
    scale = lambda v, j: v / low[j][j] if divide else v * inv[j]
    for j in range(n):
        s = gt[j, j]
        for k in range(j):
            s = s - low[j][k] * low[j][k]
        low[j][j] = jnp.sqrt(s)
        if not divide:
            inv[j] = 1.0 / low[j][j]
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


def filter_update_batched(params: FilterParams, q: jax.Array, obs_feat: jax.Array,
                          act_feat: jax.Array, *, solver: str = "unrolled") -> jax.Array:
    """filter_update for a batch of streams, as large matrix products.

    Same maths as SPEC sec. 4 (and `filter_update`); the shared weight products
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
    # C_oo are formed transposed (v0 against v1 in benchmarks/filter_variants.py).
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
        v = jax.vmap(lambda gg, rr: jax.scipy.linalg.cho_solve(
            jax.scipy.linalg.cho_factor(gg, lower=True), rr))(g, rhs)
    else:
        raise ValueError(f"solver must be 'unrolled' or 'lapack', got {solver!r}")
    u_efo = params.U_efo.reshape(k_fo, k_o, k_efo).transpose(1, 0, 2).reshape(k_o, k_fo * k_efo)
    a = (v @ u_efo).reshape(bsz, k_fo, k_efo)
    m = jnp.einsum("bjr,blr->bjl", a, c_fa_efo)
    return m.reshape(bsz, k_fo * k_fa) @ params.U_st


def filter_scan_batched(params: FilterParams, q0: jax.Array, obs_feats: jax.Array,
                        act_feats: jax.Array, *, solver: str = "unrolled",
                        block: int | None = None) -> jax.Array:
    """Batched scan. q0 [B, p]; obs_feats [T, B, K_o]; act_feats [T, B, K_a] -> final [B, p].

    solver: as in `filter_update_batched`.
    block: None scans all B streams at once. An int runs them in blocks of `block`
      streams, one block's whole scan after another (`lax.map`; the last block is
      padded with zero streams, whose results are dropped). Same maths, per stream;
      a small block keeps each step's intermediates in cache. On the 2-core CPU
      of benchmarks/RESULTS.md ("Filter blocks", "Filter throughput"), p = 20,
      B = 4096, 2026-12-16: blocks of 16 with solver="lapack" ran 1.06 to 1.6 times
      as fast as one block with the default solver (the spread is the machine's
      noise), and blocks of 16 with solver="unrolled" 2.5 to 3 times slower (its
      straight-line solve has a fixed cost per op that a small block does not
      amortise).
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
    out = jax.lax.map(lambda xs: scan(*xs), (q0.reshape(nb, block, -1), split(obs_feats),
                                             split(act_feats)))
    return out.reshape(nb * block, -1)[:bsz]


def _pad_streams(q0, obs_feats, act_feats, multiple: int):
    """Pads the stream axis (q0's 0, the features' 1) with zero streams to a multiple of `multiple`."""
    pad = (-q0.shape[0]) % multiple
    if not pad:
        return q0, obs_feats, act_feats
    return (jnp.pad(q0, ((0, pad), (0, 0))), jnp.pad(obs_feats, ((0, 0), (0, pad), (0, 0))),
            jnp.pad(act_feats, ((0, 0), (0, pad), (0, 0))))


# Largest block of streams for solver="lapack" sharded over several CPU devices (see
# filter_scan_sharded); blocks of 4 and 16 ran in tests and benchmarks.
_LAPACK_SHARDED_MAX_BLOCK = 64


def filter_scan_sharded(params: FilterParams, q0: jax.Array, obs_feats: jax.Array,
                        act_feats: jax.Array, *, devices=None, **kw) -> jax.Array:
    """`filter_scan_batched` with the streams split evenly across devices.

    One `jax.shard_map` program over a 1-D mesh of `devices` (default: all of
    `jax.devices()`): each device scans its share of the streams with
    `filter_scan_batched(..., **kw)` (solver, block); the parameters are replicated.
    B is padded with zero streams to a multiple of the device count and the padding
    dropped. Per stream the result is `filter_scan_batched`'s.

    A CPU is one JAX device, and XLA:CPU runs most of this scan on one core;
    `XLA_FLAGS=--xla_force_host_platform_device_count=N`, set before JAX starts,
    makes N host devices, and with N = the cores each core scans a share.
    benchmarks/filter_throughput.py measures it in a child process so started. On
    the 2-core CPU, 2026-12-16, p = 20, B = 4096, over 2 host devices, the default
    (unblocked, unrolled solve) was the fastest form measured: 5.4e5 updates/s, 29 %
    of the run's best float32 matmul rate (RESULTS.md "Filter throughput"); 2.1 to
    3.7 times one device's unblocked scan over three recorded runs.

    Several CPU devices and solver="lapack" need `block` <= 64: with jaxlib 0.10.2 the
    LAPACK Cholesky batched over 512 or more streams per device inside the scan
    deadlocked there (no CPU use, no end), so that case is refused.

    Args: as `filter_scan_batched`; devices: a sequence of devices, or None.
    Returns: [B, p].
    """
    from jax.sharding import Mesh, PartitionSpec as P

    devs = list(jax.devices() if devices is None else devices)
    if not devs:
        raise ValueError("devices is empty")
    block = kw.get("block")
    if (kw.get("solver") == "lapack" and len(devs) > 1 and any(d.platform == "cpu" for d in devs)
            and (block is None or block > _LAPACK_SHARDED_MAX_BLOCK)):
        raise ValueError(
            f"filter_scan_sharded: solver='lapack' across {len(devs)} CPU devices needs block <= "
            f"{_LAPACK_SHARDED_MAX_BLOCK}, got block={block!r} (a batched LAPACK Cholesky of 512+ "
            "streams a device deadlocked under jaxlib 0.10.2); use the default solver='unrolled', "
            "the faster one sharded, or a small block")
    bsz = q0.shape[0]
    q0, obs_feats, act_feats = _pad_streams(q0, obs_feats, act_feats, len(devs))
    mesh = Mesh(np.array(devs), ("stream",))
    run = jax.shard_map(lambda q, o, a: filter_scan_batched(params, q, o, a, **kw), mesh=mesh,
                        in_specs=(P("stream"), P(None, "stream"), P(None, "stream")),
                        out_specs=P("stream"), check_vma=False)
    return run(q0, obs_feats, act_feats)[:bsz]


# ----------------------------------------------------------------------------
# Model-level convenience (raw observations/actions in). `model` is an
# RPSRModel (rpsr_jax.psr.regression); only its fields are used here.


def obs_features(model, o: jax.Array) -> jax.Array:
    """phi_o(o): o [d_o] -> [K_o]."""
    return apply_features(model.obs_map, o)


def act_features(model, a: jax.Array) -> jax.Array:
    """phi_a(a): a [d_a] -> [K_a]."""
    return apply_features(model.act_map, a)


def model_update(model, q: jax.Array, o: jax.Array, a: jax.Array) -> jax.Array:
    """q' = f(q, phi_o(o_t), phi_a(a_t)) from raw o_t [d_o] and a_t [d_a]; q [p]."""
    return filter_update(model.filter, q, obs_features(model, o), act_features(model, a))


def model_update_checked(model, q: jax.Array, o: jax.Array,
                         a: jax.Array) -> tuple[jax.Array, jax.Array]:
    """model_update plus a cheap bool flag `ok` (all entries of q' finite)."""
    q1 = model_update(model, q, o, a)
    return q1, jnp.all(jnp.isfinite(q1))


def initial_state(model, o0: jax.Array) -> jax.Array:
    """Episode start (SPEC sec. 6): f(q0, phi_o(o_0), phi_a(0)). o0 [d_o] -> [p]."""
    d_a = model.act_map.V.shape[0]
    return model_update(model, model.q0, o0, jnp.zeros((d_a,), o0.dtype))


def predict_one_step(model, q: jax.Array, a: jax.Array) -> jax.Array:
    """o_hat_t = kron(q_t, phi_a(a_t)) W_1s (SPEC sec. 3). q [p], a [d_a] -> [d_o]."""
    return kron_rows(q, act_features(model, a)) @ model.W_1s


def predict_horizon(model, q: jax.Array, a_seq: jax.Array) -> jax.Array:
    """o_hat_{t..t+k-1} = kron(q_t, phi_fa(a_{t..t+k-1})) W_h. q [p], a_seq [k, d_a] -> [k, d_o]."""
    chex.assert_rank(a_seq, 2)
    out = kron_rows(q, apply_features(model.fut_act_map, a_seq.reshape(-1))) @ model.W_h
    return out.reshape(a_seq.shape[0], -1)
