"""Tests of the common-grasp search (seed 003, 3D-OCOG): gqjax.common_grasp.

Engine-backed tests share ONE compiled engine shape (float64, 3 contacts,
5-edge L1 cones, batches of SCORE_BATCH) so that the suite pays the engine's
compile once; everything else (enumeration, filters, features, join,
registry, classification) is tested without the solver.
"""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

import gqjax
from gqjax import common_grasp as cg
from gqjax.common_grasp import combinations, features, join
from gqjax.common_grasp import regions as surface

SCORE_BATCH = 128
MU = 1.15
K = 12
# One compiled shape per jitted stage for every end-to-end search below.
SEARCH_KW = dict(score_batch=SCORE_BATCH, enum_chunk=256, feature_batch=64, workers=1)


def _rotation(seed):
    return Rotation.random(random_state=seed).as_matrix()


def _random_grasps(rng, B, n, spread=0.03, noise=0.8):
    P = rng.normal(size=(B, n, 3)) * spread
    base = rng.normal(size=(B, 1, 3))
    N = base / np.linalg.norm(base, axis=-1, keepdims=True) + rng.normal(size=(B, n, 3)) * noise
    N /= np.linalg.norm(N, axis=-1, keepdims=True)
    return P, N


# ---------------------------------------------------------------------------
# Enumeration
# ---------------------------------------------------------------------------

@pytest.mark.parametrize("k,n", [(9, 3), (8, 4)])
def test_unrank_enumerates_every_combination_once(k, n):
    table = jnp.asarray(combinations.binomial_table(k, n, np.int32))
    total = combinations.count(k, n)
    idx = np.asarray(jax.jit(jax.vmap(lambda r: combinations.unrank(r, table)))(
        jnp.arange(total, dtype=jnp.int32)))
    assert idx.shape == (total, n)
    assert np.all(np.diff(idx, axis=1) > 0)
    assert {tuple(r) for r in idx.tolist()} == set(itertools.combinations(range(k), n))


def test_binomial_table_overflow_is_a_clear_error():
    with pytest.raises(ValueError, match="does not fit"):
        combinations.binomial_table(3000, 4, np.int32)


def test_filter_chunk_pads_past_the_last_rank():
    # Same shapes as the end-to-end searches below (k = K, chunk 256): one compile.
    table = jnp.asarray(combinations.binomial_table(K, 3, np.int32))
    N = jnp.asarray(np.tile([0.0, 0.0, 1.0], (K, 1)))
    total = math.comb(K, 3)
    idx, inside, keep3, keepb = combinations.filter_chunk(
        jnp.int32(total - 20), jnp.int32(total), table, N, jnp.asarray(MU),
        jnp.asarray(-np.inf), chunk=256, norm="l1")
    assert int(np.sum(np.asarray(inside))) == 20
    # Identical normals lie in a half-space: Theorem 3 rejects every grasp.
    assert not np.any(np.asarray(keep3)[np.asarray(inside)])


# ---------------------------------------------------------------------------
# Theorem 3 and the force bound
# ---------------------------------------------------------------------------

_lemma2 = jax.jit(combinations.lemma2_holds)
_lemma3 = jax.jit(combinations.lemma3_holds)


def test_lemma2_on_hand_made_normals():
    mu = jnp.asarray(MU)
    z = jnp.array([0.0, 0.0, 1.0])
    assert not bool(_lemma2(z, z, z, mu))
    # Three coplanar normals 120 degrees apart: tips' plane through the origin.
    a = [jnp.array([math.cos(t), math.sin(t), 0.0]) for t in (0, 2 * math.pi / 3,
                                                              4 * math.pi / 3)]
    assert bool(_lemma2(*a, mu))
    # Normals tilted 60 degrees out of a plane: theta = 60 deg > atan(1.15) = 49 deg.
    t = math.radians(60)
    b = [jnp.array([math.cos(t) * v[0], math.cos(t) * v[1], math.sin(t)]) for v in a]
    assert not bool(_lemma2(*b, mu))
    # Tilted 40 degrees: the cones reach across.
    t = math.radians(40)
    c = [jnp.array([math.cos(t) * v[0], math.cos(t) * v[1], math.sin(t)]) for v in a]
    assert bool(_lemma2(*c, mu))


