"""Tests of gqjax.baselines.continuous_boundary (seed 002, Qiu & Kermani), CPU, float64.

Hand-derived values used below (mu = 0.3 unless stated):

* One contact at p = (0.1, 0, 0), n = z (frame R = I): Eq. (36) gives
  |f|^2 = c^2 (1 + mu^2), Eq. (38) |f|^2 >= x_n^2, Eqs. (37)/(39) torques
  (0, -0.1 x_n, 0.1 x_2) and c (0, -0.1, 0.1 mu sin t): with the Remark's
  bound lb, d_1f = lb^2 (1 + mu^2) / 2, d_2f = lb^2 / 2, d_1t = d_2t =
  0.005 lb^2, so Q = sqrt(2 d_2) = lb sqrt(1.01).
* Three contacts with n = z at (a,0,0), (-a,0,0), (0,a,0): d_2f = (3 lb)^2/2;
  normal forces give torque (sum f_in p_i) x z whose y-part a f_3n >= a lb
  cannot cancel, tangential forces only give z-torque: d_1t = a^2 lb^2 / 2.
* Three equatorial contacts at 120 deg on a sphere of radius rho, normals
  through the centre: T_i is the disc of radius rho mu in the plane normal to
  n_i, h_T(u) >= sum_i |sin(phi - phi_i)| rho mu = 2 sin(phi + 60 deg) rho mu
  on each 60-degree arc, minimum sqrt(3) rho mu at u = n_i; and
  h_F(u) >= 0.43 (split |u_z| >= 1/2 or not), so Q(W_prod) = sqrt(3) rho mu.
* Six octahedral contacts at rho e_k: T-sum = three discs of radius 2 rho mu,
  h_T = 2 rho mu sum_k sqrt(1 - u_k^2), concave in u_k^2 on the simplex, min
  at a vertex: r_T = 4 rho mu.
"""

import numpy as np
import pytest

from gqjax.baselines import continuous_boundary as cb

MU = 0.3
LB = cb.PAPER_LOWER_BOUND


def _equatorial(rho=0.05):
    ph = 2 * np.pi * np.arange(3) / 3
    p = rho * np.stack([np.cos(ph), np.sin(ph), 0 * ph], 1)
    return p, -p / rho


def _random_grasp(seed=1, m=3, rho=0.05, tilt=0.2):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(m, 3))
    p *= rho / np.linalg.norm(p, axis=1, keepdims=True)
    return p, -p / rho + tilt * rng.normal(size=(m, 3))


# A grasp that is NOT force closure (its true linf0 wrench space has the
# origin on its boundary) but whose Cartesian-product set contains a ball.
_TILTED_P = np.array([[0.04198068574746553, -0.01324358995628145, -0.0024836162209524856],
                      [-0.020795547619344774, 0.05466173551411837, 0.001097063993218082],
                      [-0.030526473205362347, -0.051149073742664704, 0.007487457707345911]])
_TILTED_N = np.array([[-0.7547825435562134, 0.04091531637670826, -0.18499929960461575],
                      [0.3562602191845865, -0.6260225404345721, 0.03043236607629126],
                      [0.24017977363406273, 0.8534709748618845, -0.17448389601671227]])


# ---------------------------------------------------------------------------
# Algorithm 1 (Eqs. 31-39)
# ---------------------------------------------------------------------------
def test_single_contact_closed_form():
    r = cb.continuous_boundary_q([[0.1, 0.0, 0.0]], [[0.0, 0.0, 1.0]], MU)
    np.testing.assert_allclose(r.d_1f, LB**2 * (1 + MU**2) / 2, rtol=1e-9)
    np.testing.assert_allclose(r.d_2f, LB**2 / 2, rtol=1e-9)
    np.testing.assert_allclose(r.d_1t, 0.005 * LB**2, rtol=1e-9)
    np.testing.assert_allclose(r.d_2t, 0.005 * LB**2, rtol=1e-9)
    np.testing.assert_allclose(r.value, LB * np.sqrt(1.01), rtol=1e-9)
    assert r.branch == "d_2" and r.success
    # the minimisers sit on the Remark's lower bound
    np.testing.assert_allclose(r.subproblems["d_1f"].x[1], LB, rtol=1e-9)


