"""Tiny fixed-size linear algebra for the engine's 6-D simplices.

The engine works on 6-D simplices: at most 7 points, 6 edge vectors.  Batched
``jnp.linalg`` calls on such sizes become one cuSOLVER/LAPACK call per step
and break XLA's fusion of the surrounding elementwise work; modified
Gram-Schmidt (with one re-orthogonalisation pass, "twice is enough") stays
inside the fused kernels and is accurate to a few ulps times the condition
number, which Gram-matrix normal equations would square.

The column loops are unrolled on accelerators, where a rolled loop inside the
solver's step would launch kernels per column.  On CPU they stay rolled
(``lax.fori_loop``): the arithmetic is the same (equal values in
tests/test_linalg_small.py and benchmarks/bench_loop_form.py), and XLA's
CPU compile of the solver is 11-18% shorter while its CPU run time is ~12%
longer (benchmarks/results/loop_form.json: 64 sphere grasps, m=4, L1 k=8
and exact L1, on the 2-core dev box).  CPU is where the tests run, and compile
dominates there; ``unroll`` overrides the choice.
"""

from __future__ import annotations

from typing import Optional

import jax
import jax.numpy as jnp


# Small contractions go through these helpers (multiply + reduce over the
# minor axis) rather than ``@``: XLA lowers small batched dot_generals to
# library GEMM calls (cuBLAS launches on GPU that break the surrounding
# fusion), while multiply-reduce stays inside fused elementwise kernels.
def sum_last(x: jax.Array) -> jax.Array:
    """Sum over the last axis."""
    return jnp.sum(x, axis=-1)


def dot(a: jax.Array, b: jax.Array) -> jax.Array:
    """``sum(a * b)`` over the last axis (broadcasting)."""
    return jnp.sum(a * b, axis=-1)


def matvec(m: jax.Array, v: jax.Array) -> jax.Array:
    """``m @ v`` for (..., K, d) by (..., d)."""
    return jnp.sum(m * v[..., None, :], axis=-1)


def vecmat(c: jax.Array, m: jax.Array) -> jax.Array:
    """``c @ m`` for (..., K) by (..., K, d)."""
    return jnp.sum(c[..., :, None] * m, axis=-2)


def _loop(n: int, body, init, unroll: Optional[bool]):
    """``fori_loop(0, n, body, init)``, unrolled on accelerators (see module doc)."""
    def unrolled(carry):
        for i in range(n):
            carry = body(i, carry)
        return carry

    def rolled(carry):
        return jax.lax.fori_loop(0, n, body, carry)

    if unroll is None:
        # Chosen at trace time from the default backend rather than with
        # ``lax.platform_dependent``: that traces and vmaps both forms (the
        # unrolled one was a third of the solver's jaxpr) only to drop one
        # at lowering.  A program placed on a non-default device gets the
        # default device's form, which is equally correct.
        unroll = jax.default_backend() != "cpu"
    return unrolled(init) if unroll else rolled(init)


def masked_gram_schmidt(cols: jax.Array, mask: jax.Array, tiny: jax.Array,
                        unroll: Optional[bool] = None):
    """Orthonormalise the masked columns, in order.

    Args:
      cols: (K, d) vectors (rows here, "columns" in the maths).
      mask: (K,) bool; unmasked rows give zero basis vectors.
      tiny: scalar; a row whose residual norm is below it counts as dependent.
      unroll: unroll the column loop (default: on accelerators, not on CPU).
    Returns:
      ``(q, r, ok)``: (K, d) orthonormal rows (zero where unused or
      dependent), (K, K) upper-triangular ``r`` with ``cols[j] = sum_i r[i, j]
      q[i]`` for used rows, and (K,) bool rows that were independent.
    """
    k_max = cols.shape[0]

    def column(j, carry):
        q, r, ok = carry
        v = cols[j]
        coef = jnp.zeros((k_max,), cols.dtype)
        for _ in range(2):
            c = matvec(q, v)  # (K,)
            v = v - vecmat(c, q)
            coef = coef + c
        nv = jnp.sqrt(dot(v, v))
        good = mask[j] & (nv > tiny)
        qj = jnp.where(good, v / jnp.where(good, nv, 1.0), 0.0)
        q = q.at[j].set(qj)
        col = jnp.where(mask[j], coef.at[j].set(jnp.where(good, nv, 0.0)), 0.0)
        r = r.at[:, j].set(col)
        ok = ok.at[j].set(good)
        return q, r, ok

    init = (jnp.zeros_like(cols), jnp.zeros((k_max, k_max), cols.dtype),
            jnp.zeros((k_max,), bool))
    return _loop(k_max, column, init, unroll)


