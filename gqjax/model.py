"""The grasp model: contact friction, cone discretisation, wrench-space norm.

Conventions (fixed for the whole project; README "The model"):

* Contact ``i`` has a point ``p_i`` and a unit normal ``n_i`` pointing INTO the
  object, and a friction coefficient ``mu`` (scalar or one per contact).
* The wrench of a force ``f`` at ``p_i`` is ``w = [f, s (p_i - c) x f]``, with
  ``c`` the centre (default: the origin; mesh helpers pass the centre of mass)
  and ``s`` the torque scale (default 1.0, as in the seeds).  The preset
  ``torque_scale="radius"`` means ``s = 1 / max_v |v - c|`` over the mesh
  vertices (GraspIt!'s choice); it is resolved against a mesh with
  :meth:`GraspModel.for_mesh` or :meth:`GraspModel.resolve`.
* Each contact's force set is ``D_i = {f : f.n_i = 1, |f - (f.n_i) n_i| <= mu}``
  (unit normal force).  ``cone="exact"`` keeps the circular cone; ``cone=k``
  uses the inscribed k-edge pyramid with rim points
  ``n + mu (cos a t1 + sin a t2)``, ``a = 2 pi j / k``.
* ``soft_finger=gamma`` adds a torsional moment ``tau`` about ``n_i`` with the
  elliptic bound ``|f_t|^2 / mu^2 + tau^2 / gamma^2 <= f_n^2``; ``gamma`` is a
  length (metres), and the moment enters the torque as ``s tau n_i``.
  Linearised soft fingers add the two torsion poles ``(n, +-gamma)`` to the k
  rim points (an inscribed approximation).
* ``norm`` picks the grasp wrench space W built from the per-contact sets
  ``G_i D_i``: ``"l1"`` ``conv(U_i G_i D_i)``; ``"linf"`` the Minkowski sum
  (Ferrari-Canny's L-inf); ``"linf0"`` ``sum_i conv({0} U G_i D_i)``, each
  finger carrying 0..1 of unit normal force (Krug et al. 2017; seed 002).

The tangent frame rule: with ``e_k`` the coordinate axis along which ``|n|``
is smallest (lowest index on ties), ``t1 = normalize(e_k - (e_k.n) n)`` and
``t2 = n x t1``, so ``(t1, t2, n)`` is right-handed.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np

NORMS = ("l1", "linf", "linf0")


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


@jax.tree_util.register_pytree_node_class
@dataclasses.dataclass(frozen=True)
class GraspModel:
    """Contact and wrench-space model shared by every metric.

    Args:
      friction: Coulomb coefficient ``mu > 0``; a scalar or an array that
        broadcasts against the contacts' batch shape ``(..., m)``.
      cone: ``"exact"`` for the circular cone, or an int ``k >= 3`` for the
        inscribed k-edge pyramid.
      norm: ``"l1"``, ``"linf"`` or ``"linf0"`` (see module docstring).
      torque_scale: ``s`` in ``w = [f, s (p - c) x f]``; a positive float, or
        ``"radius"`` (resolved against a mesh).
      center: torque reference point ``c`` (3,), default the origin.
      soft_finger: torsional coefficient ``gamma`` (metres), or None for hard
        point contacts with friction.

    ``friction``, ``torque_scale``, ``center`` and ``soft_finger`` are pytree
    leaves, so ``jax.grad`` can differentiate a metric with respect to them;
    ``cone`` and ``norm`` are static.
    """

    friction: Any = 0.5
    cone: Union[str, int] = "exact"
    norm: str = "l1"
    torque_scale: Any = 1.0
    center: Any = None
    soft_finger: Any = None

    def __post_init__(self):
        cone = self.cone
        if isinstance(cone, str):
            if cone != "exact":
                raise ValueError(f"cone must be 'exact' or an int k >= 3, got {cone!r}")
        elif isinstance(cone, (int, np.integer)) and not isinstance(cone, bool):
            if cone < 3:
                raise ValueError(f"a linearized cone needs k >= 3 edges, got {cone}")
            object.__setattr__(self, "cone", int(cone))
        else:
            raise ValueError(f"cone must be 'exact' or an int k >= 3, got {cone!r}")
        if self.norm not in NORMS:
            raise ValueError(f"unknown norm {self.norm!r}; choose one of {NORMS}")
        _check_positive("friction", self.friction)
        if isinstance(self.torque_scale, str):
            if self.torque_scale != "radius":
                raise ValueError(
                    f"torque_scale must be a positive float or 'radius', got {self.torque_scale!r}")
        else:
            _check_positive("torque_scale", self.torque_scale)
        if self.soft_finger is not None:
            _check_positive("soft_finger", self.soft_finger)
        if self.center is not None and _is_concrete(self.center):
            c = np.asarray(self.center)
            if c.shape != (3,) or not np.all(np.isfinite(c)):
                raise ValueError(f"center must be a finite (3,) point, got {self.center!r}")

    # -- pytree protocol ---------------------------------------------------
    def tree_flatten(self):
        return (self.friction, self.torque_scale, self.center, self.soft_finger), (
            self.cone, self.norm)

    @classmethod
    def tree_unflatten(cls, aux, leaves):
        obj = object.__new__(cls)
        friction, torque_scale, center, soft = leaves
        for name, val in (("friction", friction), ("cone", aux[0]), ("norm", aux[1]),
                          ("torque_scale", torque_scale), ("center", center),
                          ("soft_finger", soft)):
            object.__setattr__(obj, name, val)
        return obj

    # -- helpers -------------------------------------------------------------
    @property
    def linearized(self) -> bool:
        """True for a k-edge pyramid, False for the exact cone."""
        return self.cone != "exact"

    @property
    def edges(self) -> int:
        """Number of primitive wrenches per contact of a linearized model."""
        if not self.linearized:
            raise ValueError("an exact cone has no finite set of primitive wrenches; "
                             "use cone=k for a k-edge pyramid")
        return int(self.cone) + (2 if self.soft_finger is not None else 0)

    def replace(self, **changes) -> "GraspModel":
        """A copy with some fields changed (validated like the constructor)."""
        return dataclasses.replace(self, **changes)

    def resolve(self, mesh, center: Optional[Any] = "keep") -> "GraspModel":
        """Resolve ``torque_scale="radius"`` (and optionally the centre) on a mesh.

        Args:
          mesh: a ``trimesh.Trimesh``, a path, or an ``(N, 3)`` vertex array.
          center: ``"keep"`` keeps this model's centre; ``"com"`` uses the
            mesh's centre of mass (centroid fallback, with a warning, on
            non-watertight meshes); or an explicit (3,) point.
        Returns:
          A GraspModel with a numeric torque scale.
        """
        from gqjax import contacts

        vertices = contacts.mesh_vertices(mesh)
        if center == "keep":
            c = self.center
        elif isinstance(center, str) and center == "com":
            c = contacts.center_of_mass(mesh)
        else:
            c = center
        ts = self.torque_scale
        if isinstance(ts, str):
            ts = contacts.radius_torque_scale(vertices, c)
        return self.replace(torque_scale=ts, center=None if c is None else np.asarray(c, float))

    @classmethod
    def for_mesh(cls, mesh, friction=0.5, cone="exact", norm="l1", *,
                 torque_scale: Any = "radius", center: Any = "com",
                 soft_finger=None) -> "GraspModel":
        """A model whose centre and torque scale come from ``mesh``.

        Defaults follow GraspIt!: torques about the centre of mass, scaled by
        the inverse of the largest vertex distance from it.
        """
        base = cls(friction=friction, cone=cone, norm=norm, torque_scale=torque_scale,
                   center=None, soft_finger=soft_finger)
        return base.resolve(mesh, center=center)

    def require_numeric_scale(self):
        """Raise a clear error if the torque scale is still a preset name."""
        if isinstance(self.torque_scale, str):
            raise ValueError(
                "torque_scale='radius' needs the object: build the model with "
                "GraspModel.for_mesh(mesh, ...) or call model.resolve(mesh)")


def _check_positive(name, value):
    if value is None:
        raise ValueError(f"{name} must be positive, got None")
    if isinstance(value, str):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    if not _is_concrete(value):
        return
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if np.any(arr <= 0):
        raise ValueError(f"{name} must be > 0, got {value!r}")


def _dot3(a, b):
    # Fixed summation order (see gqjax.linalg_small.dot).
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def tangent_frame(normal: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Unit normal and the deterministic tangent pair of one contact.

    Args:
      normal: (3,) inward normal, not necessarily unit.
    Returns:
      ``(n, t1, t2)``, each (3,), right-handed: ``t1 x t2 = n``.  A zero normal
      gives NaN-free garbage; callers flag it as invalid input.
    """
    nn = jnp.sqrt(_dot3(normal, normal))
    n = normal / jnp.where(nn > 0, nn, 1.0)
    k = jnp.argmin(jnp.abs(n))
    e = jax.nn.one_hot(k, 3, dtype=n.dtype)
    t = e - _dot3(e, n) * n
    tn = jnp.sqrt(_dot3(t, t))
    t1 = t / jnp.where(tn > 0, tn, 1.0)
    t2 = jnp.cross(n, t1)
    return n, t1, t2
