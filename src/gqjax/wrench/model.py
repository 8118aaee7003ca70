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

The tangent frame (``tangent_frame=``) fixes where the k rim points of a
linearized cone sit; it changes nothing for exact cones.  Every rule returns
``t1`` and ``t2 = n x t1``, so ``(t1, t2, n)`` is right-handed:

* ``"gqjax"`` (default): with ``e_k`` the coordinate axis along which ``|n|`` is
  smallest (lowest index on ties), ``t1 = normalize(e_k - (e_k.n) n)``.
* ``"dexnet"``: Dex-Net's rule.  ``(x, y)`` = the last two columns of the SVD
  basis ``U`` of the (3, 1) inward normal (LAPACK's Householder reflector; ``y``
  negated when ``(x cross y).n < 0``); ``t1`` is the first of the 1000 sampled
  directions ``cos(a) x + sin(a) y`` with the largest x component (``t1 = x``
  when none is positive, i.e. ``n`` parallel to x).
* ``"graspit"``: GraspIt!'s rule, ``t1 = normalize(n x e_x)``, or
  ``normalize(n x e_z)`` when ``n`` is parallel to ``e_x``.
* a callable ``rule(n) -> t1`` for a unit (3,) normal (traceable; ``t1`` is
  projected onto the tangent plane and normalised here).

``soft_model=`` picks what ``soft_finger`` means: ``"elliptic"`` (default, the
elliptic torsional limit above) or ``"dexnet"``: Dex-Net's soft finger, two
extra pure-torque columns ``[0, +-pi r^2 mu s n]`` per contact, with
``soft_finger = r`` the finger radius (metres); L1 and linearized cones only.

Only :func:`gqjax.contact_wrench_sets` and :mod:`gqjax.metrics.peers` (which scores
those wrenches with :func:`gqjax.point_set_quality`) build wrenches with a
non-default frame or Dex-Net's soft finger.  The contact metrics'
compiled programs rebuild the model from ``(cone, norm)`` alone, so they
refuse such a model (:meth:`GraspModel.require_numeric_scale`) instead of
silently using the default frame.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional, Union

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults

NORMS = ("l1", "linf", "linf0")
TANGENT_FRAMES = ("gqjax", "dexnet", "graspit")
SOFT_MODELS = ("elliptic", "dexnet")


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
        point contacts with friction.  With ``soft_model="dexnet"``: Dex-Net's
        finger radius ``r`` (metres).
      tangent_frame: ``"gqjax"`` (default), ``"dexnet"``, ``"graspit"`` or a
        callable ``rule(n (3,)) -> t1 (3,)``; see the module docstring.
      soft_model: ``"elliptic"`` (default) or ``"dexnet"`` (pure-torque
        columns ``[0, +-pi r^2 mu s n]``; needs ``norm="l1"`` and ``cone=k``).

    ``friction``, ``torque_scale``, ``center`` and ``soft_finger`` are pytree
    leaves, so ``jax.grad`` can differentiate a metric with respect to them;
    ``cone``, ``norm``, ``tangent_frame`` and ``soft_model`` are static.
    """

    friction: Any = 0.5
    cone: Union[str, int] = "exact"
    norm: str = "l1"
    torque_scale: Any = 1.0
    center: Any = None
    soft_finger: Any = None
    tangent_frame: Union[str, Callable] = "gqjax"
    soft_model: str = "elliptic"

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
        frame = self.tangent_frame
        if not callable(frame) and (not isinstance(frame, str) or frame not in TANGENT_FRAMES):
            raise ValueError(f"tangent_frame must be one of {TANGENT_FRAMES} or a callable "
                             f"n -> t1, got {frame!r}")
        if not isinstance(self.soft_model, str) or self.soft_model not in SOFT_MODELS:
            raise ValueError(f"soft_model must be one of {SOFT_MODELS}, got {self.soft_model!r}")
        if self.soft_model == "dexnet" and self.soft_finger is not None:
            # Dex-Net's torsion columns carry no normal force: they are points
            # of an L1 set, not a per-finger force set a Minkowski sum or an
            # exact cone could take.
            if self.norm != "l1" or not self.linearized:
                raise ValueError("soft_model='dexnet' (pure-torque columns) needs norm='l1' "
                                 f"and a linearized cone=k, got norm={self.norm!r}, "
                                 f"cone={self.cone!r}")
        if self.center is not None and _is_concrete(self.center):
            c = np.asarray(self.center)
            if c.shape != (3,) or not np.all(np.isfinite(c)):
                raise ValueError(f"center must be a finite (3,) point, got {self.center!r}")

    # -- pytree protocol ---------------------------------------------------
    # Written by hand, not jax.tree_util.register_dataclass: that one rebuilds
    # nodes through the constructor, so __post_init__ would validate whatever
    # JAX puts in the leaves (vmap's in_axes ints, None placeholders, tracers
    # of batched leaves); unflattening here skips validation instead.
    def tree_flatten(self):
        return (self.friction, self.torque_scale, self.center, self.soft_finger), (
            self.cone, self.norm, self.tangent_frame, self.soft_model)

    @classmethod
    def tree_unflatten(cls, aux, leaves):
        """Rebuild from static ``aux`` and leaves, without validation.

        ``aux`` is ``(cone, norm[, tangent_frame, soft_model])``: the engine
        rebuilds models from ``(cone, norm)`` alone, which gives the default
        frame and soft model.
        """
        obj = object.__new__(cls)
        friction, torque_scale, center, soft = leaves
        frame = aux[2] if len(aux) > 2 else "gqjax"
        soft_model = aux[3] if len(aux) > 3 else "elliptic"
        for name, val in (("friction", friction), ("cone", aux[0]), ("norm", aux[1]),
                          ("torque_scale", torque_scale), ("center", center),
                          ("soft_finger", soft), ("tangent_frame", frame),
                          ("soft_model", soft_model)):
            object.__setattr__(obj, name, val)
        return obj

    # -- helpers -------------------------------------------------------------
    @property
    def linearized(self) -> bool:
        """True for a k-edge pyramid, False for the exact cone."""
        return self.cone != "exact"

    @property
    def default_conventions(self) -> bool:
        """True when the wrenches follow gqjax's own frame and soft finger.

        The tangent frame only moves a linearized cone's rim points, so any
        frame counts as default for an exact cone.
        """
        frame_ok = self.tangent_frame == "gqjax" or not self.linearized
        soft_ok = self.soft_model == "elliptic" or self.soft_finger is None
        return frame_ok and soft_ok

    @property
    def edges(self) -> int:
        """Number of primitive wrenches per contact of a linearized model."""
        if not self.linearized:
            raise ValueError("an exact cone has no finite set of primitive wrenches; "
                             "use cone=k for a k-edge pyramid")
        return int(self.cone) + (2 if self.soft_finger is not None else 0)

    def generator_count(self, contacts: int) -> int:
        """Points whose convex hull is W, for ``contacts`` contacts (0: exact cone).

        With ``k' = edges`` primitive wrenches per contact: ``m k'`` for
        ``"l1"`` (the union), ``k'^m`` for ``"linf"`` (the Minkowski sum) and
        ``(k' + 1)^m`` for ``"linf0"`` (each summand also holds the origin),
        capped at 1e9 (the count only sizes default iteration limits).
        """
        if not self.linearized:
            return 0
        k, m = self.edges, int(contacts)
        if self.norm == "l1":
            return m * k
        per_contact = k + 1 if self.norm == "linf0" else k
        return int(min(float(per_contact) ** m, 1e9))

    def per_grasp(self, batch_shape: tuple, contacts: int, dtype) -> "GraspModel":
        """The model the engine's batched programs take: one pytree whose
        numeric leaves all carry the flattened batch axis ``B``.

        Args:
          batch_shape: the contacts' batch shape (``B = prod(batch_shape)``).
          contacts: m, contacts per grasp.
          dtype: the contacts' dtype.
        Returns:
          A GraspModel with ``friction (B, m)`` (one coefficient per contact),
          ``torque_scale (B,)``, ``center (B, 3)`` and ``soft_finger (B, m)``
          (or None); the static fields are this model's.
        Raises:
          ValueError: friction does not broadcast to the contacts, or the
            torque scale is unresolved.
        """
        from gqjax.wrench import checks

        self.require_numeric_scale(conventions=False)
        batch_shape, m = tuple(batch_shape), int(contacts)
        B = int(np.prod(batch_shape, dtype=np.int64))
        friction = checks.contact_friction(self.friction, batch_shape + (m,), dtype)
        center = jnp.zeros(3, dtype) if self.center is None else jnp.asarray(self.center, dtype)
        soft = None
        if self.soft_finger is not None:
            soft = jnp.broadcast_to(jnp.asarray(self.soft_finger, dtype), (B, m))
        # The leaves were validated with this model; tree_unflatten keeps the
        # static fields and skips re-validating traced leaves.
        leaves = (friction.reshape(B, m), jnp.broadcast_to(jnp.asarray(self.torque_scale, dtype),
                                                           (B,)),
                  jnp.broadcast_to(center, (B, 3)), soft)
        return type(self).tree_unflatten(self.tree_flatten()[1], leaves)

    def with_friction(self, friction) -> "GraspModel":
        """This model with another friction leaf, not re-validated: for
        traced or batched leaves inside the engine's programs (sanitised
        per row by the caller); use :meth:`replace` for user-facing copies."""
        leaves, aux = self.tree_flatten()
        return type(self).tree_unflatten(aux, (friction,) + tuple(leaves[1:]))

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
        from gqjax.geometry import mesh as contacts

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
                 soft_finger=None, tangent_frame: Union[str, Callable] = "gqjax",
                 soft_model: str = "elliptic") -> "GraspModel":
        """A model whose centre and torque scale come from ``mesh``.

        Defaults follow GraspIt!: torques about the centre of mass, scaled by
        the inverse of the largest vertex distance from it.
        """
        base = cls(friction=friction, cone=cone, norm=norm, torque_scale=torque_scale,
                   center=None, soft_finger=soft_finger, tangent_frame=tangent_frame,
                   soft_model=soft_model)
        return base.resolve(mesh, center=center)

    def require_numeric_scale(self, *, conventions: bool = True):
        """Raise a clear error if the model cannot be used as it stands.

        Args:
          conventions: also refuse a non-default tangent frame (linearized
            cones) or Dex-Net's soft finger.  The contact metrics call this
            with the default: their compiled programs rebuild the model from
            ``(cone, norm)`` alone and would silently use gqjax's frame.
            :func:`gqjax.contact_wrench_sets`, which honours both, passes
            False.
        Raises:
          ValueError: ``torque_scale`` is still ``"radius"``, or (with
            ``conventions``) the model uses another tool's conventions.
        """
        if isinstance(self.torque_scale, str):
            raise ValueError(
                "torque_scale='radius' needs the object: build the model with "
                "GraspModel.for_mesh(mesh, ...) or call model.resolve(mesh)")
        if conventions and not self.default_conventions:
            raise ValueError(
                f"tangent_frame={self.tangent_frame!r} / soft_model={self.soft_model!r} "
                "are honoured by gqjax.contact_wrench_sets and gqjax.metrics.peers only; score such "
                "a model with gqjax.metrics.peers.quality(...) or gqjax.point_set_quality("
                "contact_wrench_sets(...))")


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


def tangent_frame(normal: jax.Array, rule: Union[str, Callable] = "gqjax"
                  ) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Unit normal and the deterministic tangent pair of one contact.

    Args:
      normal: (3,) inward normal, not necessarily unit.
      rule: ``"gqjax"`` (default), ``"dexnet"``, ``"graspit"`` or a callable
        ``rule(n) -> t1``; see the module docstring.
    Returns:
      ``(n, t1, t2)``, each (3,), right-handed: ``t1 x t2 = n``.  A zero normal
      gives NaN-free garbage; callers flag it as invalid input.
    Raises:
      ValueError: an unknown rule name.
    """
    if isinstance(rule, str) and rule == "gqjax":
        return _gqjax_frame(normal)
    nn = jnp.sqrt(_dot3(normal, normal))
    n = normal / jnp.where(nn > 0, nn, 1.0)
    if isinstance(rule, str):
        if rule == "dexnet":
            t1 = _dexnet_tangent(n)
        elif rule == "graspit":
            t1 = _graspit_tangent(n)
        else:
            raise ValueError(f"unknown tangent frame {rule!r}; choose one of {TANGENT_FRAMES} "
                             "or pass a callable n -> t1")
    elif callable(rule):
        t = jnp.asarray(rule(n), n.dtype)
        if t.shape != (3,):
            raise ValueError(f"a tangent-frame callable must return a (3,) vector, got shape "
                             f"{t.shape}")
        t1 = _normalize(t - _dot3(t, n) * n)
    else:
        raise ValueError(f"tangent frame rule must be a name or a callable, got {rule!r}")
    return n, t1, jnp.cross(n, t1)


