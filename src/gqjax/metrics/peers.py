"""Other tools' numbers, grasp for grasp: Dex-Net's ``ferrari_canny_L1`` and
GraspIt!'s epsilon quality.

A user coming from Dex-Net or GraspIt! first needs that tool's own number for
the same grasp.  Both are the L1 Ferrari-Canny quality of a linearized-cone
wrench set, but each builds its wrenches and reports edge cases its own way
(README, "Coming from Dex-Net / GraspIt!"):

* Dex-Net: its tangent frame (``GraspModel(tangent_frame="dexnet")``), its
  soft finger (two pure-torque columns ``[0, +-pi r^2 mu s n]`` per contact,
  ``soft_model="dexnet"``), torques ``s (p - c) x f`` about the centre of mass.
  Its force-closure test: the minimum-norm point of all columns, with the QP
  regulariser ``1e-10 I``, is at most 1e-3 from the origin and more than 5 of
  its convex weights exceed 1e-4; otherwise (or when Qhull fails on a flat set)
  the value is 0.0.  Its value is the smallest regularised QP value
  ``sqrt(|F v|^2 + 1e-10 |v|^2)`` over the hull's facets ``F``.
* GraspIt!: its tangent frame (``tangent_frame="graspit"``), torques
  ``(p - c) x f / maxRadius`` about the centre of gravity, Qhull with joggle
  (``QJ``); epsilon is the joggled hull's smallest facet distance, or -1.0
  when the origin is outside it.

:func:`quality` builds the peer's wrenches on the host in float64 with the
peer's own operations (:func:`dexnet_grasp_matrix`, :func:`graspit_wrenches`)
and solves them with
:func:`gqjax.point_set_quality`, so the result carries gqjax's certified
signed value, bounds and status as always; the peer's number is the extra
field :attr:`PeerQuality.peer_value`.  Dex-Net's value needs its regularised
QPs, which run on the host (numpy) per grasp: the one over all columns, and
the one over the nearest facet's vertices (found from gqjax's weakest
direction).  Where Dex-Net's number depends on how Qhull triangulates the hull
(the origin on or outside the boundary, or a facet that is not a simplex; its
value there is the regulariser's ``sqrt(1e-10 |v|^2)`` over Qhull's simplices)
the facet QPs run over scipy's Qhull triangulation, as Dex-Net's do over
pyhull's.  GraspIt!'s number comes from Qhull with joggle on its wrenches,
as GraspIt! computes it (:func:`graspit_value`).

Everything here is host code around the public engine calls; nothing is
differentiable (the peers' numbers are not: Dex-Net's has a 0.0 cliff,
GraspIt!'s a -1.0 one).
"""

from __future__ import annotations

import copy
from typing import Any, NamedTuple, Optional

import jax
import jax.numpy as jnp
import numpy as np

from gqjax import defaults
from gqjax.engine import Config, Quality, Status
from gqjax.metrics.gws import point_set_quality
from gqjax.wrench.model import GraspModel
from gqjax.wrench import cones as wrench_lib

__all__ = ["PEERS", "PRESETS", "PeerQuality", "dexnet_grasp_matrix", "dexnet_value",
           "graspit_value", "graspit_wrenches", "min_norm_regularized", "preset", "quality",
           "score"]

PEERS = ("dexnet", "graspit")

# The presets, mirrored by configs/<name>.yaml (a test keeps the two equal).
# Dex-Net 2.0's shipped quality config: ferrari_canny_L1, friction_coef 0.5,
# num_cone_faces 8, soft_fingers 1, finger_radius 0.005 m, torque_scaling
# 1000, moments about the centre of mass.  GraspIt!: 8 friction edges,
# 1 / maxRadius, the centre of gravity (friction from its material table;
# 0.5 here, override it per grasp file or with friction=).
PRESETS = {
    "dexnet": {"peer": "dexnet", "model": {
        "friction": 0.5, "cone": 8, "norm": "l1", "torque_scale": 1000.0, "center": "com",
        "soft_finger": 0.005, "soft_model": "dexnet", "tangent_frame": "dexnet"}},
    "dexnet-hard": {"peer": "dexnet", "model": {
        "friction": 0.5, "cone": 8, "norm": "l1", "torque_scale": 1000.0, "center": "com",
        "soft_finger": None, "soft_model": "dexnet", "tangent_frame": "dexnet"}},
    "graspit": {"peer": "graspit", "model": {
        "friction": 0.5, "cone": 8, "norm": "l1", "torque_scale": "radius", "center": "com",
        "soft_finger": None, "soft_model": "elliptic", "tangent_frame": "graspit"}},
}