def test_coplanar_normals_socp_closed_form():
    a = 0.04
    p = np.array([[a, 0, 0], [-a, 0, 0], [0, a, 0]])
    n = np.tile([0.0, 0.0, 1.0], (3, 1))
    r = cb.continuous_boundary_q(p, n, MU)
    np.testing.assert_allclose(r.d_2f, (3 * LB) ** 2 / 2, rtol=1e-9)
    np.testing.assert_allclose(r.d_1t, a**2 * LB**2 / 2, rtol=1e-9)
    for k in ("d_1t", "d_2f"):
        s = r.subproblems[k]
        assert s.success and s.gap is not None and s.gap <= 1e-9 * s.value
        x = s.x.reshape(3, 3)
        assert np.all(x[:, 2] >= LB * (1 - 1e-12)) and np.all(x[:, 2] <= 1.0)
        assert np.all(np.hypot(x[:, 0], x[:, 1]) <= MU * x[:, 2] * (1 + 1e-9))


def test_value_combines_subproblems_by_eq31():
    p, n = _random_grasp(seed=1)
    r = cb.continuous_boundary_q(p, n, MU)
    d1, d2 = r.d_1f + r.d_1t, r.d_2f + r.d_2t
    assert r.d_1 == d1 and r.d_2 == d2
    assert r.value == np.sqrt(2 * min(d1, d2))
    assert r.branch == ("d_1" if d1 <= d2 else "d_2")
    assert r.wall_time > 0 and r.iterations > 0
    # every sub-problem's point is the map of its reported variables
    s = r.subproblems["d_2f"]
    np.testing.assert_allclose(0.5 * s.point @ s.point, s.value, rtol=1e-12)


def test_value_is_proportional_to_the_remarks_lower_bound():
    # Every sub-problem is homogeneous of degree 2 in its magnitudes, so with
    # the upper bound inactive d(lb) = lb^2 d(1): the paper's Q scales with lb.
    p, n = _random_grasp(seed=1)
    r3 = cb.continuous_boundary_q(p, n, MU, lower_bound=1e-3)
    r4 = cb.continuous_boundary_q(p, n, MU, lower_bound=1e-4)
    assert r3.value > 1e-3                      # not a zero-residual case
    np.testing.assert_allclose(r3.value / r4.value, 10.0, rtol=1e-6)
    for k in ("d_1f", "d_2f", "d_2t"):
        np.testing.assert_allclose(getattr(r3, k) / getattr(r4, k), 100.0, rtol=1e-6)


def test_eq20_coefficients_recover_equal_normals_only_on_the_constraint():
    # Two normals ~60 degrees apart share lateral normals; at a theta_1 that
    # satisfies the eliminated third row, Eq. (20) gives a unit (cos, sin) and
    # R_2 v(theta_2) = R_1 v(theta_1).  Elsewhere the pair is not unit (the
    # paper keeps theta_1 free, so its points leave the cones).
    n = np.array([[0.1, 0.2, 1.0], [0.9, 0.3, 0.6]])
    R = cb.contact_frames(n / np.linalg.norm(n, axis=1, keepdims=True))
    M = R[1].T @ R[0]
    a_c, b_c, a_s, b_s, guarded = cb.boundary_angle_coefficients(M, MU)
    assert not guarded
    th = np.linspace(0, 2 * np.pi, 200001)
    row3 = M[2, 0] * np.cos(th) + M[2, 1] * np.sin(th) - MU * M[2, 2] + MU
    k = np.flatnonzero(np.sign(row3[:-1]) != np.sign(row3[1:]))
    assert len(k) == 2
    v = lambda t, c, s: np.array([np.cos(t) if c is None else c,
                                  np.sin(t) if s is None else s, -MU]) / np.sqrt(1 + MU**2)
    for j in k:
        t1 = th[j] - row3[j] * (th[j + 1] - th[j]) / (row3[j + 1] - row3[j])
        c2, s2 = a_c * np.cos(t1) + b_c, a_s * np.cos(t1) + b_s
        np.testing.assert_allclose(c2**2 + s2**2, 1.0, atol=1e-8)
        np.testing.assert_allclose(R[1] @ v(None, c2, s2), R[0] @ v(t1, None, None), atol=1e-8)
    c2, s2 = a_c * np.cos(0.3) + b_c, a_s * np.cos(0.3) + b_s
    assert abs(c2**2 + s2**2 - 1.0) > 1e-2