def test_lemma3_on_hand_made_normals():
    tet = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float) / math.sqrt(3)
    assert bool(_lemma3(*jnp.asarray(tet)))
    half = np.array([[0, 0, 1], [1, 0, 1], [0, 1, 1], [-1, -1, 2]], float)
    half /= np.linalg.norm(half, axis=1, keepdims=True)
    assert not bool(_lemma3(*jnp.asarray(half)))
    # Coplanar tips (two pairs of equal normals) in a half-space: fails.
    ab = np.array([[0, 0, 1], [0, 0, 1], [1, 0, 0], [1, 0, 0]], float)
    assert not bool(_lemma3(*jnp.asarray(ab)))


def _cones_separable(normals, mu, edges=5):
    """LP: some u != 0 with u . f <= 0 for every pyramid edge (no positive span of R^3)."""
    fs = []
    for nrm in normals:
        k = int(np.argmin(np.abs(nrm)))
        e = np.eye(3)[k]
        t1 = e - e.dot(nrm) * nrm
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(nrm, t1)
        for j in range(edges):
            a = 2 * math.pi * j / edges
            fs.append(nrm + mu * (math.cos(a) * t1 + math.sin(a) * t2))
    F = np.array(fs)
    res = linprog(np.zeros(3), A_ub=F, b_ub=np.zeros(len(F)), A_eq=F.sum(0)[None],
                  b_eq=[-1.0], bounds=[(None, None)] * 3, method="highs")
    return res.status == 0


def test_theorem3_rejects_only_separable_cones():
    n = 4
    rng = np.random.default_rng(7 + n)
    _, N = _random_grasps(rng, 150, n, noise=0.5)
    keep = np.asarray(jax.jit(jax.vmap(lambda x: combinations.theorem3_keep(x, jnp.asarray(MU))))(
        jnp.asarray(N)))
    rejected = np.nonzero(~keep)[0]
    assert len(rejected) > 30
    for i in rejected:
        assert _cones_separable(N[i], MU), i


def test_filters_are_sound_against_the_engine():
    """Theorem 3 rejects no force-closure grasp; the force bound is >= Q."""
    rng = np.random.default_rng(3)
    # Contacts on a sphere with roughly inward normals: many force-closure grasps,
    # and, with wider noise, many that Theorem 3 rejects.
    P = rng.normal(size=(SCORE_BATCH, 3, 3))
    P = 0.03 * P / np.linalg.norm(P, axis=-1, keepdims=True)
    noise = np.where(np.arange(SCORE_BATCH) % 2 == 0, 0.2, 1.5)[:, None, None]
    N = -P / 0.03 + rng.normal(size=P.shape) * noise
    N /= np.linalg.norm(N, axis=-1, keepdims=True)
    model = cg.seed_model()
    q = gqjax.ferrari_canny(P, N, model, chunk_size=SCORE_BATCH)
    v = np.asarray(q.value)
    keep = np.asarray(jax.jit(jax.vmap(lambda x: combinations.theorem3_keep(x, MU)))(
        jnp.asarray(N)))
    bound = np.asarray(jax.jit(jax.vmap(lambda x: combinations.force_bound(x, MU)))(
        jnp.asarray(N)))
    assert np.sum(~keep) > 10 and np.sum(v > 0) > 10
    assert np.all(v[~keep] <= 1e-9)
    assert np.all(bound >= v - 1e-9)
    # Theorem 3 is the bound's "<= 0" case for three fingers.
    assert np.all(bound[~keep] <= 1e-9)


# ---------------------------------------------------------------------------
# Feature vectors (Algorithm 1)
# ---------------------------------------------------------------------------

FEATURE_BATCH = 64


