"""Every public metric under jit, vmap, grad and float64 (gqjax.metrics.registry).

One jitted program per metric computes the vmapped values and the vmapped
gradients.  The values of the hull-solver metrics are checked against the
exact C++ reference (``_reference_value``), those of the closed-form metrics
against plain per-grasp calls; so each solver metric compiles the solver once,
inside that program.  Gradients are checked for finiteness and against a
central finite difference along a random direction.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gqjax
from gqjax.baselines import reference
from gqjax.metrics import registry

from helpers import reference_quality, rel_err, sphere_grasps

SPECS = registry.metrics()
MODEL = gqjax.GraspModel(friction=0.6, cone=8, norm="l1")
B, M = 3, 4


def _inputs():
    # Seed 8: grasps 0 and 1 are force closure (Q1 = 0.26, 0.23), grasp 2 is
    # not (-0.10), so the task metrics' values are real Q_OWS / ellipsoid
    # values on two rows and their undefined-case convention on the third.
    rng = np.random.default_rng(8)
    p, n = sphere_grasps(rng, B, M)
    # Tilt the normals a little so that gradients in points and normals differ.
    n = n + 0.1 * rng.normal(size=n.shape)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return jnp.asarray(p), jnp.asarray(n)


def _extra(spec):
    """The metric's extra arguments."""
    rng = np.random.default_rng(3)
    if spec.needs == "task_vertices":
        # A small polytope task set around the origin.
        return {"task_vertices": jnp.asarray(0.05 * np.concatenate(
            [np.eye(6), -np.eye(6), rng.normal(size=(8, 6))]))}
    if spec.needs == "A":
        # h_E(u) = sqrt(u^T A u) = 2 |u|: the ball of radius 2.
        return {"A": jnp.eye(6) * 4.0}
    return {}


def _minkowski_model():
    """The model (L-inf, 4 edges) of the first three contacts' sets minkowski_quality gets."""
    return MODEL.replace(norm="linf", cone=4)


def _reference_value(name, p, n):
    """The exact C++ reference for one grasp of a hull-solver metric, else None."""
    if name == "minkowski_quality":
        return reference_quality(p[None, :3], n[None, :3], _minkowski_model())[0][0]
    if name == "ows_quality":
        w = np.asarray(gqjax.contact_wrench_sets(p, n, MODEL), np.float64).reshape(-1, 6)
        return reference.pqh_ows(w, np.asarray(_extra(SPECS[name])["task_vertices"])).value
    if name not in ("ferrari_canny", "point_set_quality", "ellipsoid_task_quality"):
        return None
    q1 = reference_quality(p[None], n[None], MODEL)[0][0]
    if name == "ellipsoid_task_quality":
        # max{r : r B(2) in W} = Q1 / 2 where the origin is inside W; the
        # signed Ferrari-Canny value where it is not (ows_quality's convention).
        return q1 / 2 if q1 > 0 else q1
    return q1


def _single(name, spec):
    """A function (p (M,3), n (M,3)) -> scalar for one grasp."""
    extra = _extra(spec)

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
        lin = _minkowski_model()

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

    # value_and_grad: one copy of the solver in the program, not two.
    @jax.jit
    def program(P, N):
        vals, (gp, gn) = jax.vmap(jax.value_and_grad(f, argnums=(0, 1)))(P, N)
        return vals, gp, gn

    vals, gp, gn = program(P, N)
    assert vals.dtype == jnp.float64 and gp.dtype == jnp.float64
    refs = [_reference_value(name, np.asarray(P[i]), np.asarray(N[i])) for i in range(B)]
    if refs[0] is None:
        plain = jnp.stack([f(P[i], N[i]) for i in range(B)])
        assert plain.dtype == jnp.float64
        np.testing.assert_allclose(np.asarray(vals), np.asarray(plain), rtol=1e-9, atol=1e-12)
    else:
        assert rel_err(vals, refs, 1.0).max() <= 1e-9, (np.asarray(vals), refs)
    assert np.all(np.isfinite(np.asarray(gp))) and np.all(np.isfinite(np.asarray(gn)))
    # Central finite difference along a random point displacement of grasp
    # 0, evaluated by the same program (no second compile of the solver).
    rng = np.random.default_rng(11)
    d = jnp.asarray(rng.normal(size=P.shape[1:]))
    h = 1e-6
    i = 0
    fd = (program(P.at[i].add(h * d), N)[0][i] - program(P.at[i].add(-h * d), N)[0][i]) / (2 * h)
    an = jnp.sum(gp[i] * d)
    scale = max(abs(float(fd)), abs(float(an)), 1e-3)
    assert abs(float(fd) - float(an)) <= 1e-4 * scale, (name, float(fd), float(an))