def test_profile_solver_is_global_for_the_problem_as_written():
    p, n = _random_grasp(seed=1)
    r = cb.continuous_boundary_q(p, n, MU)
    local = cb.continuous_boundary_q(p, n, MU, method="slsqp", n_starts=1)
    multi = cb.continuous_boundary_q(p, n, MU, method="slsqp", n_starts=8)
    for k in ("d_1f", "d_2t"):
        assert getattr(r, k) <= getattr(local, k) * (1 + 1e-9) + 1e-30
        assert getattr(r, k) <= getattr(multi, k) * (1 + 1e-9) + 1e-30
    # brute force over feasible (theta_1, c) of Eq. (36), written out again
    R = cb.contact_frames(n / np.linalg.norm(n, axis=1, keepdims=True))
    coef = [cb.boundary_angle_coefficients(R[i].T @ R[0], MU)[:4] for i in (1, 2)]
    rng = np.random.default_rng(0)
    th = rng.uniform(0, 2 * np.pi, 200000)
    c = LB + (0.05 - LB) * rng.uniform(size=(200000, 3)) ** 3
    g = np.zeros((200000, 3, 3))
    g[:, 0] = np.stack([MU * np.cos(th), MU * np.sin(th), np.ones_like(th)], 1)
    for i, (ac, bc, as_, bs) in enumerate(coef, start=1):
        g[:, i] = np.stack([MU * (ac * np.cos(th) + bc), MU * (as_ * np.cos(th) + bs),
                            np.ones_like(th)], 1)
    f = np.einsum("ijk,sik,si->sj", R, g, c)
    assert r.d_1f <= 0.5 * np.min(np.sum(f * f, axis=1)) * (1 + 1e-9)
    np.testing.assert_allclose(r.subproblems["d_1f"].point @ r.subproblems["d_1f"].point / 2,
                               r.d_1f, rtol=1e-9)


def test_paper_method_depends_on_contact_order():
    # Eqs. (20)/(28) single out contact 1; the exact set is order-free.
    p, n = _random_grasp(seed=1)
    a = cb.continuous_boundary_q(p, n, MU)
    b = cb.continuous_boundary_q(p[[2, 0, 1]], n[[2, 0, 1]], MU)
    assert abs(b.d_2t / a.d_2t - 1.0) > 0.1
    pa = cb.cartesian_product_q(p, n, MU)
    pb = cb.cartesian_product_q(p[[2, 0, 1]], n[[2, 0, 1]], MU)
    np.testing.assert_allclose(pa.torque_radius, pb.torque_radius, rtol=1e-9, atol=1e-15)


def test_symmetric_grasp_hits_the_division_guard():
    p, n = _equatorial()
    r = cb.continuous_boundary_q(p, n, MU)
    assert any("Eq. (20)" in w for w in r.warnings)
    assert any("pseudo-inverse" in w for w in r.warnings)
    assert np.isfinite(r.value) and r.value >= 0


def test_deterministic():
    p, n = _random_grasp(seed=4, m=3)
    a = cb.continuous_boundary_q(p, n, MU)
    b = cb.continuous_boundary_q(p, n, MU)
    assert a.value == b.value
    for k in a.subproblems:
        np.testing.assert_array_equal(a.subproblems[k].x, b.subproblems[k].x)
    assert cb.qhull_m_q(p, n, MU, 5).value == cb.qhull_m_q(p, n, MU, 5).value
    assert cb.cartesian_product_q(p, n, MU).value == cb.cartesian_product_q(p, n, MU).value


def test_center_and_torque_scale_enter_as_documented():
    p, n = _random_grasp(seed=1)
    c = np.array([0.01, -0.02, 0.005])
    a = cb.continuous_boundary_q(p + c, n, MU, center=c, torque_scale=2.0)
    b = cb.continuous_boundary_q(2.0 * p, n, MU)
    np.testing.assert_allclose(a.value, b.value, rtol=1e-9)


# ---------------------------------------------------------------------------
# The paper's model solved exactly, and the direction of its error
# ---------------------------------------------------------------------------
def test_product_set_closed_form_equatorial():
    rho = 0.05
    p, n = _equatorial(rho)
    r = cb.cartesian_product_q(p, n, MU)
    np.testing.assert_allclose(r.value, np.sqrt(3) * rho * MU, rtol=1e-9)
    np.testing.assert_allclose(r.torque_radius, np.sqrt(3) * rho * MU, rtol=1e-9)
    assert r.force_radius >= 0.43
    lo, hi = cb.product_set_bracket(p, n, MU, edges=48)
    assert lo - 1e-12 <= r.value <= hi + 1e-12


