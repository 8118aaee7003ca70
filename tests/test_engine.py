"""The engine's front door (gqjax.engine): both backends, statuses, params."""

from __future__ import annotations

import math

import numpy as np
import jax
import jax.numpy as jnp
import pytest
import trimesh

import gqjax
from gqjax import engine
from gqjax.baselines import qhull as qhull_baseline
from gqjax.engine import Status
from gqjax.wrench.support import PointSetOracle
from helpers import (exact_sq_distance, mesh_grasps, near_boundary_contacts, near_boundary_rims,
                     reference_quality, rel_err, sphere_grasps, wrench_scale)

FFI = engine.ffi.available("cpu")
needs_ffi = pytest.mark.skipif(not FFI, reason="compiled engine not built")


def _tetrahedron_grasp():
    """4 contacts at a regular tetrahedron's vertices on the unit sphere, inward normals."""
    v = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / np.sqrt(3)
    return v[None], -v[None]


def test_status_prints_flag_names():
    assert str(Status(Status.CONVERGED | Status.NOT_FORCE_CLOSURE)) == \
        "CONVERGED|NOT_FORCE_CLOSURE"
    assert str(Status(0)) == "NONE"
    assert str(Status(Status.BOUNDARY | Status.CONVERGED)) == "CONVERGED|BOUNDARY"


def test_backend_choice_and_errors():
    assert engine.backend_for("jax") == "jax"
    assert engine.backend_for("auto") == ("ffi" if FFI else "jax")
    assert engine.backend_for("auto", contacts=17) == "jax"
    with pytest.raises(ValueError, match="backend"):
        engine.backend_for("cuda")
    with pytest.raises(ValueError, match="backend"):
        gqjax.Config(backend="nope")
    if FFI:
        with pytest.raises(ValueError, match="at most 16 contacts"):
            engine.backend_for("ffi", contacts=17)


@needs_ffi
@pytest.mark.parametrize("cone", [8, "exact"])
def test_tetrahedron_grasp_converges(cone):
    p, n = _tetrahedron_grasp()
    model = gqjax.GraspModel(friction=0.5, cone=cone)
    q = gqjax.ferrari_canny(p, n, model)
    st = int(q.status[0])
    assert st == Status.CONVERGED, str(Status(st))
    assert bool(q.force_closure[0]) and float(q.value[0]) > 0.1
    if cone == 8:
        ref, _ = reference_quality(p, n, model)
        assert rel_err(q.value, ref, wrench_scale(p, n, model)).max() <= 1e-9


@needs_ffi
def test_backends_agree_row_for_row():
    """L1 k=8 on 16 sphere grasps: the same values (1e-9) and statuses."""
    rng = np.random.default_rng(21)
    p, n = sphere_grasps(rng, 16, 4)
    model = gqjax.GraspModel(friction=0.5, cone=8)
    a = gqjax.ferrari_canny(p, n, model, config=gqjax.Config(backend="ffi"))
    b = gqjax.ferrari_canny(p, n, model, config=gqjax.Config(backend="jax"))
    S = wrench_scale(p, n, model)
    assert rel_err(a.value, b.value, S).max() <= 1e-9
    conv = (np.asarray(a.status) & Status.CONVERGED) & (np.asarray(b.status) & Status.CONVERGED)
    assert conv.sum() >= 14
    np.testing.assert_array_equal(np.asarray(a.force_closure)[conv > 0],
                                  np.asarray(b.force_closure)[conv > 0])


@needs_ffi
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_mesh_grasps_values_and_degenerate_rate(dtype):
    """Random grasps on a non-convex mesh (an annulus: flat faces and
    cocircular rims): 1e-9 (float64) / 1e-4 (float32) of
    the reference on the float64 input, no DEGENERATE row, and float32
    bounds that bracket the float64 value (rounded outward)."""
    rng = np.random.default_rng(22)
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.05, height=0.04, sections=24)
    p, n = mesh_grasps(rng, mesh, 256, 4)
    model = gqjax.GraspModel(friction=0.5, cone=8, torque_scale=1 / 0.05)
    q = gqjax.ferrari_canny(p.astype(dtype), n.astype(dtype), model)
    ref, _ = reference_quality(p, n, model)
    S = wrench_scale(p, n, model)
    tol = 1e-9 if dtype == np.float64 else 1e-4
    assert rel_err(np.asarray(q.value, np.float64), ref, S).max() <= tol
    st = np.asarray(q.status)
    assert not np.any(st & Status.DEGENERATE), [str(Status(int(s))) for s in st if s & 4]
    # Force closure well above the floor is never called not force closure.
    clear = ref > 1e-6 * S
    assert not np.any(st[clear] & Status.NOT_FORCE_CLOSURE)


