"""Random Fourier features + PCA maps and window extraction (SPEC sec. 2).

Everything here is pure JAX with static shapes: masks, never boolean indexing,
so that fitting is jittable and vmappable over seeds.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np


class FeatureMap(NamedTuple):
    """A fitted RFF + PCA map, static after fitting (SPEC sec. 2).

    phi(x) = [cos(x V), sin(x V)] / sqrt(D) @ U, with the bandwidth (and any
    input-block scaling) folded into V.
    """

    V: jax.Array  # [d, D] float32: N(0,1) / bandwidth (times the block scales)
    U: jax.Array  # [2D, K] float32: top-K PCA basis, no centering
    bandwidth: jax.Array  # [] float32: s = sqrt(percentile_kw of pairwise sq. dists)


def rff(V: jax.Array, x: jax.Array) -> jax.Array:
    """Random Fourier features [cos(xV), sin(xV)] / sqrt(D).

    Args:
      V: [d, D] frequencies (bandwidth folded in).
      x: [..., d] inputs.
    Returns:
      [..., 2D] features.
    """
    z = x @ V
    return jnp.concatenate([jnp.cos(z), jnp.sin(z)], axis=-1) / jnp.sqrt(
        jnp.asarray(V.shape[1], z.dtype))


def apply_features(fmap: FeatureMap, x: jax.Array) -> jax.Array:
    """Apply a fitted map. x: [..., d] -> [..., K] (one stream is x[d] -> [K])."""
    chex.assert_axis_dimension(x, -1, fmap.V.shape[0])
    return rff(fmap.V, x) @ fmap.U


# Input rows (x's rows, all axes but the last) whose 2D random features
# apply_features_blocked holds at once: 8192 x 2000 float32 = 64 MiB.
FEATURE_BLOCK_ROWS = 8192


def apply_features_blocked(fmap: FeatureMap, x: jax.Array, max_rows: int = FEATURE_BLOCK_ROWS) -> jax.Array:
    """``apply_features`` over x's leading axis in blocks (``lax.map`` with ``batch_size``).

    The same values as ``apply_features(fmap, x)``; only the [..., 2D] random
    features of about ``max_rows`` input rows exist at once, instead of all of
    them (refinement's padded trajectories, 1000 x 190 rows on CartPole, make
    1.5 GB of features per map otherwise).
    """
    chex.assert_axis_dimension(x, -1, fmap.V.shape[0])
    if x.ndim < 2:
        return apply_features(fmap, x)
    block = max(1, max_rows // max(math.prod(x.shape[1:-1]), 1))  # leading-axis entries a block
    if block >= x.shape[0]:
        return apply_features(fmap, x)
    return jax.lax.map(lambda xi: apply_features(fmap, xi), x, batch_size=block)


# ----------------------------------------------------------------------------
# Bandwidth: exact percentile of masked pairwise squared distances.


def _masked_order_stats(vals: jax.Array, valid: jax.Array, rank: jax.Array) -> jax.Array:
    """Exact order statistics `rank` and `rank + 1` (0-based) of the valid entries.

    Radix selection over float32 bit patterns (monotone for non-negative
    floats): a histogram of the high 16 bits picks the bucket holding rank,
    a histogram of the low 16 bits within that bucket picks the value; then
    one count and one masked minimum give the next order statistic. Four
    passes over the values (`jnp.bincount`, `jnp.sum`, `jnp.min`) instead of a
    sort of n^2/2 values. Before 2026-12-18 a bisection of 33 counting passes
    gave the same values, 2.5 to 3 times slower on 10,000 rows' distances
    (`percentile_bandwidth`'s default subsample).

    Args:
      vals: [...] non-negative float32 values (-0.0 counts as 0.0).
      valid: [...] bool, same shape.
      rank: [] int32 rank; rank + 1 is clamped to the number of valid entries.
    Returns:
      [2] float32 order statistics (rank, rank + 1).
    """
    bits = jax.lax.bitcast_convert_type(vals.astype(jnp.float32), jnp.int32)
    inf = jnp.int32(0x7F800000)
    # +inf: sorts last; -0.0 (sign bit set, a negative int) as +0.0.
    flat = jnp.where(valid, jnp.maximum(bits, 0), inf).reshape(-1)
    high = flat >> 16  # [0, 2^15)
    c_high = jnp.cumsum(jnp.bincount(high, length=1 << 15))
    bucket = jnp.searchsorted(c_high, rank, side="right").astype(jnp.int32)  # first with count > rank
    below = jnp.where(bucket > 0, c_high[jnp.maximum(bucket - 1, 0)], 0)
    low = jnp.where(high == bucket, flat & 0xFFFF, 1 << 16)  # others into an extra bin, dropped
    c_low = jnp.cumsum(jnp.bincount(low, length=(1 << 16) + 1)[: 1 << 16])
    lo = (bucket << 16) | jnp.searchsorted(c_low, rank - below, side="right").astype(jnp.int32)
    n_le = jnp.sum(flat <= lo, dtype=jnp.int32)
    n_valid = jnp.sum(valid, dtype=jnp.int32)
    nxt = jnp.min(jnp.where(flat > lo, flat, inf))
    hi = jnp.where((n_le > rank + 1) | (rank + 1 >= n_valid), lo, nxt)
    return jax.lax.bitcast_convert_type(jnp.stack([lo, hi]), jnp.float32)


def percentile_bandwidth(key: jax.Array, x: jax.Array, mask: jax.Array, kw: float,
                         max_rows: int) -> jax.Array:
    """s = sqrt(percentile_kw of pairwise squared distances) (SPEC sec. 2).

    Pairs i < j over a random subsample of at most `max_rows` valid rows, drawn
    by a masked permutation (invalid rows are pushed past the valid ones), so
    the shapes are static. Linear interpolation as numpy.percentile.

    Args:
      key: PRNG key.
      x: [M, d] rows.
      mask: [M] bool, valid rows.
      kw: percentile in [0, 100].
      max_rows: subsample size cap.
    Returns:
      [] bandwidth.
    """
    chex.assert_rank(x, 2)
    m_rows = x.shape[0]
    n = min(int(max_rows), m_rows)
    u = jax.random.uniform(key, (m_rows,))
    order = jnp.argsort(jnp.where(mask, u, 2.0 + u))
    idx = order[:n]
    xs = x[idx].astype(jnp.float32)
    ms = mask[idx]
    # Centre for a better-conditioned Gram form of the squared distances.
    w = ms.astype(jnp.float32)
    mu = jnp.sum(xs * w[:, None], 0) / jnp.maximum(jnp.sum(w), 1.0)
    xs = (xs - mu) * w[:, None]
    sq = jnp.sum(xs * xs, axis=1)
    d2 = jnp.maximum(sq[:, None] + sq[None, :] - 2.0 * (xs @ xs.T), 0.0)
    ii = jnp.arange(n)
    pair = (ii[:, None] < ii[None, :]) & ms[:, None] & ms[None, :]
    n_valid = jnp.sum(ms, dtype=jnp.int32)
    n_pairs = jnp.maximum(n_valid * (n_valid - 1) // 2, 1)
    pos = (kw / 100.0) * (n_pairs - 1).astype(jnp.float32)
    lo = jnp.floor(pos).astype(jnp.int32)
    st = _masked_order_stats(d2, pair, lo)
    frac = pos - lo.astype(jnp.float32)
    val = st[0] + frac * (st[1] - st[0])
    # Degenerate data (all rows equal / < 2 rows): fall back to 1.
    return jnp.where(val > 0, jnp.sqrt(val), 1.0)


# ----------------------------------------------------------------------------
# PCA by randomized SVD (Halko et al.), no centering.


def randomized_basis(key: jax.Array, x: jax.Array, k: int, power_iters: int = 2,
                     oversample: int = 20) -> jax.Array:
    """Top-k left singular vectors of the (F x M) matrix x^T (SPEC sec. 2).

    Rows of x that are masked out must be zero (they then do not contribute).

    Args:
      key: PRNG key.
      x: [M, F] data, one row per sample.
      k: number of components (<= F).
    Returns:
      [F, k] orthonormal basis.
    """
    chex.assert_rank(x, 2)
    m, f = x.shape
    if k > f:
        raise ValueError(f"randomized_basis: k={k} exceeds the feature dimension {f}")
    ell = min(k + oversample, f, max(m, k))
    omega = jax.random.normal(key, (m, ell), x.dtype)
    q, _ = jnp.linalg.qr(x.T @ omega)  # [F, ell]
    for _ in range(power_iters):
        z, _ = jnp.linalg.qr(x @ q)  # [M, ell]
        q, _ = jnp.linalg.qr(x.T @ z)  # [F, ell]
    b = (x @ q).T  # [ell, M]
    ub, _, _ = jnp.linalg.svd(b, full_matrices=False)
    return q @ ub[:, :k]


def block_scales(x: jax.Array, mask: jax.Array, block_sizes: Sequence[int]) -> jax.Array:
    """Per-coordinate scale giving each input block unit mean coordinate variance.

    The optional input scaling of SPEC sec. 2 (last bullet). Args: x [M, d],
    mask [M]; block_sizes sum to d. Returns [d].
    """
    w = mask.astype(x.dtype)
    nw = jnp.maximum(jnp.sum(w), 1.0)
    mu = jnp.sum(x * w[:, None], 0) / nw
    var = jnp.sum(((x - mu) ** 2) * w[:, None], 0) / nw  # [d]
    out, start = [], 0
    for size in block_sizes:
        v = jnp.mean(var[start:start + size])
        s = jnp.where(v > 0, 1.0 / jnp.sqrt(v), 1.0)
        out.append(jnp.full((size,), s, x.dtype))
        start += size
    return jnp.concatenate(out)


def fit_feature_map(key: jax.Array, x: jax.Array, mask: jax.Array, k: int, *, num_rff: int,
                    kw: float, max_rows: int, power_iters: int, oversample: int,
                    block_sizes: Sequence[int] | None = None) -> FeatureMap:
    """Fit one RFF + PCA map on the valid rows (SPEC sec. 2).

    Args:
      key: PRNG key (split here three ways: subsample, frequencies, SVD).
      x: [M, d] raw inputs.
      mask: [M] bool valid rows.
      k: output dimension K.
      block_sizes: if given, scale each input block before the RFF.
    Returns:
      FeatureMap with V [d, num_rff], U [2*num_rff, k].
    """
    chex.assert_rank(x, 2)
    chex.assert_shape(mask, (x.shape[0],))
    k_bw, k_v, k_svd = jax.random.split(key, 3)
    x = x.astype(jnp.float32)
    d = x.shape[1]
    scale = (block_scales(x, mask, block_sizes) if block_sizes is not None
             else jnp.ones((d,), jnp.float32))
    xs = x * scale
    s = percentile_bandwidth(k_bw, xs, mask, kw, max_rows)
    V = jax.random.normal(k_v, (d, num_rff), jnp.float32) / s * scale[:, None]
    feats = rff(V, x) * mask[:, None].astype(jnp.float32)
    U = randomized_basis(k_svd, feats, k, power_iters, oversample)
    return FeatureMap(V=V, U=U, bandwidth=s)


# ----------------------------------------------------------------------------
# Windows over padded trajectories.


class Windows(NamedTuple):
    """Windows at t = L + w, w in [0, T - L - k) (SPEC sec. 2), all [N, W, ...]."""

    past: jax.Array  # [N, W, L*(d_o+d_a)]: o_{t-L..t-1} then a_{t-L..t-1}
    obs: jax.Array  # [N, W, d_o]: o_t
    act: jax.Array  # [N, W, d_a]: a_t
    fut_obs: jax.Array  # [N, W, k*d_o]: o_{t..t+k-1}
    fut_act: jax.Array  # [N, W, k*d_a]: a_{t..t+k-1}
    sfut_obs: jax.Array  # [N, W, k*d_o]: o_{t+1..t+k}
    sfut_act: jax.Array  # [N, W, k*d_a]: a_{t+1..t+k}
    mask: jax.Array  # [N, W] bool: L <= t < len - k


def extract_windows(obs: jax.Array, act: jax.Array, lengths: jax.Array, past_len: int,
                    fut_len: int) -> Windows:
    """Past, future and shifted-future windows over a padded batch.

    Args:
      obs: [N, T, d_o]; act: [N, T, d_a] (index t holds (a_t, o_t), a_0 = 0).
      lengths: [N] number of valid steps.
      past_len: L; fut_len: k. Requires T > L + k.
    Returns:
      Windows with W = T - L - k.
    """
    chex.assert_rank([obs, act, lengths], [3, 3, 1])
    n, t_max, d_o = obs.shape
    d_a = act.shape[2]
    L, k = past_len, fut_len
    w = t_max - L - k
    if w < 1:
        raise ValueError(f"extract_windows: T={t_max} must exceed past_len + fut_len = {L + k}")
    t = L + jnp.arange(w)
    past_idx = t[:, None] + jnp.arange(-L, 0)[None, :]  # [W, L]
    fut_idx = t[:, None] + jnp.arange(k)[None, :]  # [W, k]

    def take(x, idx):  # x [N, T, d], idx [W, m] -> [N, W, m*d]
        g = x[:, idx]  # [N, W, m, d]
        return g.reshape(n, w, -1)

    past = jnp.concatenate([take(obs, past_idx), take(act, past_idx)], axis=-1)
    mask = t[None, :] < (lengths[:, None] - k)
    return Windows(past=past, obs=obs[:, t], act=act[:, t], fut_obs=take(obs, fut_idx),
                   fut_act=take(act, fut_idx), sfut_obs=take(obs, fut_idx + 1),
                   sfut_act=take(act, fut_idx + 1), mask=mask)


def kron_rows(a: jax.Array, b: jax.Array) -> jax.Array:
    """Row-wise Kronecker product, a the major index. a [..., m], b [..., n] -> [..., m*n]."""
    return (a[..., :, None] * b[..., None, :]).reshape(*a.shape[:-1], a.shape[-1] * b.shape[-1])


def lowertri_index(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Static indices of the lower triangle and the (i, j) -> tril-position map.

    Returns (rows, cols) of np.tril_indices(n) and expand [n*n] with
    expand[i*n + j] = position of (max(i,j), min(i,j)).
    """
    rows, cols = np.tril_indices(n)
    pos = np.zeros((n, n), np.int32)
    pos[rows, cols] = np.arange(rows.shape[0])
    pos[cols, rows] = np.arange(rows.shape[0])
    return rows, cols, pos.reshape(-1)