def test_product_set_closed_form_octahedral_torque():
    rho = 0.05
    p = rho * np.concatenate([np.eye(3), -np.eye(3)])
    r = cb.cartesian_product_q(p, -p / rho, MU)
    np.testing.assert_allclose(r.torque_radius, 4 * rho * MU, rtol=1e-9)
    np.testing.assert_allclose(r.value, 4 * rho * MU, rtol=1e-9)


def test_product_set_search_inside_hull_bracket():
    p, n = _TILTED_P, _TILTED_N
    r = cb.cartesian_product_q(p, n, MU)
    lo, hi = cb.product_set_bracket(p, n, MU, edges=48)
    assert 0 < lo <= r.value * (1 + 1e-9) and r.value <= hi * (1 + 1e-9)
    assert hi - lo < 0.01 * r.value


def test_product_set_overestimates_the_true_quality():
    # W_prod contains W_true = sum_i {(f, S_i f)}, so Q(W_prod) >= Q(W_true).
    # The circumscribed 7-pyramid bounds Q(W_true) from above; on the
    # equatorial grasp it is strictly below the product's sqrt(3) rho mu.
    rho = 0.05
    p, n = _equatorial(rho)
    true_hi = cb.qhull_m_q(p, n, MU, 7, include_zero=True, circumscribed=True).value
    true_lo = cb.qhull_m_q(p, n, MU, 7, include_zero=True).value
    prod = cb.cartesian_product_q(p, n, MU).value
    assert 0 < true_lo <= true_hi < 0.95 * prod
    # the paper's Algorithm-1 value is a lower-bound artefact, far below both
    paper = cb.continuous_boundary_q(p, n, MU).value
    assert paper < 0.1 * true_lo


def test_product_set_accepts_a_grasp_that_is_not_force_closure():
    true_hi = cb.qhull_m_q(_TILTED_P, _TILTED_N, MU, 8, include_zero=True,
                           circumscribed=True).value
    assert true_hi <= 1e-12                    # even the outer polytope has 0 on its boundary
    lo, _ = cb.product_set_bracket(_TILTED_P, _TILTED_N, MU, edges=48)
    assert lo > 5e-3                           # the product set holds a ball of 5 mm N


# ---------------------------------------------------------------------------
# Qhull-m baseline
# ---------------------------------------------------------------------------
def test_qhull_strategies_build_the_same_polytope():
    p, n = _random_grasp(seed=4, m=3)
    for zero in (False, True):
        a = cb.qhull_m_q(p, n, MU, 6, include_zero=zero, strategy="all")
        b = cb.qhull_m_q(p, n, MU, 6, include_zero=zero, strategy="incremental")
        assert a.status == b.status == "ok"
        np.testing.assert_allclose(a.value, b.value, rtol=1e-10, atol=1e-14)
        assert a.n_points == (6 + zero) ** 3 and b.n_points <= a.n_points


def test_qhull_facet_value_is_the_polytope_support_minimum():
    p, n = _equatorial()
    q = cb.qhull_m_q(p, n, MU, 6, include_zero=True)
    W = cb.primitive_wrenches(p, n, MU, 6)
    U = np.random.default_rng(0).normal(size=(20000, 6))
    U /= np.linalg.norm(U, axis=1, keepdims=True)
    h = np.sum(np.maximum(np.max(np.einsum("imk,sk->sim", W, U), axis=2), 0.0), axis=1)
    assert q.origin_inside and q.value > 0
    assert q.value <= np.min(h) + 1e-12        # inradius = min of the support function
    assert q.unsigned_value == pytest.approx(q.value, rel=1e-12)


def test_qhull_paper_normalisation_differs_from_linf0():
    # Unit normal force per finger (the paper's Qhull) is a subset of 0..1.
    p, n = _equatorial()
    linf = cb.qhull_m_q(p, n, MU, 6)
    linf0 = cb.qhull_m_q(p, n, MU, 6, include_zero=True)
    assert linf.value <= linf0.value + 1e-15
    lo = cb.qhull_m_q(p, n, MU, 6, include_zero=True).value
    hi = cb.qhull_m_q(p, n, MU, 6, include_zero=True, circumscribed=True).value
    assert lo <= hi


