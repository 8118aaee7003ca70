"""Support functions of grasp wrench spaces, in closed form, for one grasp.

The support function of a convex set W is ``h_W(u) = max_{w in W} u.w``.  The
engine needs nothing else from W: the signed Ferrari-Canny quality is

    Q = min_{|u| = 1} h_W(u)

(the inradius about the origin when the origin is interior, minus the distance
from the origin to W otherwise), and both the distance phase and the hull
growth only ever ask for ``argmax_{w in W} u.w``.

Per contact, with the normalised force coordinates of :mod:`gqjax.wrench.cones` and
``beta = E[i] @ u = (alpha, b1, b2, b3)``:

* exact cone:       ``h_i(u) = alpha + |(b1, b2, b3)|``   (= g.n + mu |g_t|)
* k-edge pyramid:   ``h_i(u) = max_j rim_j . beta``

and over contacts:

* ``"l1"``:    ``h_W = max_i h_i``        (convex hull of the union)
* ``"linf"``:  ``h_W = sum_i h_i``        (Minkowski sum)
* ``"linf0"``: ``h_W = sum_i max(0, h_i)`` (Minkowski sum of conv({0} U G_i D_i))

Each oracle returns the support point together with a *label* saying which
generator produced it (per-contact force coefficients, or point indices).  The
label lets gradients re-evaluate the optimal wrench as a differentiable
function of the inputs (envelope theorem), and lets the hull growth recognise
a support point it already has.
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import jax
import jax.numpy as jnp

from gqjax.wrench import cones as wrench_lib
from gqjax import defaults
from gqjax.linalg_small import dot, matvec, sum_last, vecmat


def safe_norm(x: jax.Array, axis=-1) -> jax.Array:
    """Euclidean norm with a zero (not NaN) gradient at the origin."""
    del axis  # last axis only
    sq = dot(x, x)
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


# ---------------------------------------------------------------------------
# Per-contact support functions (closed form)
# ---------------------------------------------------------------------------

def support_exact_cone(beta: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Support value and maximiser of one contact's exact cone.

    Args:
      beta: (4,) projections ``E[i] @ u`` of the contact basis on u.
    Returns:
      ``(h, c)``: the support value ``alpha + |(b1, b2, b3)|`` and the (4,)
      normalised force coefficients ``(1, b/|b|)`` attaining it (``(1,0,0,0)``
      when ``b = 0``).
    """
    b = beta[1:]
    nb = safe_norm(b)
    c = jnp.where(nb > 0, b / jnp.where(nb > 0, nb, 1.0), 0.0)
    return beta[0] + nb, jnp.concatenate([jnp.ones((1,), beta.dtype), c])


