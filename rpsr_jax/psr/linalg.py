"""Small SPD solves in plain JAX (no LAPACK custom calls).

Why: on this 2-core CPU, jaxlib 0.10.2's batched LAPACK triangular solve
(the path `vmap(cho_solve)` takes) deadlocks in its thread pool when two such
custom calls run concurrently (seen in `fit`, gdb: two threads waiting in
TriMatrixEquationSolver). A Cholesky written with lax loops batches under
vmap as ordinary dense ops and cannot deadlock.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def spd_solve(g: jax.Array, rhs: jax.Array, unroll: bool | int = False) -> jax.Array:
    """Solve g x = rhs for symmetric positive-definite g by Cholesky.

    Args:
      g: [n, n] SPD.
      rhs: [n] or [n, m].
      unroll: how many iterations of each column loop to unroll (``fori_loop``'s
        ``unroll``): False = 1, True = all of them, or an int.
    Returns:
      x with rhs's shape.
    """
    n = g.shape[0]
    vec = rhs.ndim == 1
    b = rhs[:, None] if vec else rhs
    idx = jnp.arange(n)
    un = n if unroll is True else 1 if unroll is False else max(1, min(int(unroll), n))

    def chol_col(j, lmat):
        v = g[:, j] - lmat @ lmat[j, :]  # columns >= j of lmat are still zero
        d = jnp.sqrt(v[j])
        col = jnp.where(idx > j, v / d, jnp.where(idx == j, d, 0.0))
        return lmat.at[:, j].set(col)

    lmat = jax.lax.fori_loop(0, n, chol_col, jnp.zeros_like(g), unroll=un)
    diag = jnp.diagonal(lmat)

    def fwd(i, y):
        yi = (b[i] - lmat[i, :] @ y) / diag[i]
        return y.at[i].set(yi)

    y = jax.lax.fori_loop(0, n, fwd, jnp.zeros_like(b), unroll=un)

    def bwd(k, x):
        i = n - 1 - k
        xi = (y[i] - lmat[:, i] @ x) / diag[i]
        return x.at[i].set(xi)

    x = jax.lax.fori_loop(0, n, bwd, jnp.zeros_like(b), unroll=un)
    return x[:, 0] if vec else x