def _padded(grasps, width=5):
    """Stack grasps of 3..5 contacts into one masked batch (one engine compile)."""
    P = np.zeros((len(grasps), width, 3))
    N = np.tile([0.0, 0.0, 1.0], (len(grasps), width, 1))
    M = np.zeros((len(grasps), width), bool)
    for g, (p, n) in enumerate(grasps):
        k = len(p)
        P[g, :k], N[g, :k], M[g, :k] = p, n, True
        P[g, k:], N[g, k:] = p[0], n[0]          # finite filler, masked out
    return P, N, M


@pytest.mark.slow  # one engine compile (~20 s on 2 CPU cores)
def test_correct_value_sits_below_the_product_model_and_inside_qhull_bracket():
    # The correct value (exact cone, norm "linf": unit normal force per finger)
    # against the paper's pieces.  Inclusions W_linf c W_linf0 c W_prod give
    # Q_linf <= Q(W_prod); inscribed / circumscribed m-pyramids bracket Q_linf.
    import jax

    import gqjax

    # Up to 4 contacts: Qhull-m's explicit Minkowski sum has 8**m points,
    # and m = 5 (32768 points) takes minutes of Qhull; the benchmark runs it.
    grasps = [_equatorial(), (_TILTED_P, _TILTED_N), _random_grasp(seed=1),
              _random_grasp(seed=2, m=4, tilt=0.1)]
    P, N, M = _padded(grasps)
    # Under jit the driver solves once: the symmetric equatorial grasp
    # overflows the default buffers (CAPACITY, certified bounds 2.6% apart)
    # and is not re-solved in two larger programs; its bounds are what the
    # bracket below checks.
    model = gqjax.GraspModel(friction=MU, cone="exact", norm="linf")
    q = jax.jit(lambda p, n, m: gqjax.ferrari_canny(p, n, model, mask=m, tol=1e-4))(P, N, M)
    lower, upper = np.asarray(q.lower), np.asarray(q.upper)
    assert np.all(np.isfinite(lower)) and np.all(lower <= upper)
    # Traced calls never re-solve: the overflowing row keeps CAPACITY.
    assert int(q.status[0]) & gqjax.Status.CAPACITY
    fc = 0
    for g, (p, n) in enumerate(grasps):
        inner = cb.qhull_m_q(p, n, MU, 8, strategy="incremental")
        outer = cb.qhull_m_q(p, n, MU, 8, strategy="incremental", circumscribed=True)
        prod = cb.cartesian_product_q(p, n, MU)
        assert inner.value <= upper[g] + 1e-9, g
        assert lower[g] <= outer.value + 1e-9, g
        assert outer.value - inner.value < 0.2 * max(abs(inner.value), 1e-3), g
        # the paper's model over-estimates the correct value, by a margin here
        assert upper[g] < prod.value - 1e-3, g
        fc += bool(lower[g] > 0)
    assert 1 <= fc < len(grasps)     # both signs of the correct value occur


def test_single_contact_paper_value_is_positive_although_not_force_closure():
    # A single contact spans a 2-D wrench set: never force closure, Q <= 0
    # for every model, yet Algorithm 1 returns lb sqrt(1.01) > 0.
    p, n = [[0.1, 0.0, 0.0]], [[0.0, 0.0, 1.0]]
    q = cb.qhull_m_q(p, n, MU, 8)
    assert q.status == "degenerate" and q.value <= 0
    # nearest point: f = n, torque p x n = (0, -0.1, 0); |w| = sqrt(1.01)
    np.testing.assert_allclose(q.value, -np.sqrt(1.01), rtol=1e-9)
    assert cb.continuous_boundary_q(p, n, MU).value > 0


def test_qhull_signed_value_outside_is_minus_distance_flat_case():
    # Three coplanar contacts all pushing along +z: every wrench has force z
    # component 3 and torque x, y parts (sum p_i) x z = (0.03, 0, 0) (tangential
    # forces only add force x, y and torque z, which can cancel to 0 since each
    # hexagon contains its centre), so dist(0, P) = sqrt(9 + 0.03^2).  The set
    # is flat (force z is constant): no hull, but still the signed value.
    p = np.array([[0.03, 0.0, 0.0], [-0.03, 0.0, 0.0], [0.0, 0.03, 0.0]])
    n = np.tile([0.0, 0.0, 1.0], (3, 1))
    q = cb.qhull_m_q(p, n, MU, 6)
    assert q.status == "degenerate" and not q.origin_inside
    np.testing.assert_allclose(q.value, -np.sqrt(9 + 0.03**2), rtol=1e-9)