def support_pyramid(beta: jax.Array, rim: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Support value and maximiser of one contact's linearized cone.

    Args:
      beta: (4,) projections of the contact basis on u.
      rim: (k', 4) normalised coefficients of the primitive forces.
    Returns:
      ``(h, c)`` with ``h = max_j rim_j . beta`` and ``c`` the maximising row.
    """
    scores = matvec(rim, beta)
    j = jnp.argmax(scores)
    return scores[j], rim[j]


def combine_contacts(h: jax.Array, coeffs: jax.Array, norm: str,
                     mask: Optional[jax.Array]) -> tuple[jax.Array, jax.Array]:
    """Combine per-contact support values into the grasp's support.

    Args:
      h: (m,) per-contact support values.
      coeffs: (m, 4) per-contact maximising coefficients.
      norm: "l1", "linf" or "linf0".
      mask: optional (m,) bool; unused contacts contribute nothing.
    Returns:
      ``(h_W, label)``: scalar support value and the (m, 4) coefficient label
      of the support point (rows of unused or inactive contacts are zero).
    """
    m = h.shape[0]
    use = jnp.ones((m,), bool) if mask is None else mask
    if norm == "l1":
        hm = jnp.where(use, h, -jnp.inf)
        i = jnp.argmax(hm)
        weight = jax.nn.one_hot(i, m, dtype=coeffs.dtype)
        return hm[i], coeffs * weight[:, None]
    if norm == "linf":
        weight = use.astype(coeffs.dtype)
        return sum_last(jnp.where(use, h, 0.0)), coeffs * weight[:, None]
    if norm == "linf0":
        active = use & (h > 0)
        weight = active.astype(coeffs.dtype)
        return sum_last(jnp.where(active, h, 0.0)), coeffs * weight[:, None]
    raise ValueError(f"unknown norm {norm!r}")


# ---------------------------------------------------------------------------
# Oracles: what the engine calls
# ---------------------------------------------------------------------------

def _oracle(*, static=()):
    """A frozen dataclass registered as a pytree; ``static`` fields are aux
    data (compile keys), the others leaves."""

    def wrap(cls):
        cls = dataclasses.dataclass(frozen=True)(cls)
        names = [f.name for f in dataclasses.fields(cls)]
        return jax.tree_util.register_dataclass(
            cls, data_fields=[n for n in names if n not in static], meta_fields=list(static))

    return wrap


@_oracle(static=("norm",))
class ContactOracle:
    """Support oracle of a contact-based wrench space (one grasp).

    Attributes:
      basis: (m, 4, 6) contact basis (:func:`gqjax.wrench.cones.contact_basis`).
      rim: (k', 4) pyramid coefficients, or None for exact cones.
      mask: (m,) bool contacts in use.
      norm: static norm name.
    """

    basis: jax.Array
    rim: Optional[jax.Array]
    mask: jax.Array
    norm: str

    @property
    def dtype(self):
        return self.basis.dtype

    @property
    def exact(self) -> bool:
        return self.rim is None

    def empty_label(self):
        return jnp.zeros(self.basis.shape[:2], self.basis.dtype)

    def scale(self):
        return wrench_lib.wrench_scale(self.basis, self.mask)

    def support(self, u: jax.Array):
        """``(h_W(u), point (6,), label (m, 4))``."""
        beta = matvec(self.basis, u)  # (m, 4)
        if self.rim is None:
            h, c = jax.vmap(support_exact_cone)(beta)
        else:
            h, c = jax.vmap(support_pyramid, in_axes=(0, None))(beta, self.rim)
        hw, label = combine_contacts(h, c, self.norm, self.mask)
        return hw, self.point(label), label

    def point(self, label):
        """Wrench of a label, differentiable in the basis."""
        return wrench_lib.wrench_from_coefficients(label, self.basis)


    def optimal_point(self, labels, weights, u):
        """Differentiable optimal wrench ``x*`` from the final vertices.

        Args:
          labels: (K, m, 4) labels of the vertices spanning the optimum.
          weights: (K,) their convex weights.
          u: (6,) optimal direction (treated as constant).
        Returns:
          (6,) ``x*`` such that ``u . x*`` has the envelope-theorem gradient.
        """
        k = labels.shape[0]
        agg = vecmat(weights, labels.reshape(k, -1)).reshape(labels.shape[1:])
        if self.rim is None:
            # Exact cones: replace each contact's averaged coefficients by its
            # exact maximiser at u*, weighted by the contact's share of the
            # normal force.  The averaged rim points of nearby directions lie
            # slightly inside the cone; the exact maximiser gives the exact
            # Danskin gradient sum_i kappa_i dh_i(u*).
            # A disk facing u* (tangential projection ~ 0) is maximal
            # everywhere: its maximiser is arbitrary, and the vertices' own
            # averaged coefficients are the right combination there.
            beta = matvec(self.basis, u)
            _, c = jax.vmap(support_exact_cone)(beta)
            tangential = jnp.sqrt(jnp.sum(beta[:, 1:] ** 2, axis=-1))
            unique = tangential > defaults.EXACT_MAXIMISER_RTOL * jnp.sqrt(
                jnp.sum(beta ** 2, axis=-1))
            agg = jnp.where(unique[:, None], agg[:, :1] * c, agg)
        return self.point(agg)


class _FiniteSet:
    """What the oracles of finitely generated sets share: a polytope (no
    exact cone), the generators' dtype, and their norms (``_generators``
    names the field that holds them)."""

    exact = False

    @property
    def dtype(self):
        return self._generators().dtype

    def _norms(self):
        g = self._generators()
        return jnp.where(self.mask, jnp.sqrt(dot(g, g)), 0.0)

    def _tiny(self):
        return jnp.finfo(self.dtype).tiny


@_oracle()
class PointSetOracle(_FiniteSet):
    """Support oracle of ``conv(points)`` (one grasp).

    Attributes:
      points: (n, 6) wrenches.
      mask: (n,) bool points in use.
    """

    points: jax.Array
    mask: jax.Array

    def _generators(self):
        return self.points

    def empty_label(self):
        return jnp.zeros((), jnp.int32)

    def scale(self):
        return jnp.maximum(jnp.max(self._norms()), self._tiny())

    def support(self, u):
        scores = jnp.where(self.mask, matvec(self.points, u), -jnp.inf)
        j = jnp.argmax(scores).astype(jnp.int32)
        return scores[j], self.points[j], j

    def point(self, label):
        return self.points[label]

    def optimal_point(self, labels, weights, u):
        del u
        return vecmat(weights, self.points[labels])


@_oracle()
class MinkowskiOracle(_FiniteSet):
    """Support oracle of ``sum_i conv(sets[i])`` (one grasp).

    Attributes:
      sets: (m, k, 6) generators of each summand.
      mask: (m, k) bool generators in use; a set with none in use is {0}.
    """

    sets: jax.Array
    mask: jax.Array

    def _generators(self):
        return self.sets

    def empty_label(self):
        return jnp.zeros(self.sets.shape[:1], jnp.int32)

    def scale(self):
        return jnp.maximum(sum_last(jnp.max(self._norms(), axis=-1)), self._tiny())

    def _set_used(self):
        return jnp.any(self.mask, axis=-1)

    def support(self, u):
        scores = jnp.where(self.mask, matvec(self.sets, u), -jnp.inf)  # (m, k)
        j = jnp.argmax(scores, axis=-1).astype(jnp.int32)
        used = self._set_used()
        best = jnp.take_along_axis(scores, j[:, None], axis=-1)[:, 0]
        h = sum_last(jnp.where(used, best, 0.0))
        return h, self.point(j), j

    def point(self, label):
        pts = jnp.take_along_axis(self.sets, label[:, None, None], axis=1)[:, 0]
        return vecmat(self._set_used().astype(pts.dtype), pts)

    def optimal_point(self, labels, weights, u):
        del u
        return vecmat(weights, jax.vmap(self.point)(labels))


# ---------------------------------------------------------------------------
# Task wrench sets K (seed 000 Eq. 7): h_K and its maximiser
# ---------------------------------------------------------------------------

TASK_KINDS = ("polytope", "ellipsoid")


@_oracle(static=("kind",))
class TaskSupport:
    """Support function of a task wrench set K shared by a batch.

    Attributes:
      kind: ``"polytope"`` (K = conv(rows of ``data``), (R, 6)) or
        ``"ellipsoid"`` (K = {L z : |z| <= 1} with ``data = A = L L^T``,
        (6, 6)).
      data: the set's array (treated as a constant: no gradient flows into K).
    """

    kind: str
    data: jax.Array

    def __call__(self, u):
        """``(h_K(u), y_K(u))`` for a unit direction u (6,)."""
        if self.kind == "polytope":
            # An elementwise product and a 6-term sum (not ``@``): XLA fuses it
            # with the max, and float32 stays float32 on GPUs whose matmuls
            # would round to TF32.
            scores = matvec(self.data, u)
            j = jnp.argmax(scores)
            return scores[j], self.data[j]
        if self.kind == "ellipsoid":
            Au = matvec(self.data, u)
            q = dot(u, Au)
            pos = q > 0
            h = jnp.where(pos, jnp.sqrt(jnp.where(pos, q, 1.0)), 0.0)
            return h, jnp.where(pos, Au / jnp.where(pos, h, 1.0), 0.0)
        raise ValueError(f"unknown task kind {self.kind!r}; expected one of {TASK_KINDS}")
