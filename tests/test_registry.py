"""Every public metric under jit, vmap, grad and float64 (gqjax.registry).

One jitted program per metric computes the vmapped values and the vmapped
gradients, so each metric costs two compilations (the plain call and that
program).  Gradients are checked for finiteness and against a central finite
difference along a random direction.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gqjax
from gqjax import registry

from helpers import sphere_grasps

SPECS = registry.metrics()
# cone=8 at one grasp: the plain ferrari_canny call shares its program with
# the property tests.
MODEL = gqjax.GraspModel(friction=0.6, cone=8, norm="l1")
B, M = 3, 4


def _inputs():
    rng = np.random.default_rng(7)
    p, n = sphere_grasps(rng, B, M)
    # Tilt the normals a little so that gradients in points and normals differ.
    n = n + 0.1 * rng.normal(size=n.shape)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return jnp.asarray(p), jnp.asarray(n)


def _single(name, spec):
    """A function (p (M,3), n (M,3)) -> scalar for one grasp, and the extra args."""
    rng = np.random.default_rng(3)
    extra = {}
    if spec.needs == "task_vertices":
        # A small polytope task set around the origin.
        extra["task_vertices"] = jnp.asarray(0.05 * np.concatenate(
            [np.eye(6), -np.eye(6), rng.normal(size=(8, 6))]))
    elif spec.needs == "A":
        extra["A"] = jnp.eye(6) * 4.0

    def value(out):
        return out.value if spec.returns_quality else out

    if spec.inputs == "contacts":
        def f(p, n):
            return value(spec.fn(p, n, MODEL, **extra))
    elif spec.inputs == "points":
        def f(p, n):
            return value(spec.fn(p + 0.0 * n))
    elif spec.inputs == "points_model":
        def f(p, n):
            return value(spec.fn(p + 0.0 * n, MODEL))
    elif spec.inputs == "wrenches":
        def f(p, n):
            return value(spec.fn(gqjax.contact_wrench_sets(p, n, MODEL).reshape(-1, 6)))
    elif spec.inputs == "sets":
        lin = MODEL.replace(norm="linf", cone=4)

        def f(p, n):
            return value(spec.fn(gqjax.contact_wrench_sets(p[:3], n[:3], lin)))
    else:
        raise AssertionError(f"registry entry {name} has unknown inputs {spec.inputs!r}")
    return f


def test_registry_lists_the_public_metrics():
    exported = {name for name in gqjax.__all__
                if name.endswith(("_quality", "ferrari_canny")) and name != "robust_quality"}
    assert exported <= set(SPECS), exported - set(SPECS)


@pytest.mark.parametrize("name", sorted(SPECS))
def test_jit_vmap_grad_float64(name):
    spec = SPECS[name]
    f = _single(name, spec)
    P, N = _inputs()
    plain = jnp.stack([f(P[i], N[i]) for i in range(B)])
    assert plain.dtype == jnp.float64

    # value_and_grad: one copy of the solver in the program, not two.
    @jax.jit
    def program(P, N):
        vals, (gp, gn) = jax.vmap(jax.value_and_grad(f, argnums=(0, 1)))(P, N)
        return vals, gp, gn

    vals, gp, gn = program(P, N)
    assert vals.dtype == jnp.float64 and gp.dtype == jnp.float64
    np.testing.assert_allclose(np.asarray(vals), np.asarray(plain), rtol=1e-9, atol=1e-12)
    assert np.all(np.isfinite(np.asarray(gp))) and np.all(np.isfinite(np.asarray(gn)))
    # Central finite difference along a random point displacement.
    rng = np.random.default_rng(11)
    d = jnp.asarray(rng.normal(size=P.shape[1:]))
    h = 1e-6
    i = 0
    fd = (f(P[i] + h * d, N[i]) - f(P[i] - h * d, N[i])) / (2 * h)
    an = jnp.sum(gp[i] * d)
    scale = max(abs(float(fd)), abs(float(an)), 1e-3)
    assert abs(float(fd) - float(an)) <= 1e-4 * scale, (name, float(fd), float(an))