class PeerQuality(NamedTuple):
    """gqjax's certified quality of the peer's wrench set, plus the peer's number.

    Every field has the batch shape (``direction`` adds a trailing 6).

    Attributes:
      value, lower, upper, force_closure, iterations, status, direction: as
        :class:`gqjax.Quality`, for ``W = conv`` of the peer's wrenches:
        ``value`` (= ``lower``) is gqjax's certified signed value.
      peer_value: the peer's own number (Dex-Net: >= 0, 0.0 when its
        force-closure test fails; GraspIt!: epsilon, -1.0 outside); NaN for
        rows flagged ``INVALID_INPUT``.
      peer_force_closure: the peer's own force-closure verdict (Dex-Net: its
        test passed; GraspIt!: ``peer_value > 0``).
      peer: ``"dexnet"`` or ``"graspit"``.
    """

    value: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    force_closure: np.ndarray
    iterations: np.ndarray
    status: np.ndarray
    direction: np.ndarray
    peer_value: np.ndarray
    peer_force_closure: np.ndarray
    peer: str

    @property
    def certified(self) -> Quality:
        """gqjax's own :class:`gqjax.Quality` of the same wrench set."""
        return Quality(*self[:7])


# --- presets ----------------------------------------------------------------------

def preset(name: str, mesh=None, *, center: Any = None, friction: Any = None):
    """The model and peer of a preset.

    Args:
      name: ``"dexnet"``, ``"dexnet-hard"`` or ``"graspit"``.
      mesh: the object (trimesh, path or (N, 3) vertices): the centre of mass
        and GraspIt!'s 1 / maxRadius come from it.
      center: explicit (3,) torque centre instead of the mesh's centre of mass
        (with no mesh and no centre: the origin).
      friction: overrides the preset's friction (scalar or (..., m)).
    Returns:
      ``(GraspModel, peer)``.
    Raises:
      ValueError: an unknown name, or GraspIt!'s radius scale without a mesh.
    """
    if name not in PRESETS:
        raise ValueError(f"unknown peer preset {name!r}; choose one of {tuple(PRESETS)}")
    spec = copy.deepcopy(PRESETS[name])
    fields = spec["model"]
    fields.pop("center")
    if friction is not None:
        fields["friction"] = friction
    model = GraspModel(**fields)
    if mesh is not None:
        model = model.resolve(mesh, center="com" if center is None else center)
    elif center is not None:
        model = model.replace(center=np.asarray(center, float))
    if isinstance(model.torque_scale, str):
        raise ValueError(f"preset {name!r} scales torques by 1 / maxRadius of the object: "
                         "pass mesh=")
    return model, spec["peer"]


def score(points, normals, name: str, mesh=None, *, center: Any = None, friction: Any = None,
          mask=None, config: Optional[Config] = None) -> PeerQuality:
    """:func:`quality` under a named preset (see :func:`preset`)."""
    model, peer = preset(name, mesh, center=center, friction=friction)
    return quality(points, normals, model, peer, mask=mask, config=config)


# --- the batched wrench sets --------------------------------------------------------

@jax.jit
def _wrench_sets(points, normals, friction, model):
    def one(p, n, mu):
        return wrench_lib.contact_wrench_sets(p, n, model.replace(friction=mu))

    return jax.vmap(one)(points, normals, friction)


