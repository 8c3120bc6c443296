"""Small SPD solves, in plain JAX except one unbatched LAPACK path.

Why plain JAX: on a 2-core CPU, jaxlib 0.10.2's batched LAPACK triangular
solve (the path `vmap(cho_solve)` takes) deadlocks in its thread pool when two
such custom calls run concurrently (seen in `fit`, gdb: two threads waiting in
TriMatrixEquationSolver). A Cholesky written with lax loops batches under
vmap as ordinary dense ops and cannot deadlock. `spd_solve_lapack` calls
LAPACK only on one matrix at a time (never batched: under ``vmap`` it takes the
sweep below), as the per-seed 2SR fit already does on every CPU device.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


def spd_solve(g: jax.Array, rhs: jax.Array, unroll: bool | int = False) -> jax.Array:
    """Solve g x = rhs for symmetric positive-definite g by Cholesky.

    Differentiable by its own VJP (``jax.custom_vjp``; reverse mode only):
    with x = g^{-1} rhs, rhs_bar = g^{-1} x_bar (two triangular solves with the
    factor already computed) and g_bar = -rhs_bar x^T, instead of the
    derivative of every step of the factorization loop. For symmetric
    perturbations of g (g = C^T C + lam I in the filter, the 2SR's normal
    matrices) this is the derivative of the solve; refinement's BPTT is
    mostly these backward passes.

    Args:
      g: [n, n] SPD.
      rhs: [n] or [n, m].
      unroll: how many iterations of each column loop to unroll (``fori_loop``'s
        ``unroll``): False = 1, True = all of them, or an int.
    Returns:
      x with rhs's shape.
    """
    return _solve_with(_spd_solve, g, rhs, unroll)


def spd_solve_sweep(g: jax.Array, rhs: jax.Array, unroll: bool | int = False) -> jax.Array:
    """`spd_solve` by the inverse of g from the sweep operator (Gauss-Jordan without pivoting).

    n sequential rank-1 updates of g (a pivot on each diagonal entry, positive
    for SPD g as in Cholesky) give g^{-1}; x = g^{-1} rhs. Its VJP needs no
    loop: rhs_bar = g^{-1} x_bar, g_bar = -rhs_bar x^T. Fewer operations in
    sequence than `spd_solve` (n loop steps in all, against 3n forward and 2n
    backward), which is what bounds the filter's small solves on the CPU; the
    same solution up to rounding (tested against `spd_solve`).

    Args / Returns: as `spd_solve`.
    """
    return _solve_with(_spd_solve_inv, g, rhs, unroll)


def spd_solve_lapack(g: jax.Array, rhs: jax.Array, unroll: bool | int = False, batched: str = "sweep") -> jax.Array:
    """`spd_solve_sweep` with g^{-1} from LAPACK on the CPU, one matrix at a time.

    g^{-1} = L^{-T} L^{-1} from LAPACK's Cholesky factor L (``potrf``) and one
    triangular solve (``trsm``): two calls instead of n loop steps, faster on
    a 2-core CPU at n = 20 (benchmarks/RESULTS.md, "Refinement variants"). The same VJP as
    `spd_solve_sweep` (no loop). Never a batched LAPACK call: under ``vmap``
    (``jax.custom_batching.custom_vmap``) g^{-1} comes from the sweep
    (``batched="sweep"``, the same maths) or from LAPACK matrix by matrix in a
    ``lax.map`` over the batch (``batched="map"``); on other platforms
    (``lax.platform_dependent``) always from the sweep.

    Args / Returns: as `spd_solve` (``unroll``: the sweep's, where it is used).
    """
    if batched not in ("sweep", "map"):
        raise ValueError(f"batched must be 'sweep' or 'map', got {batched!r}")
    return _solve_with(lambda g, b, un: _spd_solve_lapack(g, b, un, batched), g, rhs, unroll)


def spd_solve_augmented(a: jax.Array, block: int = 4) -> jax.Array:
    """x with g x = rhs for SPD g, from the augmented matrix a = [g | rhs] [n, n + m]: -> [n, m].

    Gauss-Jordan elimination without pivoting (the pivots of an SPD matrix are
    positive, as in Cholesky's), ``block`` rows at a time, every step unrolled: each
    block is eliminated within its rows, then from the others by one elementwise
    update. No dot and no loop, for the filter's small solves inside a training scan,
    where the count of operations, not their arithmetic, sets the time
    (benchmarks/RESULTS.md, "Filter roofline"). Differentiable by JAX's rules.
    """
    n = a.shape[0]
    for j in range(0, n, block):
        rows = a[j : j + block]
        for i in range(rows.shape[0]):
            piv = rows[i] / rows[i, j + i]
            rows = (rows - rows[:, j + i : j + i + 1] * piv[None, :]).at[i].set(piv)
        update = sum(a[:, j + i : j + i + 1] * rows[i][None, :] for i in range(rows.shape[0]))
        a = (a - update).at[j : j + block].set(rows)
    return a[:, n:]


def _solve_with(solve, g, rhs, unroll):
    n = g.shape[0]
    un = n if unroll is True else 1 if unroll is False else max(1, min(int(unroll), n))
    vec = rhs.ndim == 1
    x = solve(g, rhs[:, None] if vec else rhs, un)
    return x[:, 0] if vec else x


def _cholesky(g: jax.Array, un: int) -> jax.Array:
    n = g.shape[0]
    idx = jnp.arange(n)

    def chol_col(j, lmat):
        v = g[:, j] - lmat @ lmat[j, :]  # columns >= j of lmat are still zero
        d = jnp.sqrt(v[j])
        col = jnp.where(idx > j, v / d, jnp.where(idx == j, d, 0.0))
        return lmat.at[:, j].set(col)

    return jax.lax.fori_loop(0, n, chol_col, jnp.zeros_like(g), unroll=un)


def _cho_solve(lmat: jax.Array, b: jax.Array, un: int) -> jax.Array:
    """(L L^T)^{-1} b, b [n, m], by forward then backward substitution."""
    n = lmat.shape[0]
    diag = jnp.diagonal(lmat)

    def fwd(i, y):
        yi = (b[i] - lmat[i, :] @ y) / diag[i]
        return y.at[i].set(yi)

    y = jax.lax.fori_loop(0, n, fwd, jnp.zeros_like(b), unroll=un)

    def bwd(k, x):
        i = n - 1 - k
        xi = (y[i] - lmat[:, i] @ x) / diag[i]
        return x.at[i].set(xi)

    return jax.lax.fori_loop(0, n, bwd, jnp.zeros_like(b), unroll=un)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def _spd_solve(g: jax.Array, b: jax.Array, un: int) -> jax.Array:
    return _cho_solve(_cholesky(g, un), b, un)


def _spd_solve_fwd(g, b, un):
    lmat = _cholesky(g, un)
    x = _cho_solve(lmat, b, un)
    return x, (lmat, x)


def _spd_solve_bwd(un, res, x_bar):
    lmat, x = res
    b_bar = _cho_solve(lmat, x_bar, un)
    return -b_bar @ x.T, b_bar


_spd_solve.defvjp(_spd_solve_fwd, _spd_solve_bwd)


def _sweep_inverse(g: jax.Array, un: int) -> jax.Array:
    """g^{-1} for SPD g: the sweep operator on every index (each sweep keeps the matrix symmetric)."""
    n = g.shape[0]
    idx = jnp.arange(n)

    def sweep(k, a):
        col = a[:, k]
        d = col[k]
        cd = col / d
        a = a - jnp.outer(col, cd)
        a = jnp.where(idx[:, None] == k, cd[None, :], a)
        a = jnp.where(idx[None, :] == k, cd[:, None], a)
        return a.at[k, k].set(-1.0 / d)

    return -jax.lax.fori_loop(0, n, sweep, g, unroll=un)  # sweeping every index gives -g^{-1}


@functools.partial(jax.custom_vjp, nondiff_argnums=(2,))
def _spd_solve_inv(g: jax.Array, b: jax.Array, un: int) -> jax.Array:
    return _sweep_inverse(g, un) @ b


def _spd_solve_inv_fwd(g, b, un):
    g_inv = _sweep_inverse(g, un)
    x = g_inv @ b
    return x, (g_inv, x)


def _spd_solve_inv_bwd(un, res, x_bar):
    g_inv, x = res
    b_bar = g_inv @ x_bar  # g symmetric
    return -b_bar @ x.T, b_bar


_spd_solve_inv.defvjp(_spd_solve_inv_fwd, _spd_solve_inv_bwd)


def _lapack_inverse(g: jax.Array) -> jax.Array:
    lmat = jax.lax.linalg.cholesky(g, symmetrize_input=False)  # g symmetric: its lower triangle
    eye = jnp.eye(g.shape[0], dtype=g.dtype)
    linv = jax.lax.linalg.triangular_solve(lmat, eye, left_side=True, lower=True)
    return linv.T @ linv


@functools.lru_cache(maxsize=None)
def _unbatched_inverse(un: int, batched: str):
    """g -> g^{-1}: LAPACK on the CPU for one matrix, else the sweep; under vmap by `batched`."""
    sweep = lambda g: _sweep_inverse(g, un)

    @jax.custom_batching.custom_vmap
    def inverse(g):
        return jax.lax.platform_dependent(g, cpu=_lapack_inverse, default=sweep)

    @inverse.def_vmap
    def _batched(axis_size, in_batched, g):
        del axis_size
        if not in_batched[0]:
            return inverse(g), False
        if batched == "map":  # each matrix through `inverse` again: an outer vmap maps too
            mapped = lambda gs: jax.lax.map(inverse, gs)
            return jax.lax.platform_dependent(g, cpu=mapped, default=jax.vmap(sweep)), True
        return jax.vmap(sweep)(g), True

    return inverse


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def _spd_solve_lapack(g: jax.Array, b: jax.Array, un: int, batched: str) -> jax.Array:
    return _unbatched_inverse(un, batched)(g) @ b


def _spd_solve_lapack_fwd(g, b, un, batched):
    g_inv = _unbatched_inverse(un, batched)(g)
    x = g_inv @ b
    return x, (g_inv, x)


def _spd_solve_lapack_bwd(un, batched, res, x_bar):
    del batched
    return _spd_solve_inv_bwd(un, res, x_bar)


_spd_solve_lapack.defvjp(_spd_solve_lapack_fwd, _spd_solve_lapack_bwd)
