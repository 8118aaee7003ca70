"""The batched engine against the C++ reference and scipy Qhull, plus bad input.

Grasps of different sizes share one compiled program through masks (m up to
6 contacts, n up to 192 wrenches), so thousands of seeded grasps cost a few
compilations.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gqjax
from gqjax import Status, defaults
from gqjax.baselines import reference

from helpers import (box_grasps, padded_wrench_sets, point_scale, reference_quality, rel_err,
                     sphere_grasps, wrench_scale)

F64_TOL = 1e-9
F32_TOL = 1e-4


# Rim points of one contact are coplanar, so hull growth on a polytope can meet
# a horizon ridge whose cone with the new point is degenerate; that row stops
# with status DEGENERATE and an open but certified interval; distance phases
# can stall the same way at the boundary.  Measured on the 256 float64 point
# sets below with the CPU's default 16 lanes: 3 rows (one hull-growth stall,
# row 11, and two boundary distance stalls).  On 256 lanes row 11 converges:
# its ridge is decided by rounding, and the lane count changes the order of
# XLA's reductions.
MAX_DEGENERATE_FRACTION = 0.02


# float32 at the force-closure boundary: the accuracy measure's floor,
# 1e-4 * 1e-3 S = 1e-7 S, is below one float32 ulp of S (1.19e-7 S), and a
# facet offset or min-norm point built from six float32 vertices carries a
# few ulps of S.  So float32 rows may also miss by up to this many ulps of S
# (seen: row 17, |Q| = 3e-9 S, off by 1.4 ulps; every other row meets 1e-4).
F32_BOUNDARY_ULPS = 4


def _check_certified(q, ref, scale, tol, ulps=0, max_degenerate=None):
    """CONVERGED rows equal ``ref``; DEGENERATE rows bracket it; few are DEGENERATE.

    A row's value is accurate when its :func:`rel_err` is at most ``tol`` or
    its absolute error at most ``ulps`` ulps (of the result dtype) of
    ``scale``.  ``upper`` is a certified bound whose gap to ``lower`` is, on
    CONVERGED rows, within the engine's rounding tolerance for polytopes.
    """
    st = np.asarray(q.status)
    conv = (st & Status.CONVERGED) != 0
    deg = ~conv & ((st & Status.DEGENERATE) != 0)
    assert np.all(conv | deg), np.unique(st[~(conv | deg)])
    floor = ulps * np.finfo(np.asarray(q.value).dtype).eps * np.asarray(scale)

    def accurate(x):
        x = np.asarray(x, np.float64)
        return (rel_err(x, ref, scale) <= tol) | (np.abs(x - ref) <= floor)

    err = rel_err(q.value, ref, scale)
    bad = conv & ~accurate(q.value)
    assert not bad.any(), (err[bad], np.flatnonzero(bad))
    slack = np.maximum(tol * np.maximum(np.abs(ref), 1e-3 * scale), floor)
    lo, up = (np.asarray(x, np.float64) for x in (q.lower, q.upper))
    dtype = np.asarray(q.value).dtype
    gap = defaults.poly_rtol(dtype) * np.asarray(scale) + slack
    assert np.all((up - lo)[conv] <= gap[conv]), np.flatnonzero(conv & (up - lo > gap))
    assert np.all(lo <= ref + slack) and np.all(ref <= up + slack)
    limit = MAX_DEGENERATE_FRACTION if max_degenerate is None else max_degenerate
    assert deg.mean() <= limit, deg.mean()


def _random_l1_sets(seed, count):
    """Seeded L1 wrench sets with m = 2..6 contacts and k = 4..32 edges."""
    rng = np.random.default_rng(seed)
    grasps, models = [], []
    for i in range(count):
        m = int(rng.integers(2, 7))
        k = int(rng.choice([4, 5, 8, 12, 16, 32]))
        mu = float(rng.choice([0.2, 0.5, 1.0]))
        if i % 2:
            p, n = sphere_grasps(rng, 1, m)
        else:
            p, n = box_grasps(rng, 1, m)
        grasps.append((p[0], n[0]))
        models.append(gqjax.GraspModel(friction=mu, cone=k, torque_scale=1.0 / 0.11 if i % 2 == 0
                                       else 1.0))
    return padded_wrench_sets(grasps, models)


# 256 sets: a power of two, so the driver pads nothing and the float64 tests
# share one compiled program and one engine run.
N_SETS = 256


@pytest.fixture(scope="module")
def l1_sets():
    W, mask, sets = _random_l1_sets(0, N_SETS)
    refs = [reference.pqh_gws(s) for s in sets]
    q = gqjax.point_set_quality(W, mask=mask)
    return W, mask, sets, refs, q


def test_point_sets_match_cpp_reference_float64(l1_sets):
    W, mask, sets, refs, q = l1_sets
    ref = np.array([r.value for r in refs])
    scale = point_scale(W, mask)
    _check_certified(q, ref, scale, F64_TOL)
    # Force closure agrees on converged rows except at the boundary, where |Q|
    # is below the accuracy itself and either answer is within tolerance
    # (a DEGENERATE row's force_closure is its certified lower > 0).
    boundary = (np.abs(ref) <= F64_TOL * 1e-3 * scale) | ((np.asarray(q.status) & 1) == 0)
    fc_ref = np.array([r.force_closure for r in refs])
    np.testing.assert_array_equal(np.asarray(q.force_closure)[~boundary], fc_ref[~boundary])
    fc = np.asarray(q.force_closure)
    assert 0.2 < fc.mean() < 0.9, "the sample must mix force-closure and not"


def test_point_sets_match_scipy_qhull(l1_sets):
    # scipy's full hull is the slow baseline (about 0.1 s a set on the CI
    # box): its first 64 sets.  The C++ reference checks all 256 above, and
    # test_reference.py checks the reference against Qhull on thousands.
    W, mask, sets, refs, q = l1_sets
    n = 64
    qh = np.array([reference.qhull_quality(s).value for s in sets[:n]])
    sub = type(q)(*[np.asarray(x)[:n] for x in q])
    _check_certified(sub, qh, point_scale(W[:n], mask[:n]), F64_TOL)


def _arbiter(w):
    """The C++ reference, or scipy's full Qhull where the reference flags DEGENERATE.

    PQHGWS repairs near-coplanar seams in place; on 1 of the first 400
    float32-rounded sets (row 108) the repaired hull misses a facet and the
    reference says so (CONVERGED|DEGENERATE, 0.04978 against Qhull's
    0.051642451).  The full hull settles those rows.
    """
    r = reference.pqh_gws(w)
    if r.status & Status.DEGENERATE:
        return reference.qhull_quality(w).value
    return r.value


def test_point_sets_float32(l1_sets):
    W, mask, sets, refs, _ = l1_sets
    n = N_SETS
    W32, mask = W[:n].astype(np.float32), mask[:n]
    q = gqjax.point_set_quality(W32, mask=mask)
    assert q.value.dtype == jnp.float32
    # Reference on the float32-rounded input, in float64.
    ref = np.array([_arbiter(W32[i, mask[i]].astype(np.float64)) for i in range(n)])
    # float32 distance phases stall with an open gap on ~3% of these rows
    # (flagged DEGENERATE, bounds valid; see README, "The engine and its two backends").
    _check_certified(q, ref, point_scale(W[:n], mask), F32_TOL, ulps=F32_BOUNDARY_ULPS,
                     max_degenerate=0.05)


def test_ferrari_canny_contacts_equal_point_sets():
    """The contact path (support over rims) equals conv of the primitive wrenches."""
    rng = np.random.default_rng(1)
    p, n = box_grasps(rng, 16, 4)      # the suite's shared m=4, k=8, 16-grasp program
    model = gqjax.GraspModel(friction=0.5, cone=8, torque_scale=1 / 0.11)
    q = gqjax.ferrari_canny(p, n, model)
    ref, _ = reference_quality(p, n, model)
    assert rel_err(q.value, ref, wrench_scale(p, n, model)).max() <= F64_TOL


@pytest.mark.parametrize("norm", ["linf", "linf0"])
def test_minkowski_norms_match_reference(norm):
    rng = np.random.default_rng(2)
    cases = []
    for m in (2, 3, 4):
        for k in (4, 5, 6):
            p, n = sphere_grasps(rng, 6, m)
            for a, b in zip(p, n):
                cases.append((a, b, k))
    model_of = lambda k: gqjax.GraspModel(friction=0.6, cone=k, norm=norm)  # noqa: E731
    # Pad to 4 contacts x 7 generators (6 rim points + the zero of linf0).
    S = np.zeros((len(cases), 4, 7, 6))
    mask = np.zeros((len(cases), 4, 7), bool)
    refs = []
    for i, (a, b, k) in enumerate(cases):
        w = np.asarray(gqjax.contact_wrench_sets(a, b, model_of(k)), np.float64)
        if norm == "linf0":
            w = np.concatenate([w, np.zeros((len(w), 1, 6))], axis=1)
        S[i, :len(w), :w.shape[1]] = w
        mask[i, :len(w), :w.shape[1]] = True
        refs.append(reference.pqh_gws(reference.minkowski_points(w)).value)
    q = gqjax.minkowski_quality(S, mask=mask)
    scale = np.linalg.norm(S, axis=-1).max(axis=-1).sum(axis=-1)
    assert rel_err(q.value, refs, scale).max() <= F64_TOL
    # And the contact path gives the same for one k.
    idx = [i for i, c in enumerate(cases) if c[2] == 5 and len(c[0]) == 3]
    qc = gqjax.ferrari_canny(np.stack([cases[i][0] for i in idx]),
                             np.stack([cases[i][1] for i in idx]), model_of(5))
    assert rel_err(qc.value, np.asarray(refs)[idx], scale[idx]).max() <= F64_TOL


# Buffers for exact cones.  With the defaults, 2-7 of 16 random m=4 exact
# grasps overflow at the float64 default tolerance (7 for linf0;
# benchmarks/results/capacity.json), and the driver re-solves those rows in a
# second, larger program.  With these buffers none do: those grasps peak at
# 8702 facets, 860 new and 654 deleted per insertion (linf0).  Every step
# builds `horizon` candidate facets, so a horizon of 1024 rather than 2048
# roughly halves the work of each step.  Four lanes rather than one per grasp:
# every lane pays each step until the slowest grasp of its round is done,
# and these grasps need from ten to about a hundred insertions each; the
# values are the same.
EXACT_BUFFERS = gqjax.Config(capacity=10240, horizon=1024, visible=1024, lanes=4)
# At tol 1e-11 those grasps peak at 10147 facets and 1186 new ones per
# insertion; 2 of 16 overflow EXACT_BUFFERS, and 1 of 16 overflowed these
# (bench_capacity.py as of commit 2fb9b2a, which used them).
EXACT_BUFFERS_TIGHT = gqjax.Config(tol=1e-11, capacity=10240, horizon=2048, visible=2048)


# Pyramid edges of the sandwich.  L1 uses issue 3's k = 64; the L-inf
# pyramids are explicit Minkowski sums of k^m points for the reference, and
# 64^4 exceeds reference.MINKOWSKI_MAX_POINTS, so they use k = 16
# (16^4 = 65536 points; 17^4 with linf0's zero).
SANDWICH_EDGES = {"l1": 64, "linf": 16, "linf0": 16}


@pytest.mark.parametrize("norm", ["l1", "linf", "linf0"])
def test_exact_cone_pyramid_sandwich(norm):
    """Q(inscribed k-pyramid) <= lower <= exact <= upper <= Q(circumscribed k-pyramid).

    The pyramids' Q comes from the exact C++ reference (rim scaled by
    1 / cos(pi / k) for the circumscribed one), so the sandwich does not
    lean on the engine's own polytope solves.
    """
    rng = np.random.default_rng(3)
    p, n = sphere_grasps(rng, 16, 4)
    mu, k = 0.5, SANDWICH_EDGES[norm]
    exact = gqjax.ferrari_canny(p, n, gqjax.GraspModel(friction=mu, cone="exact", norm=norm),
                                config=EXACT_BUFFERS)
    q_in, st_in = reference_quality(p, n, gqjax.GraspModel(friction=mu, cone=k, norm=norm))
    q_out, st_out = reference_quality(
        p, n, gqjax.GraspModel(friction=mu / np.cos(np.pi / k), cone=k, norm=norm))
    # The reference solves polytopes exactly; it flags the rare repaired seam.
    for st in (st_in, st_out):
        assert np.mean((st & Status.CONVERGED) != 0) > 0.85
    slack = 1e-9 * wrench_scale(p, n, gqjax.GraspModel(friction=mu))
    assert np.all(q_in <= q_out + slack)
    ok = (np.asarray(exact.status) & Status.CONVERGED) != 0
    # Exact-cone grasps whose growth stalls are DEGENERATE (1 of these 16 for
    # linf); their certified bounds are checked below all the same.
    assert ok.mean() > 0.85
    lo, up = np.asarray(exact.lower), np.asarray(exact.upper)
    assert np.all(lo <= up + slack)
    assert np.all((lo >= q_in - slack)[ok]), np.flatnonzero(ok & (lo < q_in - slack))
    assert np.all((up <= q_out + slack)[ok]), np.flatnonzero(ok & (up > q_out + slack))
    # The sandwich is informative: the exact brackets are tight, and the
    # pyramids (1/cos(pi/k) apart in friction) pin Q to a few percent.
    assert np.median(up - lo) <= 1e-6
    away = np.abs(lo) > 1e-3           # either sign: Q < 0 is minus a distance
    width = (q_out - q_in)[away] / np.abs(lo[away])
    assert away.sum() >= 8 and np.all(width >= -1e-9) and np.median(width) < 0.1, width


def test_bad_rows_do_not_change_the_others():
    rng = np.random.default_rng(4)
    p, n = sphere_grasps(rng, 16, 4)
    model = gqjax.GraspModel(friction=0.5, cone=8)
    good = gqjax.ferrari_canny(p, n, model)
    bad_p, bad_n = p.copy(), n.copy()
    bad_p[1, 2] = np.nan            # NaN point
    bad_p[3, 0] = np.inf            # inf point
    bad_n[5, 1] = 0.0               # zero normal
    bad_p[7, 1], bad_n[7, 1] = bad_p[7, 0], bad_n[7, 0]      # coincident contacts
    bad_p[9] = [[0, 0, 1], [0, 0, 0.5], [0, 0, -0.5], [0, 0, -1]]   # collinear
    bad_n[9] = [[0, 0, -1], [0, 0, 1], [0, 0, -1], [0, 0, 1]]
    q = gqjax.ferrari_canny(bad_p, bad_n, model)
    for field in q:
        assert not np.any(np.isnan(np.asarray(field)))
    st = np.asarray(q.status)
    for i in (1, 3, 5):
        assert st[i] & Status.INVALID_INPUT
        assert q.value[i] == -np.inf and not q.force_closure[i]
    assert not st[7] & Status.INVALID_INPUT
    assert st[9] & (Status.NOT_FORCE_CLOSURE | Status.DEGENERATE) and q.value[9] <= 0
    untouched = [i for i in range(16) if i not in (1, 3, 5, 7, 9)]
    for field in ("value", "lower", "upper", "status", "iterations", "direction"):
        np.testing.assert_array_equal(np.asarray(getattr(q, field))[untouched],
                                      np.asarray(getattr(good, field))[untouched])


def test_rows_alone_equal_their_batch_rows():
    """A row's result does not depend on its batch.

    Within one compiled program (same padded batch size) rows are
    bit-identical whatever the other rows hold (test above).  Evaluated
    alone, a grasp runs in a program of another batch size, and XLA's CPU
    code generation (FMA contraction, vectorised reductions) may round the
    last bits differently.  Alone-versus-batch then agrees to a few ulps and
    in status; the iteration count may differ by a step where a last-bit
    difference reorders two facets of (almost) equal offset.
    """
    rng = np.random.default_rng(5)
    p, n = sphere_grasps(rng, 16, 4)
    p[3, 1] = np.nan
    model = gqjax.GraspModel(friction=0.5, cone=8)
    batch = gqjax.ferrari_canny(p, n, model)
    scale = wrench_scale(p[:1], n[:1], model)
    for i in (0, 7, 13):
        one = gqjax.ferrari_canny(p[i], n[i], model)
        for f in ("value", "lower", "upper"):
            a, b = np.asarray(getattr(batch, f))[i], np.asarray(getattr(one, f))
            assert abs(a - b) <= 16 * np.finfo(np.float64).eps * scale[0], (i, f, a - b)
        assert np.asarray(batch.status)[i] == np.asarray(one.status), i


@pytest.mark.parametrize("bad, match", [
    (dict(points=np.zeros((4, 2))), "shape"),
    (dict(normals=np.zeros((3, 3))), "match"),
    (dict(model="l1"), "GraspModel"),
    (dict(mask=np.ones((5,), bool)), "broadcast"),
])
def test_misuse_raises_before_tracing(bad, match):
    args = dict(points=np.ones((4, 3)), normals=np.ones((4, 3)),
                model=gqjax.GraspModel(friction=0.5, cone=8), mask=None)
    args.update(bad)
    with pytest.raises(ValueError, match=match):
        gqjax.ferrari_canny(args["points"], args["normals"], args["model"], mask=args["mask"])


@pytest.mark.parametrize("kw, match", [
    (dict(friction=0.0), "friction"),
    (dict(friction=-1.0), "friction"),
    (dict(norm="l2"), "norm"),
    (dict(cone=2), "k >= 3"),
    (dict(cone="round"), "cone"),
    (dict(torque_scale="bogus"), "torque_scale"),
])
def test_model_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        gqjax.GraspModel(**kw)


def test_radius_preset_needs_a_mesh():
    model = gqjax.GraspModel(friction=0.5, torque_scale="radius")
    with pytest.raises(ValueError, match="for_mesh"):
        gqjax.ferrari_canny(np.ones((3, 3)), np.ones((3, 3)), model)


def test_mask_equals_dropping_contacts():
    """A masked-out contact is as good as absent: the exact reference on the rest.

    One contact per grasp (a different one per row) is masked; the batch runs
    in the suite's shared m=4, k=8, 16-grasp program.
    """
    rng = np.random.default_rng(6)
    p, n = sphere_grasps(rng, 16, 4)
    model = gqjax.GraspModel(friction=0.7, cone=8)
    mask = np.ones((16, 4), bool)
    mask[np.arange(16), np.arange(16) % 4] = False
    q_mask = gqjax.ferrari_canny(p, n, model, mask=mask)
    ref, _ = reference_quality(p[mask].reshape(16, 3, 3), n[mask].reshape(16, 3, 3), model)
    scale = wrench_scale(p, n, model)
    assert rel_err(q_mask.value, ref, scale).max() <= F64_TOL


def test_chunking_and_progress_match_one_call():
    rng = np.random.default_rng(7)
    p, n = sphere_grasps(rng, 40, 4)
    model = gqjax.GraspModel(friction=0.5, cone=8)
    seen = []
    q_chunk = gqjax.ferrari_canny(p, n, model, chunk_size=16,
                                  progress=lambda done, total: seen.append((done, total)))
    # The reference reuses the 16-grasp program: rows 32..39 as the tail of 24..39.
    q_one = np.concatenate([np.asarray(gqjax.ferrari_canny(p[a:a + 16], n[a:a + 16],
                                                           model).value)[skip:]
                            for a, skip in ((0, 0), (16, 0), (24, 8))])
    assert seen == [(16, 40), (32, 40), (40, 40)]
    assert rel_err(q_chunk.value, q_one, wrench_scale(p, n, model)).max() <= F64_TOL
    assert q_chunk.value.shape == (40,)


def test_batch_shapes_are_preserved():
    rng = np.random.default_rng(8)
    p, n = sphere_grasps(rng, 16, 4)
    model = gqjax.GraspModel(friction=0.8, cone=8)
    q = gqjax.ferrari_canny(p.reshape(4, 4, 4, 3), n.reshape(4, 4, 4, 3), model)
    assert q.value.shape == (4, 4) and q.direction.shape == (4, 4, 6)
    flat = gqjax.ferrari_canny(p, n, model)
    np.testing.assert_allclose(np.asarray(q.value).ravel(), np.asarray(flat.value), atol=1e-12)
    single = gqjax.ferrari_canny(p[0], n[0], model)
    assert single.value.shape == ()


def test_capacity_overflow_keeps_valid_bounds_and_retry_recovers():
    rng = np.random.default_rng(9)
    # 16 grasps, k = 8: the reference reuses the default program, and the two
    # tiny-buffer calls share one (``retries`` is not part of the program).
    # That traced calls never re-solve is checked in test_continuous_boundary.
    p, n = sphere_grasps(rng, 16, 4)
    model = gqjax.GraspModel(friction=0.5, cone=8)
    tiny = gqjax.Config(capacity=24, horizon=12)
    ref = gqjax.ferrari_canny(p, n, model)
    # Without retries, overflowing rows say so and keep valid bounds.
    kept = gqjax.ferrari_canny(p, n, model, config=dataclasses.replace(tiny, retries=0))
    st = np.asarray(kept.status)
    hit = (st & Status.CAPACITY) > 0
    assert hit.any() and not hit.all()
    assert not np.any(st[hit] & Status.CONVERGED)
    slack = 1e-9
    assert np.all(np.asarray(kept.lower)[hit] <= np.asarray(ref.value)[hit] + slack)
    assert np.all(np.asarray(kept.upper)[hit] >= np.asarray(ref.value)[hit] - slack)
    # Rows that fit the tiny buffers are the default program's values.
    assert rel_err(np.asarray(kept.value)[~hit], np.asarray(ref.value)[~hit],
                   wrench_scale(p, n, model)[~hit]).max() <= F64_TOL
    # By default the driver re-solves the overflowing rows with larger buffers.
    retried = gqjax.ferrari_canny(p, n, model, config=tiny)
    assert not np.any(np.asarray(retried.status) & Status.CAPACITY)
    assert rel_err(retried.value, ref.value, wrench_scale(p, n, model)).max() <= F64_TOL


def _fd(f, x, d, eps=1e-6):
    return (f(x + eps * d) - f(x - eps * d)) / (2 * eps)


@pytest.mark.parametrize("cone, norm", [(8, "l1"), (8, "linf"), ("exact", "l1")])
def test_gradients_match_finite_differences(cone, norm):
    rng = np.random.default_rng(10)
    model = gqjax.GraspModel(friction=0.5, cone=cone, norm=norm)
    # Exact cones at tol 1e-11 overflow the default buffers often (see
    # EXACT_BUFFERS_TIGHT), and a traced solve never re-solves an overflowed
    # row, so they get larger buffers.
    config = EXACT_BUFFERS_TIGHT if cone == "exact" else gqjax.Config()

    def value(pp, nn, mu):
        q = gqjax.ferrari_canny(pp, nn, model.replace(friction=mu), config=config)
        return q.value, q.status

    # One compiled program gives the value, the status and the gradient; the
    # finite differences evaluate the same program, so they difference the
    # very function whose gradient is checked (and the solver compiles once).
    value_grad = jax.jit(jax.value_and_grad(value, argnums=(0, 1, 2), has_aux=True))

    def q_at(pp, nn, mu):
        return value_grad(pp, nn, mu)[0][0]

    checked = 0
    for _ in range(6):
        p, n = sphere_grasps(rng, 1, 4)
        p, n = jnp.asarray(p[0]), jnp.asarray(n[0])
        (_, status), (gp, gn, gm) = value_grad(p, n, 0.5)
        if not (int(status) & Status.CONVERGED):
            continue
        dp, dn = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
        np.testing.assert_allclose(jnp.sum(gp * dp), _fd(lambda x: q_at(x, n, 0.5), p, dp),
                                   rtol=2e-3, atol=1e-6)
        np.testing.assert_allclose(jnp.sum(gn * dn), _fd(lambda x: q_at(p, x, 0.5), n, dn),
                                   rtol=2e-3, atol=1e-6)
        np.testing.assert_allclose(gm, _fd(lambda x: q_at(p, n, x), 0.5, 1.0),
                                   rtol=2e-3, atol=1e-6)
        checked += 1
    assert checked >= 4


def test_envelope_gradient_keeps_the_value_bits():
    """The gradient surrogate adds exactly zero to the value in the forward
    pass: a float32 value near 0 beside a surrogate of size S keeps its
    outward rounding (``(v + s) - s`` rounded it away, once giving lower >
    upper by ~1e-16 S)."""
    from gqjax.engine import Quality, Solution
    from gqjax.metrics import gws

    class Oracle:
        def optimal_point(self, labels, weights, u):
            return jnp.full((6,), 0.3711, jnp.float32)

    v = jnp.float32(-1.2345678e-9)
    q = Quality(value=v, lower=v, upper=jnp.float32(-1.2e-9), status=jnp.int32(1),
                iterations=jnp.int32(3), force_closure=jnp.bool_(False),
                direction=jnp.full((6,), 1 / np.sqrt(6), jnp.float32))
    sol = Solution(q, jnp.zeros((7,), jnp.int32), jnp.zeros((7,), jnp.float32),
                   jnp.float32(1.0), {})
    out = gws._with_gradient(sol, Oracle())
    assert float(out.value) == float(v) and float(out.lower) == float(v)
    assert float(out.lower) <= float(out.upper)