def _builds_like(model: GraspModel, peer: str) -> bool:
    """Whether the peer's own construction (:func:`dexnet_grasp_matrix`,
    :func:`graspit_wrenches`) gives the model's wrenches: the peer's frame,
    its finger model (GraspIt!: hard fingers), one torque scale and centre."""
    soft_ok = model.soft_finger is None or (peer == "dexnet" and model.soft_model == "dexnet"
                                            and np.ndim(model.soft_finger) == 0)
    return (isinstance(model.tangent_frame, str) and model.tangent_frame == peer and soft_ok
            and np.ndim(model.torque_scale) == 0
            and (model.center is None or np.shape(model.center) == (3,)))


def _row_valid(points, normals, mask, friction) -> np.ndarray:
    """(B,) host check: used contacts finite, normals non-zero, friction > 0."""
    finite = np.all(np.isfinite(points), -1) & np.all(np.isfinite(normals), -1)
    with np.errstate(invalid="ignore"):
        ok = finite & (np.sum(np.where(np.isfinite(normals), normals, 0) ** 2, -1) > 0)
        ok &= np.isfinite(friction) & (friction > 0)
    return np.all(ok | ~mask, -1) & np.any(mask, -1)


def quality(points, normals, model: GraspModel, peer: str, *, mask=None,
            config: Optional[Config] = None) -> PeerQuality:
    """The peer's number and gqjax's certified quality of the peer's wrenches.

    Args:
      points: (..., m, 3) contact points.
      normals: (..., m, 3) inward contact normals (need not be unit).
      model: a linearized L1 :class:`gqjax.GraspModel` with a numeric torque
        scale (usually from :func:`preset`); its ``tangent_frame`` and
        ``soft_model`` are honoured.
      peer: ``"dexnet"`` or ``"graspit"``: whose conventions ``peer_value``
        follows.
      mask: optional (..., m) bool contacts in use.
      config: :class:`gqjax.Config` for the point-set solve.
    Returns:
      :class:`PeerQuality` with the batch shape ``...`` (numpy arrays).
    Raises:
      ValueError: an unknown peer, a model that is not L1 with ``cone=k``,
        an unresolved ``torque_scale="radius"``, or bad shapes.
    """
    if peer not in PEERS:
        raise ValueError(f"unknown peer {peer!r}; choose one of {PEERS}")
    if not isinstance(model, GraspModel):
        raise ValueError(f"model must be a gqjax.GraspModel, got {type(model).__name__}")
    if model.norm != "l1" or not model.linearized:
        raise ValueError(f"{peer}'s quality is the L1 metric of a linearized cone: the model "
                         f"needs norm='l1' and cone=k, got norm={model.norm!r}, "
                         f"cone={model.cone!r}")
    model.require_numeric_scale(conventions=False)
    p = np.asarray(points, np.float64)
    n = np.asarray(normals, np.float64)
    if p.ndim < 2 or p.shape[-1] != 3 or p.shape != n.shape:
        raise ValueError(f"points and normals must both have shape (..., m, 3), got "
                         f"{p.shape} and {n.shape}")
    batch_shape, m = p.shape[:-2], p.shape[-2]
    if m < 1:
        raise ValueError("a grasp needs at least one contact")
    mk = np.ones(batch_shape + (m,), bool) if mask is None else np.asarray(mask)
    if mk.dtype != bool:
        raise ValueError(f"mask must be boolean, got dtype {mk.dtype}")
    try:
        mk = np.broadcast_to(mk, batch_shape + (m,))
        mu = np.broadcast_to(np.asarray(model.friction, np.float64), batch_shape + (m,))
    except ValueError as exc:
        raise ValueError(f"mask / friction do not broadcast to the contacts' shape "
                         f"{batch_shape + (m,)}") from exc
    B = int(np.prod(batch_shape, dtype=np.int64))
    p, n, mk, mu = p.reshape(B, m, 3), n.reshape(B, m, 3), mk.reshape(B, m), mu.reshape(B, m)
    valid = _row_valid(p, n, mk, mu)
    # Invalid rows get harmless inputs here and NaN wrenches below, which the
    # point-set solve flags INVALID_INPUT without touching the other rows.
    safe = valid[:, None] & mk
    p_s = np.where(safe[..., None], p, 0.0)
    n_s = np.where(safe[..., None], n, [0.0, 0.0, 1.0])
    mu_s = np.where(safe, mu, 0.5)
    k = model.edges
    # Columns in Dex-Net's grasp-matrix order: every contact's cone edges,
    # then the +torsion column of every contact, then the -torsion ones
    # (Qhull's triangulation, and so Dex-Net's boundary values, follow the
    # input order).
    order = np.concatenate([np.arange(m * k).reshape(m, k)[:, :model.cone].ravel(),
                            np.arange(m * k).reshape(m, k)[:, model.cone:].T.ravel()])
    # The peers' own constructions on the host, in float64 whatever JAX's
    # precision: their numbers follow the last bits of these wrenches.
    center = np.zeros(3) if model.center is None else np.asarray(model.center, np.float64)
    if peer == "dexnet" and _builds_like(model, "dexnet"):
        W = dexnet_grasp_matrix(p_s, n_s, mu_s, edges=int(model.cone),
                                torque_scale=float(model.torque_scale), center=center,
                                finger_radius=model.soft_finger)
    elif peer == "graspit" and _builds_like(model, "graspit"):
        W = graspit_wrenches(p_s, n_s, mu_s, edges=int(model.cone),
                             max_radius=1.0 / float(model.torque_scale), center=center)
    else:
        # Another frame or soft finger: gqjax's traced construction (in
        # JAX's precision: float32 unless jax_enable_x64).
        W = np.asarray(_wrench_sets(jnp.asarray(p_s), jnp.asarray(n_s), jnp.asarray(mu_s),
                                    model.replace(friction=0.5)), np.float64)
        W = W.reshape(B, m * k, 6)[:, order]
    W[~valid] = np.nan
    wmask = np.repeat(mk, k, axis=1)[:, order]
    q = point_set_quality(W, mask=wmask, config=config)
    q = Quality(*(np.asarray(x) for x in q))
    if peer == "dexnet":
        pv, pfc = dexnet_value(W, q, mask=wmask)
    else:
        pv, pfc = graspit_value(W, q, mask=wmask)
    fields = [x.reshape(batch_shape + x.shape[1:]) for x in (*q, pv, pfc)]
    return PeerQuality(*fields, peer=peer)