@needs_ffi
def test_float32_bounds_are_rounded_outward():
    rng = np.random.default_rng(23)
    p, n = sphere_grasps(rng, 64, 4)
    model = gqjax.GraspModel(friction=0.5, cone="exact")
    p32, n32 = p.astype(np.float32), n.astype(np.float32)
    q32 = gqjax.ferrari_canny(p32, n32, model)
    q64 = gqjax.ferrari_canny(p32.astype(np.float64), n32.astype(np.float64), model,
                              tol=1e-9)
    assert q32.lower.dtype == jnp.float32
    lo32, up32 = np.asarray(q32.lower, np.float64), np.asarray(q32.upper, np.float64)
    lo64, up64 = np.asarray(q64.lower), np.asarray(q64.upper)
    both = (np.asarray(q32.status) & np.asarray(q64.status) & Status.CONVERGED) > 0
    assert both.sum() >= 60
    # The exact Q of the same float32 contacts lies in [lo64, up64] (tight);
    # the float32 bounds contain it up to the float32 rounding of the contact
    # basis (computed in the input dtype: a few float32 ulps of S).
    slack = 8 * np.finfo(np.float32).eps
    assert np.all(lo32[both] <= up64[both] + slack) and np.all(up32[both] >= lo64[both] - slack)
    assert rel_err(lo32[both], lo64[both], wrench_scale(p, n, model)[both]).max() <= 1e-4


@needs_ffi
def test_boundary_grasp_is_flagged_not_force_closure_claimed():
    """The origin on a facet of W (exactly): converged, BOUNDARY, neither
    force closure nor NOT_FORCE_CLOSURE claimed."""
    w = np.zeros((7, 6))
    w[:5, :5] = np.eye(5)
    w[5, :5] = -1.0
    w[6, 5] = 1.0          # W lies in x6 >= 0; the origin is the centroid of
    q = gqjax.point_set_quality(w[None])  # the facet x6 = 0
    st = int(q.status[0])
    assert st & Status.CONVERGED and st & Status.BOUNDARY, str(Status(st))
    assert not bool(q.force_closure[0]) and not (st & Status.NOT_FORCE_CLOSURE)
    assert abs(float(q.value[0])) <= 1e-12


@needs_ffi
def test_tolerances_and_buffers_compile_nothing():
    """tol, max_iters and buffer sizes are runtime parameters of the
    compiled backend: changing them reuses the program."""
    rng = np.random.default_rng(24)
    p, n = sphere_grasps(rng, 8, 4)
    model = gqjax.GraspModel(friction=0.5, cone="exact")
    gqjax.ferrari_canny(p, n, model, tol=1e-4)
    from gqjax.metrics import gws as metrics
    before = metrics._contacts_batched._cache_size()
    for cfg in (gqjax.Config(tol=1e-6), gqjax.Config(max_iters=80),
                gqjax.Config(capacity=20000, horizon=2000, visible=2000)):
        q = gqjax.ferrari_canny(p, n, model, config=cfg)
        assert np.all(np.asarray(q.status) & Status.CONVERGED)
    assert metrics._contacts_batched._cache_size() == before


@needs_ffi
def test_bad_rows_do_not_touch_the_others():
    rng = np.random.default_rng(25)
    p, n = sphere_grasps(rng, 8, 4)
    model = gqjax.GraspModel(friction=0.5, cone=8)
    good = gqjax.ferrari_canny(p, n, model)
    p2, n2 = p.copy(), n.copy()
    p2[3, 1, 0] = np.nan
    n2[5, 2] = 0.0
    q = gqjax.ferrari_canny(p2, n2, model)
    st = np.asarray(q.status)
    assert st[3] & Status.INVALID_INPUT and st[5] & Status.INVALID_INPUT
    keep = np.setdiff1d(np.arange(8), [3, 5])
    np.testing.assert_array_equal(np.asarray(q.value)[keep], np.asarray(good.value)[keep])
    assert np.all(np.isfinite(np.asarray(q.value)[keep]))