def _canonical(points, normals):
    """grasp_features on a batch padded to FEATURE_BATCH rows (one compile per n)."""
    parts = []
    for s in range(0, len(points), FEATURE_BATCH):
        P, N = points[s:s + FEATURE_BATCH], normals[s:s + FEATURE_BATCH]
        B = len(P)
        P = np.concatenate([P, np.repeat(P[:1], FEATURE_BATCH - B, 0)])
        N = np.concatenate([N, np.repeat(N[:1], FEATURE_BATCH - B, 0)])
        gf = features.grasp_features(jnp.asarray(P), jnp.asarray(N), jnp.asarray(1e-12))
        parts.append([np.asarray(x)[:B] for x in gf])
    return features.GraspFeatures(*[np.concatenate(x) for x in zip(*parts)])


@pytest.mark.parametrize("n", [3, 4])
def test_features_are_invariant_to_rigid_motion(n):
    rng = np.random.default_rng(n)
    P, N = _random_grasps(rng, 64, n)
    ref = _canonical(P, N)
    assert np.all(np.asarray(ref.valid).sum(axis=1) == 1)
    for seed in range(3):
        R = _rotation(seed)
        t = rng.normal(size=3)
        moved = _canonical(P @ R.T + t, N @ R.T)
        np.testing.assert_array_equal(np.asarray(moved.valid), np.asarray(ref.valid))
        v = np.asarray(ref.valid)
        np.testing.assert_allclose(np.asarray(moved.features)[v], np.asarray(ref.features)[v],
                                   atol=1e-9)
        np.testing.assert_allclose(np.asarray(moved.local_normals)[v],
                                   np.asarray(ref.local_normals)[v], atol=1e-9)
    assert np.asarray(ref.features).shape[-1] == features.feature_dim(n) == 5 * n - 6


def test_three_finger_features_match_equations_15_to_26():
    rng = np.random.default_rng(11)
    P, N = _random_grasps(rng, 50, 3)
    gf = _canonical(P, N)
    v = np.asarray(gf.valid)
    f = np.asarray(gf.features)[v]
    order = np.asarray(gf.order)[v]
    for row, o, p, nr in zip(f, order, P, N):
        p1, p2, p3 = p[o]
        d1 = np.linalg.norm(p2 - p1)
        assert d1 >= max(np.linalg.norm(p3 - p1), np.linalg.norm(p3 - p2)) - 1e-12
        acos = lambda x: math.acos(max(-1.0, min(1.0, x)))  # noqa: E731
        g1 = acos(np.dot(p3 - p1, p2 - p1) / np.linalg.norm(p3 - p1) / d1)        # Eq. 16
        g2 = acos(np.dot(p1 - p2, p3 - p2) / d1 / np.linalg.norm(p3 - p2))        # Eq. 17
        nf = np.cross(p2 - p1, p3 - p1)
        nf /= np.linalg.norm(nf)
        assert g1 >= g2
        pts = [p1, p2, p3]
        expect = [g1, g2, d1]
        nn = nr[o]
        expect += [acos(np.dot(nn[i], nf)) for i in range(3)]                     # Eq. 24
        for i in range(3):                                                         # Eq. 25
            a = pts[(i + 1) % 3] - pts[i]
            a /= np.linalg.norm(a)
            c = np.cross(nn[i], nf)
            c /= np.linalg.norm(c)
            sgn = np.sign(np.dot(np.cross(c, a), nf))
            expect.append(math.pi / 2 - sgn * acos(np.dot(c, a)))
        np.testing.assert_allclose(row, expect, atol=1e-9)


def test_normals_are_recovered_from_their_angles():
    rng = np.random.default_rng(5)
    P, N = _random_grasps(rng, 40, 3)
    gf = _canonical(P, N)
    v = np.asarray(gf.valid)
    rec = join.normals_from_features3(np.asarray(gf.features)[v])
    np.testing.assert_allclose(rec, np.asarray(gf.local_normals)[v], atol=1e-9)


