"""Random Fourier features + PCA maps and window extraction (docs/method.md#features).

Everything here is pure JAX with static shapes: masks, never boolean indexing,
so that fitting is jittable and vmappable over seeds.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np

from rpsr_jax.psr._doc import document_fields


@document_fields
class FeatureMap(NamedTuple):
    """A fitted random-Fourier-feature + PCA map, frozen after fitting (docs/method.md#features).

    ``phi(x) = [cos(x V), sin(x V)] / sqrt(D) @ U``, the bandwidth (and any
    input-block scaling) folded into V.

    Attributes:
      V: [d, D] float32: N(0, 1) frequencies divided by the bandwidth (and times any input-block scales); d is the
        raw input size, D = PSRConfig.num_rff.
      U: [2D, K] float32: the top-K PCA basis of the random features (no centring); K is the map's output size.
      bandwidth: [] float32: s, the square root of the kw-th percentile of pairwise squared input distances.
    """

    V: jax.Array
    U: jax.Array
    bandwidth: jax.Array


# pi / 2 as three float32 parts (Cody and Waite), the first two with 12 significant bits, so that
# n * part is exact for |n| < 2**12 and the reduced argument z - n * pi / 2 carries no error of its own.
_PIO2 = (1.5703125, 4.837512969970703e-4, 7.549790126404332e-8)
# Minimax polynomials on [-pi/4, pi/4] (Cephes' sinf and cosf, Moshier 1989): sin r = r + r^3 S(r^2),
# cos r = 1 - r^2 / 2 + r^4 C(r^2).
_SIN = (-1.6666654611e-1, 8.3321608736e-3, -1.9515295891e-4)
_COS = (4.166664568298827e-2, -1.388731625493765e-3, 2.443315711809948e-5)
# |z| below which sincos is within 1e-7 of the float64 sine and cosine of the float32 input (tested).
SINCOS_RANGE = 2.0**18


def _poly(r2: jax.Array, coef) -> jax.Array:
    out = jnp.asarray(coef[-1], r2.dtype)
    for c in coef[-2::-1]:
        out = out * r2 + c
    return out


def _reduce(z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """z = n pi/2 + r with r in [-pi/4, pi/4]: (n as int32, r)."""
    n = jnp.round(z * (2.0 / np.pi))
    return n.astype(jnp.int32), z - n * _PIO2[0] - n * _PIO2[1] - n * _PIO2[2]


def _sin_quadrant(quadrant: jax.Array, r: jax.Array) -> jax.Array:
    """sin(quadrant pi/2 + r) for r in [-pi/4, pi/4] by the minimax polynomials."""
    r2 = r * r
    s = r + r * r2 * _poly(r2, _SIN)
    c = 1.0 - 0.5 * r2 + r2 * r2 * _poly(r2, _COS)
    quadrant = quadrant & 3
    out = jnp.where((quadrant & 1) == 1, c, s)
    return jnp.where(quadrant >= 2, -out, out)


def sincos(z: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(sin z, cos z), elementwise, in a form XLA fuses into one vectorised loop.

    Range reduction to r = z - n pi/2 in [-pi/4, pi/4] with pi/2 in three parts, then
    minimax polynomials for sin r and cos r, and the quadrant n mod 4 picks and signs
    them (cos z = sin(z + pi/2): the quadrant n + 1). Within 1e-7 of float64 NumPy's
    sine and cosine (about two float32 rounding steps of 1) for |z| < SINCOS_RANGE,
    tested; beyond it the reduction loses bits. On the CPU, XLA calls a scalar
    routine for each element of ``jnp.sin`` / ``jnp.cos``; this is a few multiplies
    and adds that vectorise (benchmarks/RESULTS.md, "Filter roofline").
    """
    n, r = _reduce(jnp.asarray(z))
    return _sin_quadrant(n, r), _sin_quadrant(n + 1, r)


def rff(V: jax.Array, x: jax.Array) -> jax.Array:
    """Random Fourier features [cos(xV), sin(xV)] / sqrt(D), by `sincos`'s maths.

    Args:
      V: [d, D] frequencies (bandwidth folded in).
      x: [..., d] inputs.
    Returns:
      [..., 2D] features.
    """
    return _rff_of(x @ V) / jnp.sqrt(jnp.asarray(V.shape[1], V.dtype))


def _rff_of(z: jax.Array) -> jax.Array:
    """[cos z, sin z] along the last axis, as one elementwise computation: [..., D] -> [..., 2D]."""
    n, r = _reduce(z)
    shift = jnp.array([1, 0], jnp.int32)[:, None]  # cos first: quadrant n + 1
    out = _sin_quadrant(n[..., None, :] + shift, r[..., None, :])
    return out.reshape(*z.shape[:-1], 2 * z.shape[-1])


def projection_rows(fmap: FeatureMap) -> jax.Array:
    """``U^T / sqrt(D)`` [K, 2D]: the map's basis laid out for `apply_features_rows`."""
    return fmap.U.T / jnp.sqrt(jnp.asarray(fmap.V.shape[1], fmap.U.dtype))


def apply_features_rows(V: jax.Array, rows: jax.Array, x: jax.Array) -> jax.Array:
    """`apply_features` for ONE input x [d] from V and ``rows = projection_rows(fmap)``: -> [K].

    The same maths with the scale folded into the basis, which is stored with the
    contracted axis minor: under ``vmap`` over models (the seeds) XLA:CPU's batched
    matrix-vector product is several times faster in that layout than in U's. For a
    small input (d <= 8) x V is summed elementwise, in the same loop as the sines.
    """
    chex.assert_rank(x, 1)
    z = sum(x[i] * V[i] for i in range(x.shape[0])) if x.shape[0] <= 8 else x @ V
    return rows @ _rff_of(z)


def apply_features(fmap: FeatureMap, x: jax.Array) -> jax.Array:
    """Apply a fitted map. x: [..., d] -> [..., K] (one stream is x[d] -> [K])."""
    chex.assert_axis_dimension(x, -1, fmap.V.shape[0])
    return rff(fmap.V, x) @ fmap.U


# Rows a stage of the fit holds at once by default (``PSRConfig.block_rows``):
# 1024 rows of 2 x 1000 random features are 8 MiB in float32.
BLOCK_ROWS = 1024


def apply_features_blocked(fmap: FeatureMap, x: jax.Array, max_rows: int = BLOCK_ROWS) -> jax.Array:
    """``apply_features`` over x's rows (all axes but the last), ``max_rows`` at a time.

    The same values as ``apply_features(fmap, x)``; only the [..., 2D] random
    features of ``max_rows`` input rows exist at once, instead of all of them
    (refinement's padded trajectories, 1000 x 190 rows on CartPole, make
    1.5 GB of features per map otherwise). x: [..., d] -> [..., K].
    """
    chex.assert_axis_dimension(x, -1, fmap.V.shape[0])
    flat = x.reshape(-1, x.shape[-1])
    out = map_row_blocks(lambda xb: apply_features(fmap, xb), flat, max(1, int(max_rows)))
    return out.reshape(*x.shape[:-1], out.shape[-1])


def _blocks(tree, block_rows: int):
    """Each leaf's leading axis M cut into [ceil(M / b), b, ...] blocks, zero-padded at the end."""
    m = jax.tree.leaves(tree)[0].shape[0]
    nb = -(-m // block_rows)

    def cut(x):
        x = jnp.pad(x, [(0, nb * block_rows - m)] + [(0, 0)] * (x.ndim - 1))
        return x.reshape(nb, block_rows, *x.shape[1:])

    return jax.tree.map(cut, tree), m


def rows_in_use(mask: jax.Array) -> jax.Array:
    """1 + the index of the last valid row (0 if none): rows past it are all masked. [M] -> []."""
    return jnp.max(jnp.where(mask, jnp.arange(1, mask.shape[0] + 1), 0))


def map_row_blocks(fn, tree, block_rows: int, num_rows: jax.Array | None = None):
    """``fn(tree)`` computed ``block_rows`` rows at a time (``lax.map`` over blocks).

    ``fn`` maps a pytree of [b, ...] leaves to an array [b, ...]; padded rows
    are zeros and are cut from the result [M, ...]. ``num_rows``: rows at or
    past it are known to give zeros (masked rows sorted last); blocks that
    start there are not computed (``lax.cond``: a real skip where seeds are
    ``lax.map``-ped, a select under ``vmap``) and give zeros.
    """
    m = jax.tree.leaves(tree)[0].shape[0]
    if block_rows >= m and num_rows is None:
        return fn(tree)
    blocks, m = _blocks(tree, block_rows)
    if num_rows is None:
        out = jax.lax.map(fn, blocks)
    else:
        shape = jax.eval_shape(fn, jax.tree.map(lambda x: x[0], blocks))
        zeros = lambda blk: jnp.zeros(shape.shape, shape.dtype)  # noqa: E731
        out = jax.lax.map(
            lambda ib: jax.lax.cond(ib[0] * block_rows < num_rows, fn, zeros, ib[1]),
            (jnp.arange(jax.tree.leaves(blocks)[0].shape[0]), blocks),
        )
    return out.reshape(-1, *out.shape[2:])[:m]


def sum_row_blocks(fn, tree, block_rows: int, num_rows: jax.Array | None = None):
    """``sum over row blocks of fn(block)``, ``block_rows`` rows at a time.

    For products such as X^T Z where fn's output is additive over rows. Padded
    rows are zeros: ``fn`` must give zero for them (a zero mask, a zero row of
    Z). ``num_rows``: rows at or past it are known to give zero; the loop stops
    at the block that holds the last row before it.
    """
    m = jax.tree.leaves(tree)[0].shape[0]
    if block_rows >= m and num_rows is None:
        return fn(tree)
    blocks, _ = _blocks(tree, block_rows)
    nb = jax.tree.leaves(blocks)[0].shape[0]
    used = nb if num_rows is None else jnp.clip((num_rows + block_rows - 1) // block_rows, 1, nb)
    block = lambda i: jax.tree.map(lambda x: x[i], blocks)  # noqa: E731
    return jax.lax.fori_loop(1, used, lambda i, acc: acc + fn(block(i)), fn(block(0)))


# ----------------------------------------------------------------------------
# Bandwidth: exact percentile of masked pairwise squared distances.


_INF_BITS = 0x7F800000  # float32 +inf's bit pattern: invalid entries sort last


def _order_bits(vals: jax.Array, valid: jax.Array) -> jax.Array:
    """Flat int32 bit patterns of non-negative float32 ``vals`` (monotone); invalid -> +inf."""
    bits = jax.lax.bitcast_convert_type(vals.astype(jnp.float32), jnp.int32)
    # -0.0 (sign bit set, a negative int) as +0.0.
    return jnp.where(valid, jnp.maximum(bits, 0), jnp.int32(_INF_BITS)).reshape(-1)


def masked_order_stats_blocked(block, num_blocks, rank: jax.Array) -> jax.Array:
    """Exact order statistics ``rank`` and ``rank + 1`` (0-based) of values made block by block.

    Radix selection over float32 bit patterns (monotone for non-negative
    floats), in two passes over the blocks: a histogram of the high 16 bits
    picks the bucket holding ``rank``; a histogram of the low 16 bits within
    that bucket, and the least value above it, give the value and the next
    one. Only one block of values exists at a time, so the memory is set by
    the block, not by the number of values.

    Args:
      block: ``i -> (vals, valid)`` for block ``i`` (traced int32): non-negative
        float32 values (-0.0 counts as 0.0) and a bool mask of their shape.
      num_blocks: number of blocks (an int, or a traced int32: blocks past it
        hold no valid value and are not made).
      rank: [] int32 rank; rank + 1 is clamped to the number of valid entries.
    Returns:
      [2] float32 order statistics (rank, rank + 1).
    """
    inf = jnp.int32(_INF_BITS)

    def over_blocks(fn, init):
        return jax.lax.fori_loop(0, num_blocks, lambda i, acc: fn(*block(i), acc), init)

    def high_pass(vals, valid, acc):
        hist, n_valid = acc
        flat = _order_bits(vals, valid)
        return hist + jnp.bincount(flat >> 16, length=1 << 15), n_valid + jnp.sum(valid, dtype=jnp.int32)

    c_high, n_valid = over_blocks(high_pass, (jnp.zeros(1 << 15, jnp.int32), jnp.int32(0)))
    c_high = jnp.cumsum(c_high)
    bucket = jnp.searchsorted(c_high, rank, side="right").astype(jnp.int32)  # first with count > rank
    below = jnp.where(bucket > 0, c_high[jnp.maximum(bucket - 1, 0)], 0)

    def low_pass(vals, valid, acc):
        hist, above = acc
        flat = _order_bits(vals, valid)
        high = flat >> 16
        low = jnp.where(high == bucket, flat & 0xFFFF, 1 << 16)  # others into an extra bin, dropped
        above = jnp.minimum(above, jnp.min(jnp.where(high > bucket, flat, inf)))
        return hist + jnp.bincount(low, length=(1 << 16) + 1)[: 1 << 16], above

    c_low, above = over_blocks(low_pass, (jnp.zeros(1 << 16, jnp.int32), inf))
    c_low = jnp.cumsum(c_low)
    lo_low = jnp.searchsorted(c_low, rank - below, side="right").astype(jnp.int32)
    lo = (bucket << 16) | lo_low
    n_le = below + c_low[lo_low]
    # The next value: the next non-empty low bin of the bucket, else the least value above it.
    nxt_low = jnp.searchsorted(c_low, c_low[lo_low], side="right").astype(jnp.int32)
    nxt = jnp.where(nxt_low < (1 << 16), (bucket << 16) | nxt_low, above)
    hi = jnp.where((n_le > rank + 1) | (rank + 1 >= n_valid), lo, nxt)
    return jax.lax.bitcast_convert_type(jnp.stack([lo, hi]), jnp.float32)


def _masked_order_stats(vals: jax.Array, valid: jax.Array, rank: jax.Array) -> jax.Array:
    """`masked_order_stats_blocked` of one array: vals, valid [...] -> [2] (rank, rank + 1)."""
    return masked_order_stats_blocked(lambda i: (vals, valid), 1, rank)


def percentile_bandwidth(
    key: jax.Array, x: jax.Array, mask: jax.Array, kw: float, max_rows: int, block_rows: int = BLOCK_ROWS
) -> jax.Array:
    """s = sqrt(percentile_kw of pairwise squared distances) (docs/method.md#features).

    Pairs i < j over a random subsample of at most `max_rows` valid rows, drawn
    by a masked permutation (invalid rows are pushed past the valid ones), so
    the shapes are static. Linear interpolation as numpy.percentile. The
    distances are made a ``block_rows`` x ``block_rows`` tile of the upper
    triangle at a time (`masked_order_stats_blocked`), never all at once, and
    tiles of rows past the valid ones are not made.

    Args:
      key: PRNG key.
      x: [M, d] rows.
      mask: [M] bool, valid rows.
      kw: percentile in [0, 100].
      max_rows: subsample size cap.
      block_rows: the side of a tile of the distance matrix.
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
    b = max(1, min(int(block_rows), n))
    nb = -(-n // b)
    pad = nb * b - n  # rows past n: never valid
    xs, sq, ms = jnp.pad(xs, ((0, pad), (0, 0))), jnp.pad(sq, (0, pad)), jnp.pad(ms, (0, pad))
    # Tiles (i, j), i <= j, of b x b distances, by column of tiles: those of the first u
    # row blocks are the first u (u + 1) / 2.
    tj, ti = np.nonzero(np.tril(np.ones((nb, nb), bool)))
    ti, tj = jnp.asarray(ti, jnp.int32), jnp.asarray(tj, jnp.int32)

    def distances(t):  # tile t of the squared distances, pairs i < j
        ri, rj = ti[t] * b, tj[t] * b
        xi, xj = (jax.lax.dynamic_slice_in_dim(xs, r, b) for r in (ri, rj))
        si, sj = (jax.lax.dynamic_slice_in_dim(sq, r, b) for r in (ri, rj))
        mi, mj = (jax.lax.dynamic_slice_in_dim(ms, r, b) for r in (ri, rj))
        d2 = jnp.maximum(si[:, None] + sj[None, :] - 2.0 * (xi @ xj.T), 0.0)
        pair = ((ri + jnp.arange(b))[:, None] < (rj + jnp.arange(b))[None, :]) & mi[:, None] & mj[None, :]
        return d2, pair

    n_valid = jnp.sum(ms, dtype=jnp.int32)
    n_pairs = jnp.maximum(n_valid * (n_valid - 1) // 2, 1)
    pos = (kw / 100.0) * (n_pairs - 1).astype(jnp.float32)
    lo = jnp.floor(pos).astype(jnp.int32)
    # The subsample's valid rows come first: tiles past them hold no pair.
    used = jnp.clip((n_valid + b - 1) // b, 1, nb)
    st = masked_order_stats_blocked(distances, used * (used + 1) // 2, lo)
    frac = pos - lo.astype(jnp.float32)
    val = st[0] + frac * (st[1] - st[0])
    # Degenerate data (all rows equal / < 2 rows): fall back to 1.
    return jnp.where(val > 0, jnp.sqrt(val), 1.0)


# ----------------------------------------------------------------------------
# PCA by randomized SVD (Halko et al.), no centering.


def randomized_basis(
    key: jax.Array,
    x,
    k: int,
    power_iters: int = 2,
    oversample: int = 20,
    *,
    rows_fn=None,
    block_rows: int | None = None,
    num_rows: jax.Array | None = None,
) -> jax.Array:
    """Top-k left singular vectors of the (F x M) matrix X^T, by randomized SVD.

    X is ``x`` itself, or, with ``rows_fn``, the matrix whose rows are
    ``rows_fn(rows of x)``, computed ``block_rows`` rows at a time and never
    held whole: each product with X or X^T makes X's rows again, block by
    block (``2 * power_iters + 2`` passes). Rows of X that are masked out must
    be zero (they then do not contribute).

    Args:
      key: PRNG key.
      x: [M, F] data, one row per sample; with ``rows_fn``, a pytree of
        [M, ...] arrays.
      k: number of components (<= F).
      rows_fn: pytree of [b, ...] blocks of ``x`` -> [b, F] rows of X; padded
        rows of the last block are zeros and must give zero rows.
      block_rows: rows of X held at once (None: all).
      num_rows: rows of X at or past it are zero (masked rows sorted last);
        their blocks are skipped (`map_row_blocks`, `sum_row_blocks`).
    Returns:
      [F, k] orthonormal basis.
    """
    if rows_fn is None:
        chex.assert_rank(x, 2)
        rows_fn = lambda xb: xb  # noqa: E731
    m = jax.tree.leaves(x)[0].shape[0]
    f = jax.eval_shape(rows_fn, jax.tree.map(lambda a: jax.ShapeDtypeStruct((1, *a.shape[1:]), a.dtype), x)).shape[1]
    if k > f:
        raise ValueError(f"randomized_basis: k={k} exceeds the feature dimension {f}")
    b = m if block_rows is None else max(1, min(int(block_rows), m))
    ell = min(k + oversample, f, max(m, k))

    def times(q):  # X q: [M, ell]
        return map_row_blocks(lambda xb: rows_fn(xb) @ q, x, b, num_rows)

    def t_times(z):  # X^T z: [F, ell]
        return sum_row_blocks(lambda xz: rows_fn(xz[0]).T @ xz[1], (x, z), b, num_rows)

    omega = jax.random.normal(key, (m, ell), jnp.float32)
    q, _ = jnp.linalg.qr(t_times(omega))  # [F, ell]
    for _ in range(power_iters):
        z, _ = jnp.linalg.qr(times(q))  # [M, ell]
        q, _ = jnp.linalg.qr(t_times(z))  # [F, ell]
    ub, _, _ = jnp.linalg.svd(times(q).T, full_matrices=False)  # [ell, M]
    return q @ ub[:, :k]


def block_scales(x: jax.Array, mask: jax.Array, block_sizes: Sequence[int]) -> jax.Array:
    """Per-coordinate scale giving each input block unit mean coordinate variance.

    The optional input scaling of docs/method.md#features (last bullet). Args: x [M, d],
    mask [M]; block_sizes sum to d. Returns [d].
    """
    w = mask.astype(x.dtype)
    nw = jnp.maximum(jnp.sum(w), 1.0)
    mu = jnp.sum(x * w[:, None], 0) / nw
    var = jnp.sum(((x - mu) ** 2) * w[:, None], 0) / nw  # [d]
    out, start = [], 0
    for size in block_sizes:
        v = jnp.mean(var[start : start + size])
        s = jnp.where(v > 0, 1.0 / jnp.sqrt(v), 1.0)
        out.append(jnp.full((size,), s, x.dtype))
        start += size
    return jnp.concatenate(out)


def fit_feature_map(
    key: jax.Array,
    x: jax.Array,
    mask: jax.Array,
    k: int,
    *,
    num_rff: int,
    kw: float,
    max_rows: int,
    power_iters: int,
    oversample: int,
    block_sizes: Sequence[int] | None = None,
    block_rows: int = BLOCK_ROWS,
) -> FeatureMap:
    """Fit one RFF + PCA map on the valid rows (docs/method.md#features).

    Args:
      key: PRNG key (split here three ways: subsample, frequencies, SVD).
      x: [M, d] raw inputs.
      mask: [M] bool valid rows.
      k: output dimension K.
      block_sizes: if given, scale each input block before the RFF.
      block_rows: rows whose pairwise distances or random features are held
        at once (`percentile_bandwidth`, `randomized_basis`).
    Returns:
      FeatureMap with V [d, num_rff], U [2*num_rff, k].
    """
    chex.assert_rank(x, 2)
    (fmap,) = fit_feature_maps(
        [key],
        [x],
        mask,
        k,
        num_rff=num_rff,
        kw=kw,
        max_rows=max_rows,
        power_iters=power_iters,
        oversample=oversample,
        block_sizes=[block_sizes],
        block_rows=block_rows,
    )
    return fmap


def fit_feature_maps(
    keys: Sequence[jax.Array],
    xs: Sequence[jax.Array],
    mask: jax.Array,
    k: int,
    *,
    num_rff: int,
    kw: float,
    max_rows: int,
    power_iters: int,
    oversample: int,
    block_sizes: Sequence[Sequence[int] | None] | None = None,
    block_rows: int = BLOCK_ROWS,
) -> list[FeatureMap]:
    """`fit_feature_map` of each input in ``xs`` (the same rows and mask, the same k), compiled once.

    The inputs are zero-padded to the widest and the fits run one after the
    other under ``lax.map``, so the program holds one copy of the fit, not
    one per map. Each map's random draws are those `fit_feature_map` makes
    for it alone and zero columns change no distance or product, so each
    map equals its own `fit_feature_map` within float32 rounding.

    Args:
      keys: one PRNG key per input.
      xs: [M, d_i] raw inputs.
      mask: [M] bool valid rows.
      k: output dimension K of every map.
      block_sizes: per input, None or the block sizes it is scaled by (`fit_feature_map`).
    Returns:
      One FeatureMap per input, V [d_i, num_rff], U [2*num_rff, k].
    """
    if len(keys) != len(xs) or not xs:
        raise ValueError(f"fit_feature_maps: {len(keys)} keys for {len(xs)} inputs")
    block_sizes = [None] * len(xs) if block_sizes is None else list(block_sizes)
    widths = [x.shape[1] for x in xs]
    width = max(widths)

    def pad(a, axis):  # zeros up to the widest input
        return jnp.pad(a, [(0, width - a.shape[axis]) if i == axis else (0, 0) for i in range(a.ndim)])

    per_map = []
    for key, x, sizes in zip(keys, xs, block_sizes):
        chex.assert_rank(x, 2)
        chex.assert_shape(mask, (x.shape[0],))
        k_bw, k_v, k_svd = jax.random.split(key, 3)
        x = x.astype(jnp.float32)
        d = x.shape[1]
        scale = block_scales(x, mask, sizes) if sizes is not None else jnp.ones((d,), jnp.float32)
        v = jax.random.normal(k_v, (d, num_rff), jnp.float32)
        per_map.append((k_bw, k_svd, pad(x, 1), pad(scale, 0), pad(v, 0)))
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *per_map)

    def fit_one(args):
        k_bw, k_svd, x, scale, v = args
        s = percentile_bandwidth(k_bw, x * scale, mask, kw, max_rows, block_rows)
        V = v / s * scale[:, None]
        U = randomized_basis(
            k_svd,
            (x, mask),
            k,
            power_iters,
            oversample,
            rows_fn=lambda xm: rff(V, xm[0]) * xm[1][:, None].astype(jnp.float32),
            block_rows=block_rows,
            num_rows=rows_in_use(mask),
        )
        return FeatureMap(V=V, U=U, bandwidth=s)

    if len(xs) == 1:
        fits = jax.tree.map(lambda a: a[None], fit_one(jax.tree.map(lambda a: a[0], stacked)))
    else:
        fits = jax.lax.map(fit_one, stacked)
    return [FeatureMap(V=fits.V[i, :d], U=fits.U[i], bandwidth=fits.bandwidth[i]) for i, d in enumerate(widths)]


# ----------------------------------------------------------------------------
# Windows over padded trajectories.


@document_fields
class Windows(NamedTuple):
    """Windows at t = L + w, w in [0, T - L - k) (docs/method.md#features), all [N, W, ...].

    Attributes:
      past: [N, W, L*(d_o+d_a)]: o_{t-L..t-1} then a_{t-L..t-1}.
      obs: [N, W, d_o]: o_t.
      act: [N, W, d_a]: a_t.
      fut_obs: [N, W, k*d_o]: o_{t..t+k-1}.
      fut_act: [N, W, k*d_a]: a_{t..t+k-1}.
      sfut_obs: [N, W, k*d_o]: o_{t+1..t+k}.
      sfut_act: [N, W, k*d_a]: a_{t+1..t+k}.
      mask: [N, W] bool: L <= t < len - k.
    """

    past: jax.Array
    obs: jax.Array
    act: jax.Array
    fut_obs: jax.Array
    fut_act: jax.Array
    sfut_obs: jax.Array
    sfut_act: jax.Array
    mask: jax.Array


def extract_windows(obs: jax.Array, act: jax.Array, lengths: jax.Array, past_len: int, fut_len: int) -> Windows:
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
    return Windows(
        past=past,
        obs=obs[:, t],
        act=act[:, t],
        fut_obs=take(obs, fut_idx),
        fut_act=take(act, fut_idx),
        sfut_obs=take(obs, fut_idx + 1),
        sfut_act=take(act, fut_idx + 1),
        mask=mask,
    )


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