def _normalize(t):
    tn = jnp.sqrt(_dot3(t, t))
    return t / jnp.where(tn > 0, tn, 1.0)


# Dex-Net's angle grid, accumulated by repeated addition of 2 pi / N as its
# sampling loop does (the last angle differs from j * 2 pi / N by ~1e-13).
def _dexnet_angles(samples: int) -> np.ndarray:
    step, theta, out = 2.0 * np.pi / float(samples), 0.0, []
    for _ in range(samples):
        out.append(theta)
        theta = theta + step
    return np.asarray(out)


_DEXNET_ANGLES = _dexnet_angles(defaults.DEXNET_TANGENT_SAMPLES)


def _dexnet_tangent(n):
    """Dex-Net's t1 for a unit inward normal ``n`` (3,)."""
    # numpy's SVD of the (3, 1) column n is LAPACK's QR step: a Householder
    # reflector H = I - tau v v^T with H n = beta e_1.  Its last two columns
    # are U[:, 1:] (checked against numpy.linalg.svd to 1e-15), written out
    # here so that the frame is traceable.
    alpha = n[0]
    xnorm = jnp.sqrt(n[1] * n[1] + n[2] * n[2])
    beta = -jnp.copysign(jnp.sqrt(alpha * alpha + xnorm * xnorm), alpha)
    reflect = xnorm > 0                     # dlarfg: tau = 0 (H = I) when n ~ e_1
    tau = jnp.where(reflect, (beta - alpha) / beta, 0.0)
    denom = jnp.where(reflect, alpha - beta, 1.0)
    v = jnp.stack([jnp.ones_like(alpha), n[1] / denom, n[2] / denom])
    eye = jnp.eye(3, dtype=n.dtype)
    x = eye[1] - tau * v[1] * v
    y = eye[2] - tau * v[2] * v
    # Dex-Net makes (x, y, n) right-handed before sampling.
    y = jnp.where(_dot3(jnp.cross(x, y), n) < 0, -y, y)
    a = jnp.asarray(_DEXNET_ANGLES, n.dtype)
    cos, sin = jnp.cos(a), jnp.sin(a)
    along_x = cos * x[0] + sin * y[0]
    # First sample strictly above the running maximum, which starts at 0:
    # the first argmax if it is positive, else the first sample (a = 0).
    j = jnp.where(jnp.max(along_x) > 0, jnp.argmax(along_x), 0)
    return cos[j] * x + sin[j] * y


def _graspit_tangent(n):
    """GraspIt!'s t1 for a unit inward normal ``n`` (3,)."""
    t = jnp.stack([jnp.zeros_like(n[0]), n[2], -n[1]])          # n x e_x
    parallel = jnp.sqrt(_dot3(t, t)) <= defaults.GRASPIT_PARALLEL_TOL
    t = jnp.where(parallel, jnp.stack([n[1], -n[0], jnp.zeros_like(n[0])]), t)  # n x e_z
    return _normalize(t)


def _gqjax_frame(normal):
    nn = jnp.sqrt(_dot3(normal, normal))
    n = normal / jnp.where(nn > 0, nn, 1.0)
    k = jnp.argmin(jnp.abs(n))
    e = jax.nn.one_hot(k, 3, dtype=n.dtype)
    t = e - _dot3(e, n) * n
    tn = jnp.sqrt(_dot3(t, t))
    t1 = t / jnp.where(tn > 0, tn, 1.0)
    t2 = jnp.cross(n, t1)
    return n, t1, t2