def test_four_finger_device_path_matches_the_qhull_algorithm():
    rng = np.random.default_rng(9)
    P, N = _random_grasps(rng, 40, 4)
    gf = _canonical(P, N)
    for b in range(len(P)):
        host = features.features_general(P[b], N[b])
        assert host is not None
        f, order, chain = host
        p = int(np.nonzero(np.asarray(gf.valid[b]))[0][0])
        np.testing.assert_array_equal(np.asarray(gf.order[b, p]), order)
        np.testing.assert_allclose(np.asarray(gf.features[b, p]), f, atol=1e-9)
        assert len(chain) == 2 and len(f) == 14


def test_five_finger_features_are_invariant_and_19_dimensional():
    rng = np.random.default_rng(2)
    done = 0
    for _ in range(20):
        P, N = _random_grasps(rng, 1, 5)
        a = features.features_general(P[0], N[0])
        if a is None:        # a contact inside the others' hull: no polytope
            continue
        R = _rotation(done)
        b = features.features_general(P[0] @ R.T + 1.0, N[0] @ R.T)
        assert len(a[0]) == features.feature_dim(5) == 19
        np.testing.assert_allclose(a[0], b[0], atol=1e-9)
        np.testing.assert_array_equal(a[1], b[1])
        done += 1
    assert done >= 5


def test_tied_orders_give_one_vector_each():
    eq = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5, math.sqrt(3) / 2, 0.0]])
    nrm = np.tile([0.0, 0.0, 1.0], (3, 1))
    gf = features.grasp_features(*[jnp.asarray(np.repeat(x[None], FEATURE_BATCH, 0))
                                   for x in (eq, nrm)], jnp.asarray(1e-9))
    assert int(np.asarray(gf.valid)[0].sum()) == 6
    gen = eq + np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.05, 0]])
    gf = features.grasp_features(*[jnp.asarray(np.repeat(x[None], FEATURE_BATCH, 0))
                                   for x in (gen, nrm)], jnp.asarray(1e-9))
    assert int(np.asarray(gf.valid)[0].sum()) == 1


def test_collinear_contacts_have_no_feature_vector():
    P = np.array([[[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]]])
    N = np.tile([0.0, 1.0, 0.0], (1, 3, 1))
    assert not _canonical(P, N).valid.any()


# ---------------------------------------------------------------------------
# IsSimilar (Eqs. 27-28)
# ---------------------------------------------------------------------------

def test_is_similar_tolerances():
    tol = join.Tolerances(edge=0.04, alpha=0.5)
    assert tol.normal_angle(MU) == pytest.approx(math.atan(MU))
    rng = np.random.default_rng(4)
    P, N = _random_grasps(rng, 1, 3)
    gf = _canonical(P, N)
    p = int(np.nonzero(np.asarray(gf.valid[0]))[0][0])
    f = np.asarray(gf.features[0, p])
    for s, same in ((1.03, True), (1.05, False)):
        g = f.copy()
        g[2] *= s
        assert join.is_similar(f, g, tol, MU) is same
    lim = tol.normal_angle(MU)
    for dphi, same in ((0.98 * lim, True), (1.02 * lim, False)):
        g = f.copy()
        g[3] = f[3] + dphi if f[3] + dphi < math.pi else f[3] - dphi
        assert join.is_similar(f, g, tol, MU) is same
    g = f.copy()
    g[0] += 0.9 * tol.angle_tol
    assert join.is_similar(f, g, tol, MU)
    g[0] += 0.2 * tol.angle_tol
    assert not join.is_similar(f, g, tol, MU)


def test_embedded_similarity_equals_algorithm5():
    rng = np.random.default_rng(8)
    tol = join.Tolerances()
    space = join.Space(3, MU, tol)
    P, N = _random_grasps(rng, 200, 3, noise=0.3)
    gf = _canonical(P, N)
    v = np.asarray(gf.valid)
    F = np.asarray(gf.features)[v]
    LN = np.asarray(gf.local_normals)[v]
    # Perturb near every tolerance boundary.
    G = F.copy()
    G[:, 0] += rng.uniform(-1.3, 1.3, len(G)) * tol.angle_tol
    G[:, 2] *= np.exp(rng.uniform(-1.3, 1.3, len(G)) * tol.log_tol)
    G[:, 3:6] += rng.uniform(-0.6, 0.6, (len(G), 3)) * tol.normal_angle(MU)
    G[:, 3:6] = np.clip(G[:, 3:6], 0, math.pi)
    LG = join.normals_from_features3(G)
    emb = space.similar(space.embed(F, LN), space.embed(G, LG))
    ref = np.array([join.is_similar(a, b, tol, MU) for a, b in zip(F, G)])
    assert 0 < ref.sum() < len(ref)
    np.testing.assert_array_equal(emb, ref)


