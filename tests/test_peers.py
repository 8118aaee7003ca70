"""Peer presets against our own implementations of the peers' published
algorithms (tests/peer_references.py).

Every engine solve runs in batches of 16 grasps with 4 contact slots
(3-contact grasps mask one), so the module compiles two point-set programs:
32 wrenches (hard fingers) and 40 (Dex-Net's soft fingers).
"""

from __future__ import annotations

import zlib

import numpy as np
import pytest
import trimesh

import gqjax
from gqjax import defaults
from gqjax.metrics import peers

from helpers import box_grasps, mesh_grasps, rel_err, sphere_grasps
from peer_references import (dexnet_grasp_matrix, dexnet_reference, graspit_reference,
                             graspit_wrenches)

BATCH = 16
RTOL = 1e-6          # the contract: 1e-6 relative ...
FLOOR = 1e-6         # ... against max(|ref|, 1e-6 S)
SPHERE_R = 0.05
BOX = (0.1, 0.06, 0.04)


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
    # Qhull's triangulation that holds the origin, which follows the last
    # bits of the grasp matrix: the preset builds it with Dex-Net's own
    # operations, so those rows must agree as tightly as the others.
    boundary = np.abs(got.value) <= defaults.PEER_BOUNDARY_RTOL * S
    boundary &= (ref > 0) & (name == "dexnet")
    nfc = -1.0 if name == "graspit" else defaults.DEXNET_NOT_FORCE_CLOSURE
    report[(name, kind)] = {
        "max_rel": float(err.max()), "rows": len(ref),
        "peer_not_fc": int(np.sum(ref == nfc)), "boundary": int(boundary.sum()),
        "boundary_max_abs": float(np.abs(got.peer_value - ref)[boundary].max(initial=0.0))}
    bad = np.flatnonzero(err > RTOL)
    assert not len(bad), (name, kind, [(int(i), got.peer_value[i], ref[i], got.value[i])
                                       for i in bad[:5]])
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


@pytest.mark.parametrize("kind", ["sphere", "box", "cylinder"])
def test_dexnet_grasp_matrix_is_dexnets_bit_for_bit(kind):
    # The preset's batched host construction against the per-contact loop
    # above: the same bits, so Qhull sees the same input as Dex-Net's.
    p, nrm, _ = _grasps(kind, seed=zlib.crc32(f"matrix/{kind}".encode()), n=8)
    model, _ = peers.preset("dexnet", MESHES[kind])
    c = np.asarray(model.center)
    for soft in (True, False):
        got = peers.dexnet_grasp_matrix(p, nrm, 0.5, edges=8, torque_scale=1000.0, center=c,
                                        finger_radius=0.005 if soft else None)
        assert got.shape == (len(p), 4 * 8 + (8 if soft else 0), 6)
        for b in range(len(p)):
            np.testing.assert_array_equal(
                got[b], dexnet_grasp_matrix(p[b], nrm[b], 0.5, 8, 1000.0, c, soft=soft))
    # Normals unit only to float32 rounding (as STL files store them) are
    # used as given, as Dex-Net uses its contacts' normals.
    n32 = nrm.astype(np.float32).astype(np.float64)
    got = peers.dexnet_grasp_matrix(p, n32, 0.5, edges=8, torque_scale=1000.0, center=c,
                                    finger_radius=0.005)
    for b in range(len(p)):
        np.testing.assert_array_equal(
            got[b], dexnet_grasp_matrix(p[b], n32[b], 0.5, 8, 1000.0, c, soft=True))
    # Normals that are not unit are normalised first.
    np.testing.assert_array_equal(
        peers.dexnet_grasp_matrix(p, 3.0 * nrm, 0.5, edges=8, torque_scale=1000.0, center=c),
        peers.dexnet_grasp_matrix(p, 3.0 * nrm / np.linalg.norm(3.0 * nrm, axis=-1,
                                                                 keepdims=True),
                                  0.5, edges=8, torque_scale=1000.0, center=c))


def test_score_command_in_float32_gives_dexnets_number(tmp_path):
    # The CLI runs JAX in float32 by default; the peer's number must not
    # depend on that (its grasp matrix and QPs are float64 host code).
    import subprocess
    import sys

    from gqjax.io.grasp_files import GraspSet, load_grasps, save_grasps

    mesh = MESHES["sphere"]
    mesh.export(tmp_path / "sphere.stl")
    mesh = trimesh.load(tmp_path / "sphere.stl")
    p, nrm = sphere_grasps(np.random.default_rng(7), BATCH, 4, radius=SPHERE_R)
    save_grasps(tmp_path / "g.npz", GraspSet(p, nrm, True, 0.5))
    env = {k: v for k, v in __import__("os").environ.items() if k != "JAX_ENABLE_X64"}
    subprocess.run([sys.executable, "-m", "gqjax.cli", "score", str(tmp_path / "sphere.stl"),
                    str(tmp_path / "g.npz"), "--config", "dexnet", "--out",
                    str(tmp_path / "out.json"), "--quiet", "--no-cache"], check=True, env=env)
    got = load_grasps(tmp_path / "out.json").results["value"]
    ref, S = _reference("dexnet", p, nrm, np.ones(p.shape[:2], bool), mesh)
    assert np.all(rel_err(got, ref, S, floor=FLOOR) <= RTOL)
