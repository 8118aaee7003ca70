"""Closed-form support functions against brute-force maxima over sampled sets."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gqjax
from gqjax.wrench import support
from gqjax.wrench import cones as wrench

from helpers import sphere_grasps


def _sampled_contact_sets(p, n, model, samples=4000, rng=None):
    """Dense samples of each contact's force set D_i (normal force 1), as wrenches."""
    rng = rng or np.random.default_rng(0)
    E = np.asarray(wrench.contact_basis(jnp.asarray(p), jnp.asarray(n), model))  # (m, 4, 6)
    # Points on the rim (the support is attained there) plus interior points.
    a = rng.uniform(0, 2 * np.pi, samples)
    rad = np.sqrt(rng.uniform(0, 1, samples))
    rad[: samples // 2] = 1.0
    if model.soft_finger is None:
        c = np.stack([np.ones(samples), rad * np.cos(a), rad * np.sin(a), np.zeros(samples)], 1)
    else:
        v = rng.normal(size=(samples, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        v *= rad[:, None]
        c = np.concatenate([np.ones((samples, 1)), v], axis=1)
    return np.einsum("sr,mrd->msd", c, E)  # (m, samples, 6)


@pytest.mark.parametrize("norm", ["l1", "linf", "linf0"])
@pytest.mark.parametrize("soft", [None, 0.02])
def test_exact_support_matches_brute_force(norm, soft):
    rng = np.random.default_rng(1)
    p, n = sphere_grasps(rng, 1, 3, radius=0.1)
    p, n = p[0], n[0]
    model = gqjax.GraspModel(friction=0.6, cone="exact", norm=norm, soft_finger=soft,
                             torque_scale=10.0)
    E = wrench.contact_basis(jnp.asarray(p), jnp.asarray(n), model)
    orc = support.ContactOracle(E, None, jnp.ones(3, bool), norm)
    pts = _sampled_contact_sets(p, n, model, samples=4000 if soft is None else 40000, rng=rng)
    for _ in range(20):
        u = rng.normal(size=6)
        u /= np.linalg.norm(u)
        h, point, label = orc.support(jnp.asarray(u))
        per = (pts @ u).max(axis=1)  # (m,)
        brute = {"l1": per.max(), "linf": per.sum(), "linf0": np.maximum(per, 0).sum()}[norm]
        # Sampling only approaches the maximum from below.
        assert brute <= float(h) + 1e-12
        assert float(h) - brute <= 2e-3 * np.abs(pts).max()
        # The returned point attains h and is rebuilt from its label.
        np.testing.assert_allclose(float(jnp.dot(point, u)), float(h), atol=1e-12)
        np.testing.assert_allclose(np.asarray(orc.point(label)), np.asarray(point), atol=1e-12)


@pytest.mark.parametrize("norm", ["l1", "linf", "linf0"])
def test_pyramid_support_is_max_over_primitive_wrenches(norm):
    rng = np.random.default_rng(2)
    p, n = sphere_grasps(rng, 1, 4)
    model = gqjax.GraspModel(friction=0.4, cone=7, norm=norm)
    W = np.asarray(gqjax.contact_wrench_sets(p[0], n[0], model))  # (4, 7, 6)
    E = wrench.contact_basis(jnp.asarray(p[0]), jnp.asarray(n[0]), model)
    orc = support.ContactOracle(E, wrench.rim_coefficients(model, E.dtype), jnp.ones(4, bool),
                                norm)
    for _ in range(20):
        u = rng.normal(size=6)
        per = (W @ u).max(axis=1)
        want = {"l1": per.max(), "linf": per.sum(), "linf0": np.maximum(per, 0).sum()}[norm]
        np.testing.assert_allclose(float(orc.support(jnp.asarray(u))[0]), want, rtol=1e-13)


def test_point_set_and_minkowski_oracles():
    rng = np.random.default_rng(3)
    W = rng.normal(size=(3, 5, 6))
    mask = np.ones((3, 5), bool)
    mask[1, 3:] = False
    mk = support.MinkowskiOracle(jnp.asarray(W), jnp.asarray(mask))
    ps = support.PointSetOracle(jnp.asarray(W.reshape(-1, 6)), jnp.asarray(mask.reshape(-1)))
    for _ in range(10):
        u = rng.normal(size=6)
        s = W @ u
        s[~mask] = -np.inf
        np.testing.assert_allclose(float(mk.support(jnp.asarray(u))[0]), s.max(axis=1).sum())
        np.testing.assert_allclose(float(ps.support(jnp.asarray(u))[0]), s.max())


def test_masked_contacts_contribute_nothing():
    rng = np.random.default_rng(4)
    p, n = sphere_grasps(rng, 1, 4)
    for norm in ("l1", "linf", "linf0"):
        model = gqjax.GraspModel(friction=0.5, norm=norm)
        E = wrench.contact_basis(jnp.asarray(p[0]), jnp.asarray(n[0]), model)
        mask = jnp.array([True, True, False, True])
        full = support.ContactOracle(E[jnp.array([0, 1, 3])], None, jnp.ones(3, bool), norm)
        masked = support.ContactOracle(E, None, mask, norm)
        u = jnp.asarray(rng.normal(size=6))
        np.testing.assert_allclose(float(masked.support(u)[0]), float(full.support(u)[0]),
                                   rtol=1e-13)


def test_safe_norm_has_finite_gradient_at_zero():
    g = jax.grad(lambda x: support.safe_norm(x))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(g)))