def test_tolerances_reject_bad_values():
    with pytest.raises(ValueError, match="alpha"):
        join.Tolerances(alpha=1.5)
    with pytest.raises(ValueError, match="edge"):
        join.Tolerances(edge=0.0)


# ---------------------------------------------------------------------------
# Similarity join and registry (Algorithms 4 and 6)
# ---------------------------------------------------------------------------

def _clustered_sets(rng, space, q, per, centers=12):
    S = space.shape_dim
    cs = rng.uniform(0, 6, (centers, S))
    cn = rng.normal(size=(centers, 3, 3))
    cn /= np.linalg.norm(cn, axis=-1, keepdims=True)
    sets = []
    for _ in range(q):
        pick = rng.integers(0, centers, per)
        sh = cs[pick] + rng.normal(size=(per, S)) * 0.45
        nr = cn[pick] + rng.normal(size=(per, 3, 3)) * 0.2
        nr /= np.linalg.norm(nr, axis=-1, keepdims=True)
        sets.append(np.concatenate([sh, nr.reshape(per, 9) / space.chord], axis=1))
    return sets


def _reference_registry(space, sets, pairs):
    """Algorithm 6, one pair at a time, with brute-force (L-inf) nearest neighbours."""
    Z, members, assign = [], [], []
    for i, j, a, b in pairs:
        for x, y in zip(a, b):
            v = space.renormalize(0.5 * (sets[i][x] + sets[j][y])[None])[0]
            best, bd = -1, math.inf
            for z, u in enumerate(Z):
                d = np.abs(v - u).max()
                if d < bd and space.similar(v, u):
                    best, bd = z, d
            if best < 0:
                Z.append(v)
                members.append(np.zeros(len(sets), bool))
                best = len(Z) - 1
            members[best][[i, j]] = True
            assign.append(best)
    return np.array(Z), np.array(members), np.array(assign)


def test_join_and_blocked_registry_match_the_sequential_algorithm():
    rng = np.random.default_rng(12)
    space = join.Space(3, MU, join.Tolerances())
    sets = _clustered_sets(rng, space, 3, 40)
    pairs = join.join_pairs(space, sets, knn=1000, workers=1)
    # Algorithm 4's NearestNeighbor + IsSimilar, brute force.
    for i, j, a, b in pairs:
        for x in range(len(sets[i])):
            d = np.abs(sets[j] - sets[i][x]).max(axis=1)
            ok = space.similar(sets[i][x][None], sets[j])
            if x in set(a.tolist()):
                assert b[list(a).index(x)] == np.nonzero(ok)[0][np.argmin(d[ok])]
            else:
                assert not ok.any()
    assert sum(len(a) for _, _, a, _ in pairs) > 40
    Z, M, A = _reference_registry(space, sets, pairs)
    for block in (1, 7, 1000):
        reg = join.Registry(space, len(sets), knn=1000, workers=1)
        got = []
        for i, j, a, b in pairs:
            for s in range(0, len(a), block):
                aa, bb = a[s:s + block], b[s:s + block]
                V = space.renormalize(0.5 * (sets[i][aa] + sets[j][bb]))
                got.append(reg.insert(V, i, j, aa, bb))
        np.testing.assert_array_equal(np.concatenate(got), A)
        np.testing.assert_allclose(reg.vectors, Z, atol=1e-12)
        np.testing.assert_array_equal(reg.members, M)


