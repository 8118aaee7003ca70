"""All n-finger combinations of k candidates, and the cheap filters before scoring.

Algorithm 3 of seed 003 scans every ``C(k, n)`` choice of contacts.  Here the
scan is cut into rank ranges: a rank ``r`` is turned into its combination by
the combinatorial number system (colex order, ``r = sum_j C(c_j, j)`` with
``c_1 < ... < c_n``), so every chunk is generated on the device from its first
rank alone, and the chunks need no host-side state.

Two filters run before the (expensive) quality solve:

* :func:`theorem3_keep`: the paper's sufficient condition for NOT force
  closure (Theorem 3, built on Lemma 2, Eq. 8, and Lemma 3).  A grasp it
  rejects cannot be force closure; a grasp it keeps may or may not be.
* :func:`force_bound`: an upper bound on the quality from pure-force wrench
  directions (not in the paper; Theorem 3 is its ``bound <= 0`` case for
  three fingers).  For a unit direction ``u = (v, 0)``, ``Q <= h_W(u)``, and a
  contact's largest ``v . f`` over its unit-normal-force friction disk is
  ``c + mu sqrt(1 - c^2)`` with ``c = v . n``.  Taking ``v`` as minus the
  normal of the plane through the normals' tips of each finger triplet (the
  direction Lemma 2 uses) and minus the bisector of its two most separated
  normals gives a bound that is valid for the exact cone and for every
  inscribed pyramid (denser direction sets prune no more on the seed's
  meshes: measured with 512 directions).  Grasps whose bound is below ``Q_d`` are
  dropped: the kept set is exactly the one the solver alone would keep.

Per-grasp functions take ONE grasp; :func:`filter_chunk` vmaps them.
"""

from __future__ import annotations

import functools
import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults

# The filters' rounding slack (FILTER_SLACK_ULPS) and the collinear-tips
# threshold (DEGENERATE_TIPS) live in gqjax.defaults.

def count(k: int, n: int) -> int:
    """``C(k, n)``, the number of grasps Algorithm 3 scans."""
    return math.comb(int(k), int(n))


def binomial_table(k: int, n: int, dtype=np.int64) -> np.ndarray:
    """``T[j - 1, x] = C(x, j)`` for ``j = 1..n`` and ``x = 0..k-1``.

    Raises:
      ValueError: when ``C(k, n)`` does not fit ``dtype``.
    """
    total = count(k, n)
    if total > np.iinfo(dtype).max:
        raise ValueError(f"C({k}, {n}) = {total} does not fit {np.dtype(dtype).name}; "
                         "enable jax_enable_x64 for int64 ranks")
    return np.array([[math.comb(x, j) for x in range(k)] for j in range(1, n + 1)], dtype)


def unrank(rank, table):
    """The combination of colex rank ``rank`` (one grasp).

    Args:
      rank: scalar int, ``0 <= rank < C(k, n)``.
      table: (n, k) :func:`binomial_table`.
    Returns:
      (n,) int32 vertex indices ``c_1 < ... < c_n``.
    """
    n = table.shape[0]
    out = []
    r = rank
    for j in range(n, 0, -1):
        row = table[j - 1]
        c = jnp.searchsorted(row, r, side="right") - 1
        r = r - row[c]
        out.append(c)
    return jnp.stack(out[::-1]).astype(jnp.int32)


def _tips_plane(a, b, c):
    """Unit normal of the plane through three normals' tips, and its validity."""
    m = jnp.cross(b - a, c - a)
    mn = jnp.sqrt(jnp.sum(m * m))
    ok = mn > defaults.DEGENERATE_TIPS
    m = m / jnp.where(ok, mn, 1.0)
    # Orient towards the normals, so that m . a = the plane's distance >= 0.
    m = jnp.where(jnp.sum(m * a) < 0, -m, m)
    return m, ok