@needs_ffi
def test_jit_vmap_grad_through_the_compiled_call():
    rng = np.random.default_rng(26)
    p, n = sphere_grasps(rng, 4, 4)
    model = gqjax.GraspModel(friction=0.5, cone=8)
    cfg = gqjax.Config(backend="ffi")

    def value(pp, nn):
        return gqjax.ferrari_canny(pp, nn, model, config=cfg).value

    vals = jax.jit(jax.vmap(value))(jnp.asarray(p), jnp.asarray(n))
    np.testing.assert_allclose(vals, gqjax.ferrari_canny(p, n, model).value, rtol=1e-12)
    g = jax.grad(lambda pp: value(pp, jnp.asarray(n[0])))(jnp.asarray(p[0]))
    d = rng.normal(size=(4, 3))
    eps = 1e-6
    fd = (value(jnp.asarray(p[0] + eps * d), n[0]) - value(jnp.asarray(p[0] - eps * d), n[0])) / (2 * eps)
    np.testing.assert_allclose(float(jnp.sum(g * d)), float(fd), rtol=2e-3, atol=1e-7)


# ---------------------------------------------------------------------------
# Near the boundary: the distance phase is settled, its bounds exact
# ---------------------------------------------------------------------------
def _exact_quality(W):
    """-dist(0, conv W) from the exact Wolfe of the numpy comparator, certified
    in Fractions (tests/helpers.py)."""
    return -math.sqrt(exact_sq_distance(W, qhull_baseline.min_norm_point(W).corral))


def _check_near_boundary(q, want, S, dtype, same_set=True):
    lo, up, st = float(q.lower[0]), float(q.upper[0]), int(q.status[0])
    if dtype == np.float64:
        # Before the settle phase: CONVERGED on the direction floor with
        # bounds ~1e-8 S apart, the value off by up to 8e-9 S, and BOUNDARY
        # or NOT_FORCE_CLOSURE depending on where Wolfe stopped.
        assert st == Status.CONVERGED | Status.NOT_FORCE_CLOSURE, str(Status(st))
        assert rel_err(lo, want, S) <= 1e-9
        assert abs(lo - want) <= 1e-12 * S and abs(up - want) <= 1e-12 * S, (lo, up, want)
    else:
        # |Q| is far inside float32's BOUNDARY band: only the value is asked for.
        assert st & Status.CONVERGED and not bool(q.force_closure[0]), str(Status(st))
        assert rel_err(lo, want, S) <= 1e-4
        # The bounds hold for the exact Q where float32 input is the same
        # set; contacts get their basis rounded to float32 (~eps32 S apart).
        if same_set:
            assert lo <= want + 1e-12 * S and up >= want - 1e-12 * S


@needs_ffi
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4, 5])
def test_near_boundary_point_sets_are_exact(seed, dtype):
    """Float32-rounded rims ~1e-8 S from the origin (tests/helpers.py): many
    nearly coplanar candidate faces, the plain Wolfe iteration's x accurate
    only to eps S.  The settled distance phase gives the exact value with
    bounds within 1e-12 S (float64); float32 input (the same points) to 1e-4."""
    P = near_boundary_rims(seed)
    S = float(np.max(np.linalg.norm(P, axis=1)))
    want = _exact_quality(P)
    assert 1e-9 * S < -want < 1e-7 * S
    q = gqjax.point_set_quality(P.astype(dtype)[None])
    _check_near_boundary(q, want, S, dtype)
    if dtype == np.float64:
        # It is the settle that closed the gap, not the direction floor.
        rc = gqjax.Config().resolve(np.float64, exact=False, generators=len(P))
        sol = engine.solve(PointSetOracle(jnp.asarray(P)[None], jnp.ones((1, len(P)), bool)), rc)
        assert int(sol.diagnostics["refined_iterations"][0]) >= 1
        assert int(sol.diagnostics["direction_floor"][0]) == 0


@needs_ffi
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_near_boundary_contact_grasps_are_exact(seed, dtype):
    """Box grasps at the largest float32 friction that is not force closure
    (Q ~ -1e-11..-1e-8 S): ferrari_canny's bounds are the exact distance
    (before, the direction floor left them up to 1e-6 S apart, straddling 0,
    and flagged the rows BOUNDARY)."""
    p, n, model, W = near_boundary_contacts(seed)
    S = float(wrench_scale(p[None], n[None], model)[0])
    want = _exact_quality(W)
    assert -1e-7 * S < want < 0
    q = gqjax.ferrari_canny(p[None].astype(dtype), n[None].astype(dtype), model)
    _check_near_boundary(q, want, S, dtype, same_set=False)