def test_identical_sets_pair_every_row():
    rng = np.random.default_rng(1)
    space = join.Space(3, MU, join.Tolerances())
    s = _clustered_sets(rng, space, 1, 50, centers=50)[0]
    reg = join.build_registry(space, [s, s.copy()], knn=8, workers=1)
    assert reg.pair_counts[(0, 1)] == 50
    assert reg.members.all()


# ---------------------------------------------------------------------------
# Classification (Algorithm 7)
# ---------------------------------------------------------------------------

def test_cover_of_the_papers_example():
    u = np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0, 1, 1, 1], [1, 0, 1, 0], [1, 1, 1, 1]], bool)
    c = cg.classify(u, np.array([0.5, 0.4, 0.3, 0.6, 0.2]))
    assert c.entries.tolist() == [4] and c.exact
    c = cg.classify(u[:4], np.array([0.5, 0.4, 0.3, 0.6]))
    # Two 2-covers: {u1, u3} (min 0.3) and {u2, u4} (min 0.4): quality breaks the tie.
    assert sorted(c.entries.tolist()) == [1, 3]
    assert c.min_quality == pytest.approx(0.4)
    assert c.assignment.tolist() == [3, 1, 3, 1]


def test_exact_cover_is_minimal_and_greedy_is_not():
    u = np.zeros((3, 6), bool)
    u[0, [0, 1, 2, 3]] = True
    u[1, [0, 1, 4]] = True
    u[2, [2, 3, 5]] = True
    q = np.array([0.9, 0.5, 0.5])
    assert len(cg.classify(u, q).entries) == 2
    greedy = cg.classify(u, q, exact_max_q=0)
    assert not greedy.exact and len(greedy.entries) == 3


def test_exact_cover_matches_brute_force():
    rng = np.random.default_rng(0)
    for trial in range(20):
        S, q = 9, 5
        m = rng.random((S, q)) < 0.35
        qual = rng.random(S)
        c = cg.classify(m, qual)
        cov = m.any(0)
        best = None
        for size in range(1, S + 1):
            for sub in itertools.combinations(range(S), size):
                if np.array_equal(m[list(sub)].any(0), cov):
                    val = qual[list(sub)].min()
                    best = val if best is None else max(best, val)
            if best is not None:
                break
        if not cov.any():
            assert len(c.entries) == 0
            continue
        assert len(c.entries) == size
        assert np.array_equal(m[c.entries].any(0), cov)
        assert c.min_quality == pytest.approx(best)
        assert set(c.uncovered) == set(np.nonzero(~cov)[0].tolist())


# ---------------------------------------------------------------------------
# Objects, regions
# ---------------------------------------------------------------------------

def test_reduction_gives_k_inward_normals():
    box = trimesh.creation.box((0.06, 0.04, 0.1))
    obj = surface.as_object(box, 0)
    p, n = surface.reduce_surface(obj, 50)
    assert p.shape == (50, 3) and n.shape == (50, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    # Inward: the normal points from the surface towards the centre.
    assert np.all(np.sum(n * (0.0 - p), axis=1) > 0)


def test_decimation_reduces_to_k_vertices():
    pytest.importorskip("fast_simplification")
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.04)     # 642 vertices
    for k in (100, 700):                                                  # decimate / subdivide
        p, n = surface.reduce_surface(surface.as_object(sphere, 0), k, method="decimate")
        assert p.shape == (k, 3)
        np.testing.assert_allclose(np.linalg.norm(p, axis=1), 0.04, rtol=0.1)
        assert np.all(np.sum(n * p, axis=1) < 0)                          # inward


