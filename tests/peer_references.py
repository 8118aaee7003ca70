"""Our own implementations of the peers' published algorithms (issue 21).

Written from the peers' published descriptions, step by step in their
order: numpy for the frames and wrenches, scipy's Qhull for the hulls,
scipy's NNLS for Dex-Net's QPs.  They share no code with
:mod:`gqjax.metrics.peers` (which builds the same wrenches batched, and
solves Dex-Net's QPs with its own Wolfe solver and gqjax's engine).  Used by
tests/test_peers.py and benchmarks/bench_peers.py.
"""

from __future__ import annotations

import numpy as np
import scipy.optimize
import scipy.spatial


# --- our implementation of Dex-Net's ferrari_canny_L1 ---------------------------------

def dexnet_tangents(direction, samples=1000):
    """Dex-Net's contact frame (Contact3D.tangents) for a unit inward normal,
    step by step as Dex-Net takes them: SVD basis, right-handed, then the
    first of the accumulated sample angles with the largest x component."""
    U, _, _ = np.linalg.svd(direction.reshape((3, 1)))
    x, y = U[:, 1], U[:, 2]
    if np.cross(x, y).dot(direction) < 0:
        y = -y
    target = np.array([1.0, 0.0, 0.0])
    max_ip, max_theta, theta = 0, 0, 0
    d_theta = 2 * np.pi / float(samples)
    for _ in range(samples):
        v = np.cos(theta) * x + np.sin(theta) * y
        if v.dot(target) > max_ip:
            max_ip, max_theta = v.dot(target), theta
        theta = theta + d_theta
    v = np.cos(max_theta) * x + np.sin(max_theta) * y
    return v, np.cross(direction, v)


def dexnet_grasp_matrix(points, normals, mu, k, scaling, center, soft, finger_radius=0.005):
    """Dex-Net's grasp matrix (friction_cone, torques, grasp_matrix), as rows.

    Dex-Net's contacts carry unit normals and use them as given; the test
    grasps' normals are unit to rounding.
    """
    forces, torques = [], []
    for p, n in zip(points, normals):
        t1, t2 = dexnet_tangents(n)
        for j in range(k):
            tan_vec = (t1 * np.cos(2 * np.pi * (float(j) / k))
                       + t2 * np.sin(2 * np.pi * (float(j) / k)))
            f = n + mu * tan_vec
            forces.append(f)
            torques.append(np.cross(p - center, f))
    G = np.zeros((6, len(forces) + (2 * len(normals) if soft else 0)))
    for i, (f, tq) in enumerate(zip(forces, torques)):
        G[:3, i] = f
        G[3:, i] = scaling * tq
    if soft:
        torsion = np.pi * finger_radius ** 2 * mu * np.asarray(normals).T * scaling
        m = len(normals)
        G[3:, -2 * m:-m] = torsion
        G[3:, -m:] = -torsion
    return G.T


def qp_min_norm(P, reg=1e-10):
    """min over convex v of sqrt(|P^T v|^2 + reg |v|^2), by NNLS.

    With y >= 0 minimising |A^T y|^2 + (1.y - 1)^2 for A = [P, sqrt(reg) I],
    v = y / sum(y) is the QP's solution (Lawson-Hanson's active set, exact).
    """
    n = len(P)
    A = np.concatenate([P, np.sqrt(reg) * np.eye(n)], axis=1)
    M = np.concatenate([A.T, np.ones((1, n))])
    b = np.zeros(M.shape[0])
    b[-1] = 1.0
    y, _ = scipy.optimize.nnls(M, b, maxiter=50 * n)
    v = y / y.sum()
    return float(np.sqrt(np.sum((A.T @ v) ** 2))), v


def dexnet_reference(G):
    """Dex-Net's ferrari_canny_L1 of a grasp matrix's columns G (n, 6)."""
    try:
        hull = scipy.spatial.ConvexHull(G)
    except scipy.spatial.QhullError:
        return 0.0
    norm, v = qp_min_norm(G)
    if norm > 1e-3 or np.sum(v > 1e-4) <= 6 - 1:
        return 0.0
    # min over facets of the facet QP; a facet's QP is at least its
    # hyperplane's distance, so facets are visited nearest plane first.
    plane = np.abs(hull.equations[:, -1])
    best = np.inf
    for f in np.argsort(plane):
        if plane[f] >= best:
            break
        best = min(best, qp_min_norm(G[hull.simplices[f]])[0])
    return best


# --- our implementation of GraspIt!'s epsilon -------------------------------------------

def graspit_wrenches(points, normals, mu, k, center, max_radius):
    out = []
    for p, nrm in zip(points, normals):
        n = nrm / np.linalg.norm(nrm)
        tx = np.cross(n, [1.0, 0, 0])
        if np.linalg.norm(tx) < 1e-12:
            tx = np.cross(n, [0, 0, 1.0])
        tx /= np.linalg.norm(tx)
        ty = np.cross(n, tx)
        for i in range(k):
            a = 2 * np.pi * i / k
            f = n + mu * (np.cos(a) * tx + np.sin(a) * ty)
            out.append(np.r_[f, np.cross(p - center, f) / max_radius])
    return np.array(out)


def graspit_reference(W):
    """GraspIt!'s epsilon: Qhull with joggle; min facet distance, or -1.0 outside."""
    try:
        hull = scipy.spatial.ConvexHull(W, qhull_options="QJ Pp")
    except scipy.spatial.QhullError:
        return -1.0
    offsets = hull.equations[:, -1]          # n.x + offset <= 0 inside
    if np.any(offsets > 0):
        return -1.0
    return float(np.min(-offsets))
