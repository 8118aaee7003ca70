"""Shared test utilities: seeded grasp samplers and reference comparisons."""

from __future__ import annotations

import math
from fractions import Fraction

import jax
import numpy as np

import gqjax
from gqjax.baselines import reference


def sphere_grasps(rng, n, m, radius=1.0):
    """(n, m, 3) points on a sphere and their inward normals."""
    p = rng.normal(size=(n, m, 3))
    p /= np.linalg.norm(p, axis=-1, keepdims=True)
    return radius * p, -p


def box_grasps(rng, n, m, extents=(0.2, 0.06, 0.04)):
    """(n, m, 3) points on a box surface and inward normals."""
    ext = np.asarray(extents, float) / 2
    areas = np.repeat([ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]], 2)
    face = rng.choice(6, size=(n, m), p=areas / areas.sum())
    axis, sign = face // 2, np.where(face % 2 == 0, 1.0, -1.0)
    pts = rng.uniform(-1, 1, size=(n, m, 3)) * ext
    np.put_along_axis(pts, axis[..., None], (sign * ext[axis])[..., None], axis=-1)
    nrm = np.zeros((n, m, 3))
    np.put_along_axis(nrm, axis[..., None], -sign[..., None], axis=-1)
    return pts, nrm


def mesh_grasps(rng, mesh, n, m):
    """(n, m, 3) surface samples of a trimesh mesh and inward face normals."""
    import trimesh

    seed = int(rng.integers(2**31))
    pts, faces = trimesh.sample.sample_surface(mesh, n * m, seed=seed)
    nrm = -np.asarray(mesh.face_normals)[faces]
    return np.asarray(pts).reshape(n, m, 3), nrm.reshape(n, m, 3)


def wrench_scale(points, normals, model):
    """The engine's wrench scale S (largest axis-wrench norm, at least 1)."""
    c = np.zeros(3) if model.center is None else np.asarray(model.center, float)
    n = normals / np.linalg.norm(normals, axis=-1, keepdims=True)
    tq = model.torque_scale * np.cross(points - c, n)
    return np.maximum(np.sqrt(1.0 + np.sum(tq * tq, axis=-1)).max(axis=-1), 1.0)


def point_scale(w, mask=None):
    norms = np.linalg.norm(w, axis=-1)
    if mask is not None:
        norms = np.where(mask, norms, 0.0)
    return norms.max(axis=-1)


def rel_err(value, ref, scale, floor=1e-3):
    """|value - ref| / max(|ref|, floor * scale): the project's accuracy measure."""
    value, ref, scale = (np.asarray(x, np.float64) for x in (value, ref, scale))
    return np.abs(value - ref) / np.maximum(np.abs(ref), floor * scale)


# One compiled program per (m, k) instead of ~30 eager dispatches per grasp.
_jit_wrench_sets = jax.jit(gqjax.contact_wrench_sets)


def padded_wrench_sets(grasps, model_for):
    """Stack per-grasp L1 wrench sets of different sizes into (n, N, 6) + mask."""
    sets = []
    for (p, nrm), model in zip(grasps, model_for):
        sets.append(np.asarray(_jit_wrench_sets(p, nrm, model), np.float64).reshape(-1, 6))
    nmax = max(len(s) for s in sets)
    W = np.zeros((len(sets), nmax, 6))
    mask = np.zeros((len(sets), nmax), bool)
    for i, s in enumerate(sets):
        W[i, :len(s)] = s
        mask[i, :len(s)] = True
    return W, mask, sets


