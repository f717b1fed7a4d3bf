"""The small dense solves of the RBF fits, in plain JAX."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _gauss_jordan(a: jax.Array, b: jax.Array) -> jax.Array:
    """x with a x = b, by Gauss–Jordan elimination with partial pivoting.

    The rows are not swapped: each step picks the largest entry of its column among the rows not
    yet used, scales that row to a unit pivot and clears the column everywhere else; the rows are
    put in order once at the end.
    """
    n = a.shape[0]
    rows = jnp.arange(n)

    def step(i, carry):
        m, free, order = carry
        column = m[:, i]
        pivot = jnp.argmax(jnp.where(free, jnp.abs(column), -1.0))
        row = m[pivot] / m[pivot, i]
        chosen = rows == pivot
        m = jnp.where(chosen[:, None], row[None, :], m - column[:, None] * row[None, :])
        return m, free & ~chosen, order.at[i].set(pivot.astype(rows.dtype))

    start = (jnp.concatenate([a, b], axis=1), jnp.ones(n, bool), jnp.zeros_like(rows))
    m, _, order = jax.lax.fori_loop(0, n, step, start)
    return m[order, n:]


def linear_solve(a: jax.Array, b: jax.Array) -> jax.Array:
    """`jnp.linalg.solve(a, b)` for the kernel systems of the warps (about 50 unknowns), without
    LAPACK.

    Workaround: XLA's CPU LAPACK solve, vmapped, never finishes when the same program runs from
    two threads at once (every XLA worker idle). No upstream report is known to us. It can go
    when `tests/test_warp.py::test_batches_from_two_threads_at_once_finish` and
    `tests/test_render.py::test_one_synthesiser_shared_by_two_threads` pass with
    `jnp.linalg.solve` here. Differentiable through `custom_linear_solve`, as `jnp.linalg.solve`
    is: the gradient solves with aᵀ rather than unrolling the loop.
    """
    fixed = jax.lax.stop_gradient(a)
    return jax.lax.custom_linear_solve(
        lambda x: a @ x,
        b,
        solve=lambda _, rhs: _gauss_jordan(fixed, rhs),
        transpose_solve=lambda _, rhs: _gauss_jordan(fixed.T, rhs),
    )