def back_substitute(r: jax.Array, b: jax.Array, ok: jax.Array,
                    unroll: Optional[bool] = None) -> jax.Array:
    """Solve ``r x = b`` for upper-triangular ``r``, rows outside ``ok`` set to 0.

    ``unroll`` as in :func:`masked_gram_schmidt`.
    """
    k_max = r.shape[0]

    def row(i, x):
        j = k_max - 1 - i
        s = b[j] - dot(r[j], x)
        d = r[j, j]
        return x.at[j].set(jnp.where(ok[j], s / jnp.where(ok[j], d, 1.0), 0.0))

    return _loop(k_max, row, jnp.zeros_like(b), unroll)


def affine_min_norm(points: jax.Array, mask: jax.Array, tiny: jax.Array):
    """Minimum-norm point of the affine hull of the masked points.

    Args:
      points: (K, d) points; mask: (K,) bool, at least one True.
      tiny: dependence threshold on edge lengths.
    Returns:
      ``(y, alpha, independent)``: the (d,) min-norm point of the affine hull,
      its (K,) affine coefficients (sum 1, zero off the mask), and whether the
      masked points were affinely independent.
    """
    base = jnp.argmax(mask)
    pb = points[base]
    emask = mask.at[base].set(False)
    edges = points - pb
    q, r, ok = masked_gram_schmidt(edges, emask, tiny)
    beta = back_substitute(r, -matvec(q, pb), ok)
    beta = jnp.where(emask, beta, 0.0)
    # One step of iterative refinement on the optimality condition E^T y = 0.
    # y is tiny next to the points when the origin is close, so computing it
    # as pb - Q Q^T pb cancels; re-forming it as an affine combination and
    # correcting beta removes the error that cond(R) amplified.
    y = pb + vecmat(beta, edges)
    beta = beta + jnp.where(emask, back_substitute(r, -matvec(q, y), ok), 0.0)
    alpha = beta.at[base].set(1.0 - sum_last(beta))
    y = vecmat(alpha, points)
    independent = jnp.all(ok | ~emask)
    return y, alpha, independent


def facet_normal(verts: jax.Array, interior: jax.Array, tiny: jax.Array):
    """Outward unit normal and offset of the hyperplane through d points in R^d.

    Args:
      verts: (d, d) the facet's vertices.
      interior: (d,) a point strictly inside the polytope (orients the normal).
      tiny: threshold under which the facet counts as degenerate.
    Returns:
      ``(normal, offset, ok)``: unit (d,) normal pointing away from
      ``interior``, the offset ``normal . v`` (signed distance of the origin's
      side: positive when the origin is on the inner side), and whether the
      facet was non-degenerate.
    """
    d = verts.shape[0]
    edges = verts[1:] - verts[0]
    q, _, ok = masked_gram_schmidt(edges, jnp.ones((d - 1,), bool), tiny)
    v = verts[0] - interior
    for _ in range(2):
        v = v - vecmat(matvec(q, v), q)
    nv = jnp.sqrt(dot(v, v))
    good = jnp.all(ok) & (nv > tiny)
    n = jnp.where(good, v / jnp.where(good, nv, 1.0), 0.0)
    offset = sum_last(matvec(verts, n)) / d
    return n, offset, good


def barycentric(verts: jax.Array, point: jax.Array, tiny: jax.Array) -> jax.Array:
    """Affine coordinates of ``point`` in the affine hull of ``verts`` (K, d)."""
    k = verts.shape[0]
    base = verts[0]
    edges = (verts - base).at[0].set(0.0)
    emask = jnp.arange(k) > 0
    q, r, ok = masked_gram_schmidt(edges, emask, tiny)
    beta = back_substitute(r, matvec(q, point - base), ok)
    beta = jnp.where(emask, beta, 0.0)
    return beta.at[0].set(1.0 - sum_last(beta))


vmap_facet_normal = jax.vmap(facet_normal, in_axes=(0, None, None))