def test_forbidden_and_allowed_regions():
    box = trimesh.creation.box((0.06, 0.04, 0.1))
    obj = cg.GraspObject(box, forbidden=[cg.HalfSpace([0, 0, 1], 0.0)])
    p, _ = surface.reduce_surface(surface.as_object(obj, 0), 30)
    assert len(p) == 30 and np.all(p[:, 2] < 0)
    obj = cg.GraspObject(box, allowed=[cg.Sphere([0.03, 0, 0], 0.015)])
    p, _ = surface.reduce_surface(surface.as_object(obj, 0), 10)
    assert np.all(np.linalg.norm(p - [0.03, 0, 0], axis=1) <= 0.015)
    regions = cg.regions_of(box, [cg.Box([-1, -1, 0.0], [1, 1, 1]),
                                  cg.Box([-1, -1, -1], [1, 1, 0.0])], name="box")
    assert [r.name for r in regions] == ["box/0", "box/1"]
    np.testing.assert_allclose(regions[0].center, regions[1].center)
    with pytest.raises(ValueError, match="no contact candidate"):
        surface.reduce_surface(surface.as_object(cg.GraspObject(
            box, allowed=[cg.Sphere([1, 1, 1], 0.01)]), 0), 10)


def test_bad_arguments_raise_value_errors():
    box = trimesh.creation.box((0.06, 0.04, 0.1))
    with pytest.raises(ValueError, match="at least two"):
        cg.search([box], 3)
    with pytest.raises(ValueError, match="n_fingers"):
        cg.search([box, box], 2)
    with pytest.raises(ValueError, match="forces"):
        cg.search([box, box], 3, forces="newton")
    with pytest.raises(ValueError, match="filters"):
        cg.search([box, box], 3, filters=("magic",))
    with pytest.raises(ValueError, match="scalar friction"):
        cg.search([box, box], 3, gqjax.GraspModel(friction=np.array([1.0, 1.0, 1.0]), cone=5))
    with pytest.raises(ValueError, match="reduction"):
        cg.search([box, box], 3, reduction="magic")


# ---------------------------------------------------------------------------
# End to end (engine)
# ---------------------------------------------------------------------------

def _moved(mesh, seed):
    T = np.eye(4)
    T[:3, :3] = _rotation(seed)
    T[:3, 3] = [0.2, -0.1, 0.05]
    m = mesh.copy()
    m.apply_transform(T)
    return m


@pytest.fixture(scope="module")
def box_run():
    box = trimesh.creation.box((0.06, 0.04, 0.1))
    scaled = box.copy()
    scaled.apply_scale(1.1)
    objs = [cg.GraspObject(box, "box"), cg.GraspObject(box.copy(), "twin"),
            cg.GraspObject(_moved(box, 3), "moved"), cg.GraspObject(scaled, "scaled"),
            cg.GraspObject(trimesh.creation.cylinder(0.025, 0.1, sections=24), "cylinder")]
    return cg.search(objs, 3, vertices=K, **SEARCH_KW)


def test_the_same_object_twice_shares_its_grasps(box_run):
    r = box_run
    box, twin = r.sets[0], r.sets[1]
    assert len(box) > 10
    assert len(twin) == len(box)
    np.testing.assert_array_equal(twin.contacts, box.contacts)
    assert r.stats["pairs"]["box|twin"] == len(box)
    # Its twin realises every registry row the box is in (the pair (box, twin) is
    # joined first, so each box grasp starts a row that the twin shares).
    assert np.all(r.members[r.members[:, 0], 1])
    # A rigidly moved copy: the same candidates and features, but gqjax's pyramid
    # edges follow the world axes (tangent-frame rule), so qualities near Q_d
    # move a little; nearly all grasps are still shared.
    shared = r.stats["pairs"]["box|moved"]
    assert shared >= 0.8 * len(box)
    assert r.members[:, [0, 1, 2]].all(axis=1).any()


def test_a_scaled_copy_beyond_the_tolerance_shares_nothing(box_run):
    r = box_run
    assert len(r.sets[3]) > 0
    for other in ("box", "twin", "moved"):
        assert r.stats["pairs"][f"{other}|scaled"] == 0
    assert not np.any(r.members[:, 3] & r.members[:, 0])


