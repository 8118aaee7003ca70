"""gqjax.linalg_small: the 6-D simplex algebra, in both loop forms.

CPU programs use the rolled column loops and accelerators the unrolled ones
(see the module docstring), so both forms are checked here against numpy.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gqjax import linalg_small

TINY = 1e-12


def _cases(seed, count=32, k=7, d=6):
    rng = np.random.default_rng(seed)
    cols = rng.normal(size=(count, k, d))
    mask = rng.random((count, k)) < 0.8
    # Dependent columns: a copy of an earlier one, and a combination of two.
    cols[0, 3] = cols[0, 1]
    cols[1, 4] = 0.5 * cols[1, 0] - 2.0 * cols[1, 2]
    mask[:2] = True
    return cols, mask


@pytest.mark.parametrize("unroll", [True, False])
def test_gram_schmidt_reconstructs_and_flags_dependent_columns(unroll):
    cols, mask = _cases(0)
    q, r, ok = jax.jit(jax.vmap(
        lambda c, m: linalg_small.masked_gram_schmidt(c, m, TINY, unroll=unroll)))(cols, mask)
    q, r, ok = map(np.asarray, (q, r, ok))
    assert not ok[0, 3] and not ok[1, 4]
    for i in range(len(cols)):
        used = mask[i]
        # cols[j] = sum_i r[i, j] q[i] for every used column
        np.testing.assert_allclose((r[i].T @ q[i])[used], cols[i][used], atol=1e-12)
        good = q[i][ok[i]]
        np.testing.assert_allclose(good @ good.T, np.eye(len(good)), atol=1e-13)
        assert np.all(q[i][~ok[i]] == 0)
        # the rank numpy sees
        assert ok[i].sum() == np.linalg.matrix_rank(cols[i][used])


def test_rolled_and_unrolled_forms_agree():
    cols, mask = _cases(1)
    b = np.random.default_rng(2).normal(size=(len(cols), 7))

    def solve(c, m, rhs, unroll):
        q, r, ok = linalg_small.masked_gram_schmidt(c, m, TINY, unroll=unroll)
        return q, r, ok, linalg_small.back_substitute(r, rhs, ok, unroll=unroll)

    outs = [jax.jit(jax.vmap(lambda c, m, rhs, u=u: solve(c, m, rhs, u)))(cols, mask, b)
            for u in (True, False)]
    for x, y in zip(*outs):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=1e-13)
    # and the default (platform-chosen) form is one of them
    default = jax.jit(jax.vmap(lambda c, m, rhs: solve(c, m, rhs, None)))(cols, mask, b)
    for x, y in zip(default, outs[1]):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=1e-13)


@pytest.mark.parametrize("unroll", [True, False])
def test_back_substitute_solves_the_independent_rows(unroll):
    rng = np.random.default_rng(3)
    r = np.triu(rng.normal(size=(6, 6))) + 3 * np.eye(6)
    x = rng.normal(size=6)
    ok = np.ones(6, bool)
    got = linalg_small.back_substitute(jnp.asarray(r), jnp.asarray(r @ x), jnp.asarray(ok),
                                       unroll=unroll)
    np.testing.assert_allclose(np.asarray(got), x, rtol=1e-12)
    ok[2] = False
    got = np.asarray(linalg_small.back_substitute(jnp.asarray(r), jnp.asarray(r @ x),
                                                  jnp.asarray(ok), unroll=unroll))
    assert got[2] == 0.0 and np.all(np.isfinite(got))


def test_affine_min_norm_matches_least_squares():
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(7, 6)) + 2.0
    mask = np.array([True, True, True, False, True, False, False])
    y, alpha, independent = linalg_small.affine_min_norm(jnp.asarray(pts), jnp.asarray(mask),
                                                         TINY)
    P = pts[mask]
    # min |P^T a| s.t. sum a = 1, by the KKT system
    n = len(P)
    kkt = np.block([[P @ P.T, np.ones((n, 1))], [np.ones((1, n)), np.zeros((1, 1))]])
    sol = np.linalg.solve(kkt, np.r_[np.zeros(n), 1.0])
    np.testing.assert_allclose(np.asarray(y), P.T @ sol[:n], atol=1e-12)
    np.testing.assert_allclose(np.asarray(alpha)[mask], sol[:n], atol=1e-10)
    assert bool(independent) and np.all(np.asarray(alpha)[~mask] == 0)


def test_facet_normal_is_unit_outward_and_orthogonal_to_the_facet():
    rng = np.random.default_rng(5)
    verts = rng.normal(size=(6, 6))
    interior = verts.mean(axis=0) - 0.5 * rng.normal(size=6)
    n, offset, ok = linalg_small.facet_normal(jnp.asarray(verts), jnp.asarray(interior), TINY)
    n = np.asarray(n)
    assert bool(ok)
    np.testing.assert_allclose(np.linalg.norm(n), 1.0, rtol=1e-14)
    np.testing.assert_allclose((verts[1:] - verts[0]) @ n, 0.0, atol=1e-12)
    assert n @ (verts[0] - interior) > 0
    np.testing.assert_allclose(float(offset), verts[0] @ n, rtol=1e-12)
    # a flat facet (repeated vertex) is flagged
    verts[3] = verts[2]
    assert not bool(linalg_small.facet_normal(jnp.asarray(verts), jnp.asarray(interior), TINY)[2])