# --- Dex-Net's grasp matrix, built as Dex-Net builds it -----------------------------
#
# On the hull's boundary (Dex-Net's soft-finger columns put the origin there
# whenever the hard-finger part is not in force closure) Dex-Net's number is
# the regulariser's sqrt(1e-10 |v|^2) over the simplex of Qhull's
# triangulation that holds the origin, and which simplex that is follows the
# last bits of the grasp matrix.  gqjax's traced wrenches
# (gqjax.wrench.cones: XLA's sin/cos, basis times coefficients) round
# differently, so the peer's grasp matrix is built here on the host with
# Dex-Net's own operations in Dex-Net's order (numpy ufuncs, LAPACK's SVD):
# a line-by-line reimplementation of Dex-Net gets the same bits, the same
# triangulation and so the same number.  Every step below is elementwise
# IEEE arithmetic, so batching it changes no bit (tests/test_peers.py checks
# it against a per-contact loop).

def dexnet_grasp_matrix(points, normals, friction, *, edges: int, torque_scale: float,
                        center, finger_radius: Optional[float] = None) -> np.ndarray:
    """Dex-Net's grasp matrix, column for column and bit for bit (host numpy).

    Dex-Net (``contacts.py``, ``quality.py``): the inward normal ``n``; ``(x,
    y)`` the last two columns of ``U`` from the SVD of ``n`` as a (3, 1)
    matrix, ``y`` negated when ``(x cross y).n < 0``; ``t1 = cos(a) x + sin(a)
    y`` for the first of the angles ``a = 0, d, d + d, ...`` (``d = 2 pi /
    1000``) with the largest positive x component (``a = 0`` if none);
    ``t2 = n x t1``; edges ``f_j = n + mu (t1 cos(2 pi (j / k)) + t2 sin(2 pi
    (j / k)))``; torques ``s ((p - c) x f_j)``; soft finger
    ``+-(((pi r^2) mu) n) s`` as pure torques.

    Args:
      points: (..., m, 3) contact points.
      normals: (..., m, 3) inward normals; used as given when their length is
        1 to within ``PEER_UNIT_NORMAL_TOL`` (Dex-Net's contacts carry unit
        normals), normalised otherwise.
      friction: (..., m) friction coefficients.
      edges: k, the cone's edges (Dex-Net's ``num_cone_faces``).
      torque_scale: s (Dex-Net's ``torque_scaling``).
      center: (3,) torque centre (Dex-Net: the object's centre of mass).
      finger_radius: r of Dex-Net's soft finger, or None for hard fingers.
    Returns:
      (..., m k [+ 2 m], 6) the grasp matrix's columns as rows, in Dex-Net's
      order: contact 0's k edges, contact 1's, ...; then the +torsion column
      of every contact, then the -torsion ones.
    """
    p = np.asarray(points, np.float64)
    n = _unit_normals(normals)
    mu = np.broadcast_to(np.asarray(friction, np.float64), p.shape[:-1])[..., None]
    # The contact frame (Dex-Net's Contact3D.tangents).
    U = np.linalg.svd(n[..., :, None])[0]
    x, y = U[..., :, 1], U[..., :, 2]
    y = np.where((np.sum(np.cross(x, y) * n, -1) < 0)[..., None], -y, y)
    theta = _dexnet_sample_angles()
    along_x = np.cos(theta) * x[..., 0:1] + np.sin(theta) * y[..., 0:1]
    best = np.argmax(along_x, axis=-1)
    best = np.where(np.take_along_axis(along_x, best[..., None], -1)[..., 0] > 0, best, 0)
    a = theta[best][..., None]
    t1 = np.cos(a) * x + np.sin(a) * y
    t2 = np.cross(n, t1)
    # The cone edges (Contact3D.friction_cone) and their torques (Contact3D.torques).
    j = np.arange(edges, dtype=np.float64) / float(edges)
    c, s_ = np.cos(2 * np.pi * j)[:, None], np.sin(2 * np.pi * j)[:, None]
    f = n[..., None, :] + mu[..., None] * (t1[..., None, :] * c + t2[..., None, :] * s_)
    arm = p - np.asarray(center, np.float64)
    torque = np.cross(arm[..., None, :], f)
    cols = np.concatenate([f, torque_scale * torque], -1)
    cols = cols.reshape(p.shape[:-2] + (-1, 6))
    if finger_radius is None:
        return cols
    # The soft finger's pure-torque columns (PointGraspMetrics3D.grasp_matrix).
    torsion = np.pi * finger_radius ** 2 * mu * n * torque_scale
    zero = np.zeros_like(torsion)
    return np.concatenate([cols, np.concatenate([zero, torsion], -1),
                           np.concatenate([zero, -torsion], -1)], -2)