def test_result_contract(box_run):
    r = box_run
    S, q, n = r.contacts.shape
    assert q == 5 and n == 3 and r.members.shape == (S, q) and r.members.dtype == bool
    assert r.features.shape == (S, 9)
    assert r.design_points.shape == (S, 3, 3)
    assert r.quality.shape == (S, q)
    assert np.all(r.members.sum(axis=1) >= 2)
    assert np.all((r.contacts >= 0) == r.members[:, :, None])
    assert np.all(np.isfinite(r.quality[r.members]))
    assert np.all(r.quality[r.members] >= 0.1)
    np.testing.assert_allclose(r.entry_quality, np.where(r.members, r.quality, np.inf).min(1))
    for oi, s in enumerate(r.sets):
        m = r.members[:, oi]
        np.testing.assert_array_equal(r.points[m, oi], s.vertices[r.contacts[m, oi]])
        assert np.all(s.quality >= 0.1)
        assert s.features.shape == (len(s), 9)
        st = s.stats
        assert st["combinations"] == math.comb(K, 3)
        assert st["scored"] + st["rejected_theorem3"] + st["rejected_bound"] == math.comb(K, 3)
    # The cover covers every coverable object; the assignment uses cover rows.
    cov = r.members.any(axis=0)
    assert np.array_equal(r.members[r.cover].any(axis=0), cov)
    for oi in range(q):
        assert (r.assignment[oi] in r.cover.tolist()) == bool(cov[oi])
    for stage in ("surface", "enumerate", "score", "features", "join", "registry",
                  "classify", "total"):
        assert stage in r.timings
    best = r.best()
    assert best is None or r.members[best].all()


def test_filters_do_not_change_the_kept_grasps():
    box = trimesh.creation.box((0.06, 0.04, 0.1))
    cyl = trimesh.creation.cylinder(0.025, 0.1, sections=24)
    a = cg.search([box, cyl], 3, vertices=K, **SEARCH_KW)
    b = cg.search([box, cyl], 3, vertices=K, filters=(), **SEARCH_KW)
    for sa, sb in zip(a.sets, b.sets):
        assert sa.stats["rejected_theorem3"] + sa.stats["rejected_bound"] > 0
        assert sb.stats["scored"] == math.comb(K, 3)
        np.testing.assert_array_equal(sa.contacts, sb.contacts)
        np.testing.assert_allclose(sa.quality, sb.quality, atol=1e-12)


def test_two_regions_of_one_object_share_a_grasp():
    box = trimesh.creation.box((0.06, 0.04, 0.1))
    regions = cg.regions_of(box, [cg.HalfSpace([0, 0, 1], 0.0), cg.HalfSpace([0, 0, -1], 0.0)],
                            name="box")
    r = cg.search(regions, 3, vertices=K, **SEARCH_KW)
    assert r.objects == ["box/0", "box/1"]
    assert np.all(r.sets[0].vertices[:, 2] >= 0) and np.all(r.sets[1].vertices[:, 2] <= 0)
    best = r.best()
    assert best is not None and r.members[best].all()
    assert r.cover.tolist() == [best] and len(r.common()) >= 1
    # The two realisations of the common grasp are near each other (each is within
    # the tolerances of a pair whose mean matched the registry row).
    f0 = features.features3_ordered(jnp.asarray(r.points[best, 0]),
                                    jnp.asarray(r.normals[best, 0]))
    f1 = features.features3_ordered(jnp.asarray(r.points[best, 1]),
                                    jnp.asarray(r.normals[best, 1]))
    tol = join.Tolerances()
    assert abs(math.log(float(f0[2]) / float(f1[2]))) <= 3 * tol.log_tol


def test_no_grasp_reaches_q_min():
    box = trimesh.creation.box((0.06, 0.04, 0.1))
    cyl = trimesh.creation.cylinder(0.025, 0.1, sections=24)
    r = cg.search([box, cyl], 3, vertices=K, q_min=50.0, **SEARCH_KW)
    assert [len(s) for s in r.sets] == [0, 0]
    assert r.members.shape == (0, 2) and r.contacts.shape == (0, 2, 3)
    assert len(r.cover) == 0 and r.uncovered == (0, 1) and r.best() is None
    assert r.assignment.tolist() == [-1, -1]