def _farthest_mid(normals):
    """Unit bisector of the two most separated normals, and its validity.

    When two of three normals coincide their tips' plane is undefined and the
    bisector of the distinct directions is the direction Lemma 2's plane
    normal degenerates to.
    """
    n = normals.shape[0]
    pairs = list(itertools.combinations(range(n), 2))
    dots = jnp.stack([jnp.sum(normals[i] * normals[j]) for i, j in pairs])
    k = jnp.argmin(dots)
    ii = jnp.asarray([i for i, _ in pairs])[k]
    jj = jnp.asarray([j for _, j in pairs])[k]
    u = normals[ii] + normals[jj]
    un = jnp.sqrt(jnp.sum(u * u))
    ok = un > defaults.DEGENERATE_TIPS
    return u / jnp.where(ok, un, 1.0), ok


def _directions(normals):
    """Candidate separating directions of a few normals: (D, 3) and validity (D,)."""
    n = normals.shape[0]
    dirs, oks = [], []
    if n == 3:
        m, ok = _tips_plane(normals[0], normals[1], normals[2])
        dirs.append(m)
        oks.append(ok)
    else:
        s = jnp.sum(normals, axis=0)
        sn = jnp.sqrt(jnp.sum(s * s))
        dirs.append(s / jnp.where(sn > defaults.DEGENERATE_TIPS, sn, 1.0))
        oks.append(sn > defaults.DEGENERATE_TIPS)
    u, ok = _farthest_mid(normals)
    dirs.append(u)
    oks.append(ok)
    return jnp.stack(dirs), jnp.stack(oks)


def _slack(dtype):
    return defaults.FILTER_SLACK_ULPS * float(np.finfo(np.dtype(dtype)).eps)


def lemma2_holds(a, b, c, mu):
    """Lemma 2 (Eq. 8) for three unit normals: the cones may span R^3.

    The three normals make the same angle ``theta`` with the plane through
    the origin parallel to their tips' plane; their friction cones reach
    across it iff ``theta < atan(mu)``, i.e. the tips' plane lies closer to
    the origin than ``sin(atan(mu))``.  When two normals coincide the plane is
    undefined; the bisector of the two distinct directions takes its place.
    Either direction ``u`` with ``u . n_h >= sin(atan mu)`` for all three
    normals proves the cones lie in a half-space.

    Args:
      a, b, c: (3,) unit normals; mu: scalar friction.
    Returns:
      scalar bool (False: the three cones cannot span R^3).
    """
    nrm = jnp.stack([a, b, c])
    dirs, oks = _directions(nrm)
    sin_alpha = mu / jnp.sqrt(1.0 + mu * mu)
    margin = jnp.min(dirs @ nrm.T, axis=1)
    proof = oks & (margin >= sin_alpha + _slack(a.dtype))
    return ~jnp.any(proof)


def lemma3_holds(a, b, c, d):
    """Lemma 3 with friction: four normals positively span R^3.

    "The negative of each normal lies on or inside the cone of the other
    three" is equivalent to the origin lying in the closed tetrahedron of the
    tips; the barycentric coordinates of the origin decide it (Proposition 1
    tests the same thing in rotated frames).  With coplanar tips the lemma
    fails when a direction with positive dot product with all four normals
    exists (their sum or the farthest pair's bisector), and holds otherwise.

    Args:
      a, b, c, d: (3,) unit normals.
    Returns:
      scalar bool.
    """
    def vol(p, q, r, s):
        return jnp.dot(jnp.cross(q - p, r - p), s - p)

    z = jnp.zeros_like(a)
    full = vol(a, b, c, d)
    ok = jnp.abs(full) > defaults.DEGENERATE_TIPS
    lam = jnp.stack([vol(z, b, c, d), vol(a, z, c, d), vol(a, b, z, d), vol(a, b, c, z)])
    lam = lam / jnp.where(ok, full, 1.0)
    inside = jnp.all(lam >= -_slack(a.dtype))
    nrm = jnp.stack([a, b, c, d])
    dirs, oks = _directions(nrm)
    half = jnp.any(oks & (jnp.min(dirs @ nrm.T, axis=1) > _slack(a.dtype)))
    return jnp.where(ok, inside, ~half)