def _unit_normals(normals) -> np.ndarray:
    # The peers' contacts carry unit normals and use them as given:
    # renormalising an already-unit one moves a third of them by an ulp.
    n = np.asarray(normals, np.float64)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(np.abs(length - 1.0) <= defaults.PEER_UNIT_NORMAL_TOL, n, n / length)


def _dexnet_sample_angles() -> np.ndarray:
    # Accumulated by repeated addition of 2 pi / N, as Dex-Net's loop does.
    samples = int(defaults.DEXNET_TANGENT_SAMPLES)
    step, theta, out = 2 * np.pi / float(samples), 0, []
    for _ in range(samples):
        out.append(theta)
        theta = theta + step
    return np.asarray(out, np.float64)


# --- GraspIt! ---------------------------------------------------------------------

def graspit_wrenches(points, normals, friction, *, edges: int, max_radius: float,
                     center) -> np.ndarray:
    """GraspIt!'s L1 wrenches, built in the order of its definition (host numpy).

    GraspIt!: ``tX = normalize(n x e_x)`` (``n x e_z`` when ``n`` is parallel
    to ``e_x``), ``tY = n x tX``; edges ``f_i = n + mu (cos(a_i) tX + sin(a_i)
    tY)``, ``a_i = 2 pi i / k``; torques ``((p - c) x f_i) / maxRadius`` about
    the centre of gravity.  Its joggled Qhull (:func:`graspit_value`) retries
    with a larger joggle where a hull is nearly flat, and how often follows
    the input's last bits: so the wrenches are built here with that
    definition's operations, not by gqjax's traced construction.

    Args:
      points: (..., m, 3) contact points.
      normals: (..., m, 3) inward normals; used as given when unit to
        ``PEER_UNIT_NORMAL_TOL`` (GraspIt!'s contacts carry unit normals),
        normalised otherwise.
      friction: (..., m) friction coefficients.
      edges: k, the friction edges per contact.
      max_radius: the object's largest vertex distance from ``center``.
      center: (3,) the centre of gravity.
    Returns:
      (..., m k, 6) wrenches, contact by contact, edge by edge.
    """
    p = np.asarray(points, np.float64)
    n = _unit_normals(normals)
    mu = np.broadcast_to(np.asarray(friction, np.float64), p.shape[:-1])[..., None, None]
    tx = np.cross(n, [1.0, 0.0, 0.0])
    parallel = np.linalg.norm(tx, axis=-1, keepdims=True) <= defaults.GRASPIT_PARALLEL_TOL
    tx = np.where(parallel, np.cross(n, [0.0, 0.0, 1.0]), tx)
    tx = tx / np.linalg.norm(tx, axis=-1, keepdims=True)
    ty = np.cross(n, tx)
    a = 2 * np.pi * np.arange(edges, dtype=np.float64) / edges
    c, s_ = np.cos(a)[:, None], np.sin(a)[:, None]
    f = n[..., None, :] + mu * (c * tx[..., None, :] + s_ * ty[..., None, :])
    torque = np.cross((p - np.asarray(center, np.float64))[..., None, :], f) / max_radius
    return np.concatenate([f, torque], -1).reshape(p.shape[:-2] + (-1, 6))