def test_qhull_signed_value_outside_matches_an_independent_qp():
    # A full-dimensional hull with the origin outside: value = -dist(0, P),
    # checked against NNLS on the simplex (sum-to-one row weighted heavily);
    # the facet violation and the paper's unsigned |b| are far from it.
    from scipy.optimize import nnls

    p, n = _random_grasp(seed=1)
    q = cb.qhull_m_q(p, n, MU, 6, strategy="all")
    assert q.status == "ok" and not q.origin_inside
    W = cb.primitive_wrenches(p, n, MU, 6)
    P = (W[0][:, None, None] + W[1][None, :, None] + W[2][None, None, :]).reshape(-1, 6)
    big = 1e4
    lam, _ = nnls(np.vstack([P.T, big * np.ones(len(P))]), np.r_[np.zeros(6), big],
                  maxiter=10000)
    lam /= lam.sum()
    np.testing.assert_allclose(-q.value, np.linalg.norm(P.T @ lam), rtol=1e-6)
    assert q.value < q.facet_value < 0 and q.facet_value > 0.1 * q.value
    assert q.unsigned_value > 0                 # the paper's |b| reading: a positive "Q"


def test_frames_match_project_convention():
    import jax.numpy as jnp

    from gqjax import tangent_frame

    n = np.random.default_rng(0).normal(size=(5, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    n = np.concatenate([n, [[0, 0, 1.0], [1.0, 0, 0], [0, -1.0, 0]]])
    R = cb.contact_frames(n)
    for i in range(len(n)):
        nn, t1, t2 = tangent_frame(jnp.asarray(n[i]))
        np.testing.assert_allclose(R[i], np.stack([t1, t2, nn], 1), atol=1e-12)


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("fn", [cb.continuous_boundary_q, cb.cartesian_product_q,
                                lambda p, n, mu, **k: cb.qhull_m_q(p, n, mu, 5, **k)])
def test_bad_input_raises_clear_errors(fn):
    p, n = _random_grasp(seed=1)
    with pytest.raises(ValueError, match="shape"):
        fn(p[:, :2], n, MU)
    with pytest.raises(ValueError, match="shape"):
        fn(p, n[:2], MU)
    with pytest.raises(ValueError, match="finite"):
        fn(np.where(np.eye(3, dtype=bool), np.nan, p), n, MU)
    with pytest.raises(ValueError, match="non-zero"):
        fn(p, np.concatenate([n[:2], np.zeros((1, 3))]), MU)
    with pytest.raises(ValueError, match="friction"):
        fn(p, n, 0.0)
    with pytest.raises(ValueError, match="friction"):
        fn(p, n, [0.3, 0.3, 0.3])
    with pytest.raises(ValueError, match="center"):
        fn(p, n, MU, center=[0.0, 0.0])


def test_bad_options_raise():
    p, n = _random_grasp(seed=1)
    with pytest.raises(ValueError, match="lower_bound"):
        cb.continuous_boundary_q(p, n, MU, lower_bound=0.0)
    with pytest.raises(ValueError, match="method"):
        cb.continuous_boundary_q(p, n, MU, method="fmincon")
    with pytest.raises(ValueError, match="m_edges"):
        cb.qhull_m_q(p, n, MU, 2)
    with pytest.raises(ValueError, match="m_edges"):
        cb.qhull_m_q(p, n, MU, True)
    with pytest.raises(ValueError, match="strategy"):
        cb.qhull_m_q(p, n, MU, 5, strategy="partial")
    with pytest.raises(ValueError, match="incremental"):
        cb.qhull_m_q(p, n, MU, 17, max_points=1000)


def test_flat_grasp_is_degenerate_not_a_crash():
    # two antipodal contacts: the wrench sum spans < 6 dimensions
    p = np.array([[0.05, 0, 0], [-0.05, 0, 0]])
    q = cb.qhull_m_q(p, -p / 0.05, MU, 5)
    assert q.status == "degenerate" and q.value == 0.0 and not q.origin_inside
    r = cb.continuous_boundary_q(p, -p / 0.05, MU)
    assert np.isfinite(r.value)