def theorem3_keep(normals, mu):
    """Theorem 3 of seed 003, negated: may the grasp be force closure?

    A grasp is certainly NOT force closure when (a) no triplet of its normals
    satisfies Lemma 2 and (b) no quartet satisfies Lemma 3.  For three
    fingers only (a) applies.

    Args:
      normals: (n, 3) unit inward normals of one grasp, n >= 3.
      mu: scalar friction coefficient.
    Returns:
      scalar bool, False only for grasps proven not force closure.
    """
    n = normals.shape[0]
    keep = jnp.zeros((), bool)
    for i, j, k in itertools.combinations(range(n), 3):
        keep = keep | lemma2_holds(normals[i], normals[j], normals[k], mu)
    for i, j, k, l in itertools.combinations(range(n), 4):
        keep = keep | lemma3_holds(normals[i], normals[j], normals[k], normals[l])
    return keep


def force_bound(normals, mu, norm: str = "l1"):
    """Upper bound on the quality (unit normal force) from force directions.

    Args:
      normals: (n, 3) unit inward normals of one grasp.
      mu: scalar friction coefficient.
      norm: the model's norm, ``"l1"`` (max over contacts), ``"linf"`` (sum)
        or ``"linf0"`` (sum of the positive parts).
    Returns:
      scalar ``B`` with ``Q <= B`` for the exact cone and every inscribed
      pyramid (+inf when no candidate direction is defined).
    """
    n = normals.shape[0]
    best = jnp.asarray(jnp.inf, normals.dtype)
    for tri in itertools.combinations(range(n), 3):
        dirs, oks = _directions(normals[jnp.asarray(tri)])
        c = -(dirs @ normals.T)                                   # (D, n)
        g = c + mu * jnp.sqrt(jnp.maximum(1.0 - c * c, 0.0))
        if norm == "l1":
            h = jnp.max(g, axis=1)
        elif norm == "linf":
            h = jnp.sum(g, axis=1)
        else:
            h = jnp.sum(jnp.maximum(g, 0.0), axis=1)
        best = jnp.minimum(best, jnp.min(jnp.where(oks, h, jnp.inf)))
    return best


def filter_one(rank, total, table, normals_all, mu, q_bound, norm):
    """Unrank one grasp and run both filters.

    Args:
      rank: scalar rank; total: ``C(k, n)`` (ranks >= total are padding).
      table: (n, k) binomial table; normals_all: (k, 3) unit normals.
      mu: scalar friction; q_bound: the force-bound threshold (engine units).
      norm: static norm name.
    Returns:
      ``(idx (n,) int32, inside, theorem3, bound)``: the grasp, whether the
      rank is real (not padding), whether Theorem 3 keeps it, and whether its
      force bound reaches ``q_bound``.
    """
    inside = rank < total
    idx = unrank(jnp.where(inside, rank, 0), table)
    nrm = normals_all[idx]
    keep3 = theorem3_keep(nrm, mu)
    bound = force_bound(nrm, mu, norm)
    keepb = bound >= q_bound - _slack(nrm.dtype) * jnp.maximum(1.0, jnp.abs(q_bound))
    return idx, inside, keep3, keepb


@functools.partial(jax.jit, static_argnames=("chunk", "norm"))
def filter_chunk(start, total, table, normals_all, mu, q_bound, *, chunk, norm):
    """:func:`filter_one` over ranks ``start .. start + chunk - 1``.

    Returns:
      ``(idx (chunk, n) int32, inside, theorem3, bound (chunk,) bool)``.
    """
    ranks = start + jnp.arange(chunk, dtype=table.dtype)
    return jax.vmap(lambda r: filter_one(r, total, table, normals_all, mu, q_bound, norm))(ranks)