def graspit_value(wrenches, q: Quality, *, mask=None):
    """GraspIt!'s epsilon of its L1 wrench set, computed as GraspIt! does.

    GraspIt! (``QualEpsilon`` on its L1 grasp wrench space) runs Qhull with
    joggle (``QJ``) on the wrenches and reports the smallest facet distance,
    or -1.0 when a facet has the origin outside.  The joggle moves every
    coordinate by ~1e-11 of the wrench scale, so near the boundary (and for
    values below ~1e-5 S) GraspIt!'s number is the joggled hull's, not the
    exact one: the peer's number here is that joggled hull's too, from the
    same Qhull with the same (fixed) joggle seed, so that a reimplementation
    of GraspIt!'s definition gets the same number.  gqjax's exact value is
    ``q.value``.

    Args:
      wrenches: (B, n, 6) GraspIt!'s wrenches.
      q: gqjax's :class:`gqjax.Quality` of ``conv(wrenches)`` (batch B): rows
        it flags ``INVALID_INPUT`` get NaN.
      mask: optional (B, n) bool wrenches in use.
    Returns:
      ``(value (B,), force_closure (B,) bool)``: epsilon when the origin is
      inside the joggled hull, else -1.0 (also when Qhull fails); NaN for
      invalid rows.
    """
    W = np.asarray(wrenches, np.float64)
    mk = np.ones(W.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    invalid = (np.asarray(q.status) & int(Status.INVALID_INPUT)) != 0
    out = np.full(W.shape[0], np.nan)
    for b in np.flatnonzero(~invalid):
        out[b] = _graspit_one(W[b][mk[b]])
    return out, (out > 0) & ~invalid


def _graspit_one(G):
    """GraspIt!'s epsilon of one wrench set G (n, 6) (host Qhull, ``QJ``)."""
    import scipy.spatial

    try:
        hull = scipy.spatial.ConvexHull(G, qhull_options=defaults.GRASPIT_QHULL_OPTIONS)
    except (scipy.spatial.QhullError, ValueError):
        return defaults.GRASPIT_NOT_FORCE_CLOSURE
    offsets = hull.equations[:, -1]         # n.x + offset <= 0 inside
    if np.any(offsets > 0):
        return defaults.GRASPIT_NOT_FORCE_CLOSURE
    return float(np.min(-offsets))


# --- Dex-Net ------------------------------------------------------------------------

def dexnet_value(wrenches, q: Quality, *, mask=None):
    """Dex-Net's ``ferrari_canny_L1`` from its grasp matrix and gqjax's quality.

    Args:
      wrenches: (B, n, 6) the columns of Dex-Net's grasp matrix (torques
        already scaled, soft-finger columns included).
      q: gqjax's :class:`gqjax.Quality` of ``conv(wrenches)`` (batch B); its
        weakest direction picks the nearest facet.
      mask: optional (B, n) bool columns in use.
    Returns:
      ``(value (B,), force_closure (B,) bool)``: 0.0 where Dex-Net's
      force-closure test fails or the set is flat (Qhull fails), else the
      regularised distance ``sqrt(|F v|^2 + 1e-10 |v|^2)`` of the nearest
      facet ``F``; NaN for invalid rows.
    """
    W = np.asarray(wrenches, np.float64)
    mk = np.ones(W.shape[:2], bool) if mask is None else np.asarray(mask, bool)
    status = np.asarray(q.status)
    direction = np.asarray(q.direction)
    out = np.full(W.shape[0], np.nan)
    fc = np.zeros(W.shape[0], bool)
    for b in range(W.shape[0]):
        if status[b] & int(Status.INVALID_INPUT):
            continue
        out[b], fc[b] = _dexnet_one(W[b][mk[b]], direction[b], float(np.asarray(q.value)[b]))
    return out, fc


def _dexnet_one(G, u, q_value):
    """Dex-Net's value and force-closure verdict of one grasp matrix G (n, 6),
    given gqjax's certified value and weakest direction u of conv(G)."""
    reg = defaults.DEXNET_REGULARIZER
    S = float(np.max(np.linalg.norm(G, axis=1)))
    centred = G - G.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if len(sv) < 6 or sv[5] <= defaults.PEER_FLAT_RTOL * max(sv[0], 1e-300):
        return defaults.DEXNET_NOT_FORCE_CLOSURE, False   # flat: Qhull fails
    norm0, weights = min_norm_regularized(G, reg)
    if (norm0 > defaults.DEXNET_WRENCH_NORM_THRESH
            or np.sum(weights > defaults.DEXNET_WEIGHT_THRESH) <= defaults.DEXNET_MIN_SUPPORT):
        return defaults.DEXNET_NOT_FORCE_CLOSURE, False
    # Dex-Net takes the least regularised QP value over the facets of
    # Qhull's triangulated hull.  With the origin clearly inside, that is the
    # facet nearest the origin: the points supporting W in gqjax's weakest
    # direction u (points below that plane must stay out, or their hull would
    # reach closer to the origin: hence the tight PEER_FACE_RTOL).  When that
    # facet is a simplex with the foot point inside, no triangulation can
    # change its QP, and Qhull is not needed.
    # (u must be accurate to far below PEER_FACE_RTOL: float64 only.)
    if u.dtype == np.float64 and q_value > defaults.PEER_BOUNDARY_RTOL * S:
        h = G @ u
        face = _unique_rows(G[h >= h.max() - defaults.PEER_FACE_RTOL * S], S)
        if len(face) == 6 and np.linalg.matrix_rank(face[1:] - face[0]) == 5:
            value, w = min_norm_regularized(face, reg)
            if np.all(w > 0):
                return value, True
    # On the boundary (Dex-Net's soft-finger columns put the origin there
    # whenever the hard-finger part is not in force closure), outside it, or
    # on a degenerate facet, Dex-Net's number is the regulariser's
    # sqrt(1e-10 |v|^2) over whichever simplices Qhull's triangulation has:
    # take them from Qhull, as Dex-Net does.
    return _qhull_facet_min(G, reg), True


def _unique_rows(P, S):
    """P without repeated points (Qhull keeps one vertex per location)."""
    keep = []
    for i, row in enumerate(P):
        if all(np.max(np.abs(row - P[j])) > defaults.PEER_FACE_RTOL * S for j in keep):
            keep.append(i)
    return P[keep]


def _qhull_facet_min(G, reg):
    """Least regularised facet QP over Qhull's triangulated hull of G (n, 6)."""
    import scipy.spatial

    try:
        hull = scipy.spatial.ConvexHull(G)
    except scipy.spatial.QhullError:
        return defaults.DEXNET_NOT_FORCE_CLOSURE
    # A facet's QP is at least its hyperplane's distance: visit the nearest
    # planes first and stop once no plane can beat the best facet.
    plane = np.abs(hull.equations[:, -1])
    best = np.inf
    for f in np.argsort(plane):
        if plane[f] >= best:
            break
        best = min(best, min_norm_regularized(G[hull.simplices[f]], reg)[0])
    return float(best)


def min_norm_regularized(points, regularizer: float = 0.0):
    """``min_v sqrt(|P^T v|^2 + r |v|^2)`` over convex weights ``v`` (Wolfe).

    Dex-Net's QP ("min-norm vector in facet") with its regulariser ``r``: the
    minimum-norm point of the augmented points ``[p_j, sqrt(r) e_j]``, found
    exactly by Wolfe's algorithm (host code, float64).  The augmented form
    keeps the objective free of the cancellation a Gram matrix would suffer
    when the origin lies in ``conv(P)``.

    Args:
      points: (n, d) points ``p_j``.
      regularizer: ``r >= 0``.
    Returns:
      ``(norm, weights (n,))``.
    """
    P = np.asarray(points, np.float64)
    if P.ndim != 2 or len(P) == 0 or not np.all(np.isfinite(P)):
        raise ValueError(f"points must be a finite non-empty (n, d) array, got {P.shape}")
    n = len(P)
    Z = np.concatenate([P, np.sqrt(regularizer) * np.eye(n)], axis=1)
    zmax = float(np.max(np.linalg.norm(Z, axis=1)))
    eps = np.finfo(np.float64).eps
    sq = np.einsum("ij,ij->i", Z, Z)
    corral = [int(np.argmin(sq))]
    lam = np.ones(1)
    x = Z[corral[0]].copy()
    for _ in range(defaults.PEER_QP_MAX_ITERS):
        xx = float(x @ x)
        proj = Z @ x
        j = int(np.argmin(proj))
        # Wolfe's optimality test, at the rounding of x . z_j.
        if proj[j] >= xx - 8 * eps * zmax * np.sqrt(xx) * np.sqrt(Z.shape[1]) or j in corral:
            break
        corral.append(j)
        lam = np.append(lam, 0.0)
        while True:                       # minor cycle: affine hull of the corral
            alpha = _affine_min_norm(Z[corral])
            if np.all(alpha > 0):
                lam = alpha
                break
            # Line search towards alpha until the first weight reaches 0;
            # that point (at least) leaves the corral.
            denom = lam - alpha
            ratio = np.where((alpha <= 0) & (denom > 0), lam / np.where(denom > 0, denom, 1.0),
                             np.where(alpha <= 0, 0.0, np.inf))
            i = int(np.argmin(ratio))
            lam = lam + ratio[i] * (alpha - lam)
            lam[i] = 0.0
            keep = lam > 0
            corral = [c for c, kp in zip(corral, keep) if kp]
            lam = lam[keep]
            lam = lam / lam.sum()
        x = lam @ Z[corral]
    weights = np.zeros(n)
    weights[corral] = lam
    return float(np.sqrt(x @ x)), weights


def _affine_min_norm(Zc):
    """Weights (sum 1) of the point of aff(Zc rows) nearest the origin."""
    if len(Zc) == 1:
        return np.ones(1)
    D = (Zc[1:] - Zc[0]).T                      # (d, c-1)
    beta = np.linalg.lstsq(D, -Zc[0], rcond=None)[0]
    return np.concatenate([[1.0 - beta.sum()], beta])
