"""Peer presets against our own implementations of the peers' published algorithms.

``dexnet_reference`` and ``graspit_reference`` below are written from the
peers' published descriptions (issue 21): numpy for the frames and wrenches,
scipy's Qhull for the hulls, scipy's NNLS for Dex-Net's QPs.  They share no
code with :mod:`gqjax.metrics.peers` (which uses gqjax's engine for the hull and its
own Wolfe solver for the QPs).

Every engine solve runs in batches of 16 grasps with 4 contact slots
(3-contact grasps mask one), so the module compiles two point-set programs:
32 wrenches (hard fingers) and 40 (Dex-Net's soft fingers).
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import scipy.optimize
import scipy.spatial
import trimesh

import gqjax
from gqjax import defaults
from gqjax.metrics import peers

from helpers import box_grasps, mesh_grasps, rel_err, sphere_grasps

BATCH = 16
RTOL = 1e-6          # the contract: 1e-6 relative ...
FLOOR = 1e-6         # ... against max(|ref|, 1e-6 S)
SPHERE_R = 0.05
BOX = (0.1, 0.06, 0.04)


# --- our implementation of Dex-Net's ferrari_canny_L1 ---------------------------------

def dexnet_tangents(n):
    """Dex-Net's contact frame for a unit inward normal: SVD basis, then the
    tangent among 1000 sampled angles with the largest x component."""
    u = np.linalg.svd(n.reshape(3, 1))[0]
    x, y = u[:, 1], u[:, 2]
    if np.dot(np.cross(x, y), n) < 0:
        y = -y
    best, best_theta, theta = 0.0, 0.0, 0.0
    step = 2 * np.pi / 1000
    for _ in range(1000):
        v = np.cos(theta) * x + np.sin(theta) * y
        if v[0] > best:
            best, best_theta = v[0], theta
        theta += step
    t1 = np.cos(best_theta) * x + np.sin(best_theta) * y
    return t1, np.cross(n, t1)


def dexnet_grasp_matrix(points, normals, mu, k, scaling, center, soft, finger_radius=0.005):
    cols, torsion = [], []
    for p, nrm in zip(points, normals):
        n = nrm / np.linalg.norm(nrm)
        t1, t2 = dexnet_tangents(n)
        for j in range(k):
            a = 2 * np.pi * j / k
            f = n + mu * (np.cos(a) * t1 + np.sin(a) * t2)
            cols.append(np.r_[f, scaling * np.cross(p - center, f)])
        torsion.append(np.pi * finger_radius ** 2 * mu * scaling * n)
    G = np.array(cols)
    if soft:
        T = np.array(torsion)
        G = np.concatenate([G, np.c_[np.zeros_like(T), T], np.c_[np.zeros_like(T), -T]])
    return G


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
    hull = scipy.spatial.ConvexHull(W, qhull_options="QJ Pp")
    offsets = hull.equations[:, -1]          # n.x + offset <= 0 inside
    if np.any(offsets > 0):
        return -1.0
    return float(np.min(-offsets))


# --- grasps and scoring -----------------------------------------------------------------

def _meshes():
    return {"sphere": trimesh.creation.icosphere(subdivisions=3, radius=SPHERE_R),
            "box": trimesh.creation.box(extents=BOX),
            "cylinder": trimesh.creation.cylinder(radius=0.03, height=0.08, sections=12)}


MESHES = _meshes()


def _grasps(kind, seed, n=2 * BATCH):
    """n grasps, 4 contact slots; the first half uses 3 contacts (mask)."""
    rng = np.random.default_rng(seed)
    if kind == "sphere":
        p, nrm = sphere_grasps(rng, n, 4, radius=SPHERE_R)
    elif kind == "box":
        p, nrm = box_grasps(rng, n, 4, extents=BOX)
    else:
        p, nrm = mesh_grasps(rng, MESHES[kind], n, 4)
    mask = np.ones((n, 4), bool)
    mask[: n // 2, 3] = False
    return p, nrm, mask


def _score(name, p, nrm, mask, mesh):
    """peers.score in batches of exactly BATCH rows (one program per set size)."""
    outs = []
    for s in range(0, len(p), BATCH):
        sl = slice(s, s + BATCH)
        outs.append(peers.score(p[sl], nrm[sl], name, mesh, mask=mask[sl]))
    return peers.PeerQuality(*[np.concatenate([getattr(o, f) for o in outs])
                               for f in peers.PeerQuality._fields[:-1]], peer=outs[0].peer)


def _reference(name, p, nrm, mask, mesh):
    model, _ = peers.preset(name, mesh)
    c = np.asarray(model.center)
    refs, scales = [], []
    for b in range(len(p)):
        pp, nn = p[b][mask[b]], nrm[b][mask[b]]
        if name == "graspit":
            com = np.asarray(mesh.center_mass)
            radius = np.max(np.linalg.norm(mesh.vertices - com, axis=1))
            W = graspit_wrenches(pp, nn, 0.5, 8, com, radius)
            refs.append(graspit_reference(W))
        else:
            W = dexnet_grasp_matrix(pp, nn, 0.5, 8, 1000.0, c, soft=name == "dexnet")
            refs.append(dexnet_reference(W))
        scales.append(np.max(np.linalg.norm(W, axis=1)))
    return np.array(refs), np.array(scales)


def _check(name, kind, seed, report):
    mesh = MESHES[kind]
    p, nrm, mask = _grasps(kind, seed)
    got = _score(name, p, nrm, mask, mesh)
    ref, S = _reference(name, p, nrm, mask, mesh)
    err = rel_err(got.peer_value, ref, S, floor=FLOOR)
    # Dex-Net's soft-finger columns +-c n put the origin on the hull's
    # boundary whenever the hard-finger part is not in force closure.  There
    # its number is the regulariser's sqrt(1e-10 |v|^2) over the simplex of
    # Qhull's triangulation that holds the origin, and which simplex that is
    # flips with the last bits of the input (the torsion pairs are exactly
    # symmetric): two implementations of the same algorithm agree only to
    # that artefact, sqrt(1e-10) = 1e-5 absolute.
    boundary = np.abs(got.value) <= defaults.PEER_BOUNDARY_RTOL * S
    boundary &= (ref > 0) & (name == "dexnet")
    strict = ~boundary
    nfc = -1.0 if name == "graspit" else defaults.DEXNET_NOT_FORCE_CLOSURE
    report[(name, kind)] = {
        "max_rel": float(err[strict].max()), "rows": len(ref),
        "peer_not_fc": int(np.sum(ref == nfc)), "boundary": int(boundary.sum()),
        "boundary_max_abs": float(np.abs(got.peer_value - ref)[boundary].max(initial=0.0))}
    bad = np.flatnonzero(strict & (err > RTOL))
    assert not len(bad), (name, kind, [(int(i), got.peer_value[i], ref[i], got.value[i])
                                       for i in bad[:5]])
    assert np.all(np.abs(got.peer_value - ref)[boundary] <= np.sqrt(defaults.DEXNET_REGULARIZER))
    assert np.all(got.peer_value[boundary] > 0)
    return got, ref, S


REPORT = {}


@pytest.mark.parametrize("kind", ["sphere", "box", "cylinder"])
@pytest.mark.parametrize("name", ["dexnet", "dexnet-hard", "graspit"])
def test_preset_matches_the_peer(name, kind):
    got, ref, S = _check(name, kind, seed=zlib.crc32(f"{name}/{kind}".encode()), report=REPORT)
    # gqjax's certified fields stay as always: value == lower, signed, and
    # the bounds ordered (to the engine's last-ulp rounding of the value).
    np.testing.assert_array_equal(got.value, got.lower)
    assert np.all(got.upper >= got.lower - 1e-12 * S)
    np.testing.assert_array_equal(got.force_closure, got.value > 0)
    print(name, kind, REPORT[(name, kind)])


@pytest.mark.parametrize("name", sorted(peers.PRESETS))
def test_config_files_mirror_the_presets(name):
    import pathlib

    import yaml

    doc = yaml.safe_load((pathlib.Path(__file__).parents[1] / "configs"
                          / f"{name}.yaml").read_text())
    assert doc == peers.PRESETS[name]


def test_bad_input_is_refused_clearly():
    p = np.zeros((2, 3, 3))
    n = np.tile([0, 0, 1.0], (2, 3, 1))
    with pytest.raises(ValueError, match="unknown peer"):
        peers.quality(p, n, gqjax.GraspModel(cone=8), "graspit2")
    with pytest.raises(ValueError, match="norm='l1' and cone=k"):
        peers.quality(p, n, gqjax.GraspModel(cone="exact"), "dexnet")
    with pytest.raises(ValueError, match="unknown peer preset"):
        peers.preset("dex-net")
    with pytest.raises(ValueError, match="maxRadius"):
        peers.preset("graspit")
    with pytest.raises(ValueError, match="shape"):
        peers.quality(p[..., :2], n, gqjax.GraspModel(cone=8), "dexnet")


def test_score_command_writes_the_peers_number(tmp_path):
    from gqjax.cli import app as cli
    from gqjax.io.grasp_files import GraspSet, load_grasps, save_grasps
    from gqjax.geometry.surface import builtin_object

    rng = np.random.default_rng(3)
    p, nrm = box_grasps(rng, BATCH, 4, extents=(0.06, 0.04, 0.08))   # the built-in box
    save_grasps(tmp_path / "g.npz", GraspSet(p, nrm, True, 0.5))
    for name in sorted(peers.PRESETS):
        out = tmp_path / f"{name}.json"
        assert cli.main(["score", "box", str(tmp_path / "g.npz"), "--config", name,
                         "--out", str(out), "--quiet"]) == 0
        g = load_grasps(out)
        want = peers.score(p, nrm, name, builtin_object("box"))
        np.testing.assert_array_equal(g.results["value"], want.peer_value)
        np.testing.assert_array_equal(g.results["gqjax_value"], want.value)
        np.testing.assert_array_equal(g.results["lower"], want.value)
        assert g.meta["peer"] == want.peer
        assert g.meta["model"]["tangent_frame"] == peers.PRESETS[name]["model"]["tangent_frame"]