def reference_quality(points, normals, model):
    """Exact signed Q of linearized contact grasps from the C++ reference (PQHGWS).

    Args:
      points, normals: (n, m, 3) contacts of n grasps.
      model: a linearized :class:`gqjax.GraspModel`.  For "l1" the hull is of
        the primitive wrenches; for "linf"/"linf0" of their explicit Minkowski
        sum, "linf0" adding each contact's zero wrench.
    Returns:
      ``(values (n,), statuses (n,))``.
    """
    values, statuses = [], []
    for a, b in zip(points, normals):
        w = np.asarray(gqjax.contact_wrench_sets(a, b, model), np.float64)
        if model.norm == "l1":
            pts = w.reshape(-1, 6)
        else:
            if model.norm == "linf0":
                w = np.concatenate([w, np.zeros((len(w), 1, 6))], axis=1)
            pts = reference.minkowski_points(w)
        r = reference.pqh_gws(pts)
        values.append(r.value)
        statuses.append(int(r.status))
    return np.asarray(values), np.asarray(statuses)



def object_meshes() -> dict:
    """Five small household-like meshes (metres), built here so that the mesh
    tests run in a clean clone: like ../shared/meshes, two are open (bottle,
    can: no centre of mass, the loader falls back with a warning), one holds
    zero-area faces (cereal), and the rest are watertight.

    Returns:
      name -> trimesh.Trimesh.
    """
    import trimesh

    # Bottle: a revolved profile with an open mouth (not watertight).
    profile = np.array([[0.0, 0.0], [0.027, 0.0], [0.028, 0.10], [0.012, 0.135],
                        [0.011, 0.160]])
    bottle = trimesh.creation.revolve(profile, sections=24)
    # Can: a cylinder without its lids.
    can = trimesh.creation.cylinder(radius=0.025, height=0.08, sections=32)
    side = np.abs(can.face_normals[:, 2]) < 0.5
    can = trimesh.Trimesh(can.vertices, can.faces[side], process=False)
    # Cereal box with two zero-area faces (a repeated and a collinear corner).
    box = trimesh.creation.box((0.1, 0.03, 0.15))
    v = np.vstack([box.vertices, 0.5 * (box.vertices[0] + box.vertices[1])])
    f = np.vstack([box.faces, [[0, 0, 1], [0, len(v) - 1, 1]]])
    cereal = trimesh.Trimesh(v, f, process=False)
    lemon = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    lemon.apply_scale((0.0225, 0.020, 0.020))
    milk = trimesh.creation.box((0.044, 0.044, 0.16))
    return {"bottle": bottle, "can": can, "cereal": cereal, "lemon": lemon, "milk": milk}


def near_boundary_rims(seed, delta=5e-8, on_face=3, above=2, k=8):
    """A float32-rounded set of rims at about 1e-8 S from the origin.

    A linearized friction cone's wrenches are k points on a circle in a
    2-flat.  Here ``on_face`` such circles lie in the hyperplane y_0 = delta
    around its foot delta e_0 (which is inside their hull), ``above`` more lie
    beyond it; a random rotation and float32 rounding then scatter the
    coplanar points ~1e-8 S off their common hyperplane, as rounding does to
    the rims of contacts on a flat face: the nearest face is one of many
    nearly coplanar candidates.  (Before the exact phases both Wolfe solvers
    stopped on wrong faces here, off by up to 3e-9 S.)
    """
    rng = np.random.default_rng(seed)
    a = 2 * np.pi * np.arange(k) / k
    circle = np.stack([np.cos(a), np.sin(a)], 1)
    centres = rng.normal(size=(on_face, 5))
    centres -= centres.mean(0)
    rims = []
    for c in range(on_face):
        plane = 0.4 * np.linalg.qr(rng.normal(size=(5, 2)))[0].T
        rims.append(np.concatenate([np.full((k, 1), delta), centres[c] + circle @ plane], 1))
    for _ in range(above):
        plane = 0.4 * np.linalg.qr(rng.normal(size=(6, 2)))[0].T
        f = rng.normal(size=6)
        f[0] = abs(f[0]) + 1.0
        rims.append(f + circle @ plane)
    rot = np.linalg.qr(rng.normal(size=(6, 6)))[0]
    return (np.concatenate(rims) @ rot.T).astype(np.float32).astype(np.float64)


