"""Frame-invariant grasp feature vectors (seed 003, Section 4.1, Algorithm 1).

A grasp of ``n`` contacts ``p_i`` with normals ``n_i`` becomes a vector of
``d = 5n - 6`` numbers: ``3n - 6`` for the shape of the contacts' polytope
(Proposition 2) and two angles per normal.

Three fingers (Example 2, Eqs. 15-17 and 24-26), ``d = 9``::

    e = (gamma_1, gamma_2, d_1, phi_1, phi_2, phi_3, theta_1, theta_2, theta_3)

``d_1`` is the longest edge ``p_1 p_2``, ``gamma_1, gamma_2`` the triangle's
angles at ``p_1`` and ``p_2``, ``phi_i`` the angle of ``n_i`` with the
triangle normal ``n^f = (p_2 - p_1) x (p_3 - p_1) / |.|`` and ``theta_i`` the
angle of the normal's in-plane projection, measured about ``n^f`` from the
edge direction ``a_{i,i+1}`` (``a_{3,1}`` for i = 3).  Eq. 25 writes it with
a sign and an arc cosine; it equals ``atan2(n . (n^f x a), n . a)`` taken in
``(-pi/2, 3pi/2]``, which is how it is computed here (robust when ``n`` is
nearly parallel to ``n^f``).

Four or more fingers (Algorithm 1, Example 1, Eqs. 15-23)::

    e = (g_1^1, g_1^2, d_1, g_2^1, g_2^2, v_2, ..., g_{n-2}^1, g_{n-2}^2, v_{n-2},
         phi_1^1, phi_1^2, ..., phi_n^1, phi_n^2)

along a chain of ``n - 2`` adjacent triangles of the contacts' convex hull,
starting from the largest one; ``v_i`` is the angle between consecutive
triangle normals and ``phi_i^1, phi_i^2`` the angles of ``n_i`` with the
normals of ``t_1`` and ``t_2`` (Algorithm 1, steps 29-31).

Choices the paper leaves open, fixed here (documented for reproducibility):

* The order of the longest edge's endpoints: ``v_1`` is the one with the
  larger angle (``gamma_1 >= gamma_2``, as in the paper's Eq. 31).
* The second triangle is the one across edge ``v_1 v_3`` of ``t_1``
  (Algorithm 1, steps 24-25; Example 1 uses ``p_2 p_3`` with other labels).
* Triangle normals are normalised (step 13 divides by the product of the edge
  lengths, which is a unit vector only for right angles).
* Finger ``i`` is the i-th vertex visited by the chain (``v_1, v_2, v_3`` of
  ``t_1``, then each new triangle's third vertex); finger ``i`` on every
  object maps to the same gripper finger.
* Ties (equal longest edges or areas, ``gamma_1 = gamma_2``) within
  ``tie_rtol`` give one feature vector per tied order, as the paper does for
  equal areas "within the floating point error".

Besides ``e``, every grasp gets its *design*: the contact points and normals
in the grasp's own frame (origin ``p_1``, x along ``p_1 -> p_2``, z along the
normal of ``t_1``).  The design is what the gripper is built from, what
Eq. 28 compares (the two angles per normal of ``n >= 4`` leave a mirror
ambiguity), and what registry vectors are averaged in.

Per-grasp functions take ONE grasp; :func:`grasp_features` vmaps them.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults

# The degenerate-triangle tolerance lives in gqjax.defaults
# (FEATURE_DEGENERATE_AREA_RTOL).


def feature_dim(n: int) -> int:
    """``d = 5n - 6`` (Eq. 14)."""
    return 5 * int(n) - 6


def shape_dim(n: int) -> int:
    """``3n - 6`` polytope-shape components (Proposition 2); 3 for n = 3."""
    return 3 * int(n) - 6 if n > 3 else 3


def length_index() -> int:
    """Index of the only length, ``d_1``, in every feature vector."""
    return 2


def _unit(v):
    nv = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True))
    return v / jnp.where(nv > 0, nv, 1.0)


def _angle(u, v):
    """Angle between two vectors in [0, pi] (atan2 form: accurate near 0, pi)."""
    c = jnp.cross(u, v)
    return jnp.arctan2(jnp.sqrt(jnp.sum(c * c, axis=-1)), jnp.sum(u * v, axis=-1))


def _frame(p1, p2, p3):
    """Grasp frame rows (x, y, z): x along p1->p2, z the normal of (p1, p2, p3)."""
    x = _unit(p2 - p1)
    z = _unit(jnp.cross(p2 - p1, p3 - p1))
    y = jnp.cross(z, x)
    return jnp.stack([x, y, z])


def _in_plane_angle(nrm, nf, a):
    """Eq. 25's theta: angle of nrm's projection about nf from a, in (-pi/2, 3pi/2]."""
    b = jnp.cross(nf, a)
    t = jnp.arctan2(jnp.sum(nrm * b), jnp.sum(nrm * a))
    return jnp.where(t <= -jnp.pi / 2, t + 2 * jnp.pi, t)


# ---------------------------------------------------------------------------
# Fixed-order features (one grasp)
# ---------------------------------------------------------------------------

def features3_ordered(points, normals):
    """Eqs. 15-17, 24-26 for three contacts already in canonical order.

    Args:
      points: (3, 3) contacts ``p_1, p_2, p_3`` (``p_1 p_2`` the longest edge).
      normals: (3, 3) unit inward normals.
    Returns:
      (9,) feature vector (Eq. 26).
    """
    p1, p2, p3 = points[0], points[1], points[2]
    d1 = jnp.sqrt(jnp.sum((p2 - p1) ** 2))
    g1 = _angle(p3 - p1, p2 - p1)
    g2 = _angle(p1 - p2, p3 - p2)
    nf = _unit(jnp.cross(p2 - p1, p3 - p1))
    phi = jnp.stack([_angle(normals[i], nf) for i in range(3)])
    edges = (_unit(p2 - p1), _unit(p3 - p2), _unit(p1 - p3))
    theta = jnp.stack([_in_plane_angle(normals[i], nf, edges[i]) for i in range(3)])
    return jnp.concatenate([jnp.stack([g1, g2, d1]), phi, theta])


def features4_ordered(points, normals):
    """Algorithm 1 / Eqs. 15-23 for four contacts already in canonical order.

    Triangles: ``t_1 = (p_1, p_2, p_3)`` and ``t_2 = (p_1, p_3, p_4)`` (across
    edge ``v_1 v_3``, consistently oriented with ``t_1``).

    Args:
      points: (4, 3); normals: (4, 3) unit inward normals.
    Returns:
      (14,) feature vector (Eq. 23's layout).
    """
    p = points
    d1 = jnp.sqrt(jnp.sum((p[1] - p[0]) ** 2))
    g11 = _angle(p[1] - p[0], p[2] - p[0])
    g12 = _angle(p[0] - p[1], p[2] - p[1])
    n1 = _unit(jnp.cross(p[1] - p[0], p[2] - p[0]))
    # t_2: v1 = p1, v2 = p3 (the old v3), v3 = p4.
    g21 = _angle(p[2] - p[0], p[3] - p[0])
    g22 = _angle(p[0] - p[2], p[3] - p[2])
    n2 = _unit(jnp.cross(p[2] - p[0], p[3] - p[0]))
    v2 = _angle(n2, n1)
    phis = []
    for i in range(4):
        phis += [_angle(normals[i], n1), _angle(normals[i], n2)]
    return jnp.concatenate([jnp.stack([g11, g12, d1, g21, g22, v2]), jnp.stack(phis)])


def ordered_features(points, normals):
    """Features of contacts in canonical order (n = 3 or 4), one grasp."""
    n = points.shape[0]
    if n == 3:
        return features3_ordered(points, normals)
    if n == 4:
        return features4_ordered(points, normals)
    raise ValueError(f"on-device features need n = 3 or 4 contacts, got {n}; "
                     "use features_general for n >= 5")


def design(points, normals):
    """The grasp in its own frame (one grasp, canonical order).

    Returns:
      ``(local_points (n, 3), local_normals (n, 3))``: origin ``p_1``, x along
      ``p_1 -> p_2``, z along the normal of ``(p_1, p_2, p_3)``.
    """
    R = _frame(points[0], points[1], points[2])
    return (points - points[0]) @ R.T, normals @ R.T


# ---------------------------------------------------------------------------
# Canonical orders (one grasp)
# ---------------------------------------------------------------------------

def _tri_area2(a, b, c):
    v = jnp.cross(b - a, c - a)
    return jnp.sqrt(jnp.sum(v * v))


def _order_valid(points, tie):
    """Are these contacts in a canonical order (within the relative tie ``tie``)?

    ``t_1 = (p_1, p_2, p_3)`` must be a largest hull triangle (n = 4), ``p_1 p_2``
    its longest edge, and ``gamma_1 >= gamma_2``.
    """
    p = points
    e12 = jnp.sqrt(jnp.sum((p[1] - p[0]) ** 2))
    e13 = jnp.sqrt(jnp.sum((p[2] - p[0]) ** 2))
    e23 = jnp.sqrt(jnp.sum((p[2] - p[1]) ** 2))
    valid = e12 >= jnp.maximum(e13, e23) * (1.0 - tie)
    g1 = _angle(p[2] - p[0], p[1] - p[0])
    g2 = _angle(p[0] - p[1], p[2] - p[1])
    valid = valid & (g1 >= g2 - tie * jnp.pi)
    if p.shape[0] == 4:
        faces = [(0, 1, 2), (0, 1, 3), (0, 2, 3), (1, 2, 3)]
        areas = jnp.stack([_tri_area2(p[i], p[j], p[k]) for i, j, k in faces])
        valid = valid & (areas[0] >= jnp.max(areas) * (1.0 - tie))
    return valid


def candidate_orders(n):
    """(n!, n) int32: every contact order the canonical rule may pick (n = 3, 4)."""
    if n in (3, 4):
        # (v1, v2, v3) of t_1, then v4: every permutation is a candidate order.
        return np.array(list(itertools.permutations(range(n))), np.int32)
    raise ValueError(f"on-device features need n = 3 or 4 contacts, got {n}")


def _nondegenerate(points):
    n = points.shape[0]
    d1 = jnp.sqrt(jnp.sum((points[1] - points[0]) ** 2))
    floor = defaults.FEATURE_DEGENERATE_AREA_RTOL * d1 * d1
    ok = _tri_area2(points[0], points[1], points[2]) > floor
    if n == 4:
        ok = ok & (_tri_area2(points[0], points[2], points[3]) > floor)
    return ok


class GraspFeatures(NamedTuple):
    """Features of one grasp under every candidate order (leading axis P).

    Attributes:
      features: (P, d) feature vectors.
      local_points, local_normals: (P, n, 3) designs.
      order: (P, n) int32 contact order (indices into the grasp's contacts).
      valid: (P,) bool, True for canonical orders of a non-degenerate grasp.
    """

    features: jax.Array
    local_points: jax.Array
    local_normals: jax.Array
    order: jax.Array
    valid: jax.Array


def grasp_features_one(points, normals, tie):
    """All canonical feature vectors of one grasp (n = 3 or 4).

    Args:
      points: (n, 3) contacts; normals: (n, 3) unit inward normals.
      tie: relative tie tolerance (orders within it are all canonical).
    Returns:
      :class:`GraspFeatures` with ``P = n!`` rows.
    """
    perms = jnp.asarray(candidate_orders(points.shape[0]))

    def one(perm):
        p, nr = points[perm], normals[perm]
        lp, ln = design(p, nr)
        return (ordered_features(p, nr), lp, ln, _order_valid(p, tie) & _nondegenerate(p))

    f, lp, ln, valid = jax.vmap(one)(perms)
    return GraspFeatures(f, lp, ln, perms, valid)


@jax.jit
def grasp_features(points, normals, tie):
    """:func:`grasp_features_one` over a batch: points, normals (B, n, 3)."""
    return jax.vmap(lambda p, q: grasp_features_one(p, q, tie))(points, normals)


# ---------------------------------------------------------------------------
# Host path for any n >= 4 (Qhull triangulation)
# ---------------------------------------------------------------------------

def features_general(points, normals):
    """Algorithm 1 for one grasp of any ``n >= 4`` (host, scipy Qhull).

    Step 1's triangulation is the contacts' convex hull (Qhull, as the paper
    suggests); the chain then follows steps 7-28.

    Args:
      points: (n, 3) contacts; normals: (n, 3) unit inward normals.
    Returns:
      ``(features (5n-6,), order (n,), chain list of (n-2) index triples)``,
      or None when the contacts are not the vertices of a 3-D convex polytope
      (coplanar, or a contact inside the others' hull).
    """
    from scipy.spatial import ConvexHull, QhullError

    P = np.asarray(points, float)
    N = np.asarray(normals, float)
    n = len(P)
    if n < 4:
        raise ValueError("features_general needs n >= 4 contacts")
    try:
        hull = ConvexHull(P)
    except QhullError:
        return None
    if len(hull.vertices) != n:
        return None
    K = [tuple(int(v) for v in s) for s in hull.simplices]       # triangles table
    area = [np.linalg.norm(np.cross(P[b] - P[a], P[c] - P[a])) for a, b, c in K]
    edges_of = [{frozenset(e) for e in itertools.combinations(t, 2)} for t in K]

    def across(t, e):
        """Triangle sharing edge e with triangle t (Y, the adjacency table)."""
        for u in range(len(K)):
            if u != t and frozenset(e) in edges_of[u]:
                return u
        return None

    t1 = int(np.argmax(area))
    a, b, c = K[t1]
    cand = [(a, b, c), (b, a, c), (a, c, b), (c, a, b), (b, c, a), (c, b, a)]

    def score(o):
        v1, v2, v3 = o
        e = np.linalg.norm(P[v2] - P[v1])
        g1 = _np_angle(P[v3] - P[v1], P[v2] - P[v1])
        g2 = _np_angle(P[v1] - P[v2], P[v3] - P[v2])
        return (e, g1 >= g2)

    v1, v2, v3 = max(cand, key=score)
    d1 = np.linalg.norm(P[v2] - P[v1])
    shape = []
    normals_f = []
    chain = []
    order = [v1, v2, v3]
    prev, cur = None, t1
    for i in range(n - 2):
        g1 = _np_angle(P[v2] - P[v1], P[v3] - P[v1])
        g2 = _np_angle(P[v1] - P[v2], P[v3] - P[v2])
        nf = np.cross(P[v2] - P[v1], P[v3] - P[v1])
        nf = nf / np.linalg.norm(nf)
        chain.append((v1, v2, v3))
        if i == 0:
            shape += [g1, g2, d1]
        else:
            shape += [g1, g2, _np_angle(nf, normals_f[-1])]
        normals_f.append(nf)
        if i == n - 3:
            break
        if i == 0:
            v2 = v3                                   # steps 24-26
            nxt = across(cur, (v1, v2))
        else:                                         # steps 16-22
            options = []
            for e, upd in (((v1, v3), "v2"), ((v2, v3), "v1")):
                u = across(cur, e)
                if u is None or u == prev or u in _visited(chain, K):
                    continue
                adj_prev = prev is not None and bool(edges_of[u] & edges_of[prev])
                options.append((adj_prev, -np.linalg.norm(P[e[0]] - P[e[1]]), u, upd))
            if not options:
                return None
            options.sort(key=lambda o: (o[0], o[1]))
            _, _, nxt, upd = options[0]
            if upd == "v2":
                v2 = v3
            else:
                v1 = v3
        prev, cur = cur, nxt
        v3 = [x for x in K[cur] if x not in (v1, v2)][0]
        if v3 not in order:
            order.append(v3)
    for x in range(n):
        if x not in order:
            order.append(x)
    phis = []
    for x in order:
        phis += [_np_angle(N[x], normals_f[0]), _np_angle(N[x], normals_f[1])]
    return np.array(shape + phis), np.array(order), chain


def _visited(chain, K):
    seen = set()
    for tri in chain:
        for u, t in enumerate(K):
            if set(t) == set(tri):
                seen.add(u)
    return seen


def _np_angle(u, v):
    return float(np.arctan2(np.linalg.norm(np.cross(u, v)), np.dot(u, v)))