def exact_sq_distance(P, corral):
    """``dist(0, conv P)^2`` exactly, from a corral claimed optimal.

    Solves the corral's KKT system ``[G 1; 1^T 0] [mu; -t] = [0; 1]`` (G its
    Gram matrix, t = |x|^2) in Fractions (float64 inputs are exact
    rationals) and asserts the certificate: mu > 0 and ``p.x >= |x|^2`` for
    every point p, which makes x the minimum-norm point of conv P.

    Returns:
      ``|x|^2`` as a Fraction.
    """
    F = [[Fraction(v) for v in row] for row in np.asarray(P, np.float64).tolist()]
    s = [F[int(i)] for i in corral]
    k = len(s)

    def dot(a, b):
        return sum(u * v for u, v in zip(a, b))

    A = [[dot(s[i], s[j]) for j in range(k)] + [Fraction(1), Fraction(0)] for i in range(k)]
    A.append([Fraction(1)] * k + [Fraction(0), Fraction(1)])
    for c in range(k + 1):
        p = next(r for r in range(c, k + 1) if A[r][c] != 0)
        A[c], A[p] = A[p], A[c]
        for r in range(k + 1):
            if r != c and A[r][c] != 0:
                f = A[r][c] / A[c][c]
                A[r] = [u - f * v for u, v in zip(A[r], A[c])]
    mu = [A[i][k + 1] / A[i][i] for i in range(k)]
    x = [sum(m * p[c] for m, p in zip(mu, s)) for c in range(len(s[0]))]
    xx = dot(x, x)
    assert min(mu) > 0, "corral weights not positive"
    assert min(dot(x, p) for p in F) >= xx, "a point lies beyond the corral's face"
    return xx


def near_boundary_contacts(seed, m=4, cone=8):
    """A box grasp whose linearized wrench space just misses the origin.

    Contacts from :func:`box_grasps` (float32 values, so that float32 and
    float64 inputs are the same grasp) with the friction bisected over
    float32 values to the largest one at which the C++ reference still finds
    the grasp not force closure: Q is then -1e-11 to -1e-8 S, where the
    direction of the distance phase's nearest point is known only to
    ~eps S / |Q| unless it is settled.

    Returns:
      ``(points (m, 3), normals (m, 3), model, W)``, W the float64 wrench set
      (m * cone, 6) whose exact distance :func:`exact_sq_distance` certifies.
    """
    rng = np.random.default_rng(seed)

    def wrenches(p, n, mu):
        model = gqjax.GraspModel(friction=mu, cone=cone)
        return np.asarray(_jit_wrench_sets(p, n, model), np.float64).reshape(-1, 6), model

    def q(p, n, mu):
        return reference.pqh_gws(wrenches(p, n, mu)[0]).value

    for _ in range(100):
        p, n = box_grasps(rng, 1, m)
        p, n = (a[0].astype(np.float32).astype(np.float64) for a in (p, n))
        lo, hi = np.float32(0.05), np.float32(1.5)
        if not (q(p, n, float(lo)) < 0 < q(p, n, float(hi))):
            continue
        while np.nextafter(lo, hi) < hi:
            mid = np.float32(0.5 * (float(lo) + float(hi)))
            mid = mid if lo < mid < hi else np.nextafter(lo, hi)
            if q(p, n, float(mid)) < 0:
                lo = mid
            else:
                hi = mid
        W, model = wrenches(p, n, float(lo))
        return p, n, model, W
    raise AssertionError("no bracketing grasp")  # pragma: no cover - fixed seeds


def demo_hand_setup():
    """The demo's hand set-up (configs/demo.yaml): the built-in cylinder
    prepared, an L1 8-edge model (mu 0.5, radius torque scale, centre of
    mass), the three-finger hand and the cylinder's SDF grid."""
    from gqjax import hands
    from gqjax.geometry import surface

    mesh = surface.builtin_object("cylinder")
    pm = surface.prepare_surface(mesh)
    model = gqjax.GraspModel(friction=0.5, cone=8, norm="l1",
                             torque_scale="radius").resolve(mesh, center="com")
    return pm, model, hands.three_finger(), pm.sdf_grid()
