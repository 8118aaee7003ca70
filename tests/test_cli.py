"""The gqjax command line end to end on CPU: score, render, demo, errors."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from gqjax import cli
from gqjax.grasp_io import GraspSet, load_grasps, save_grasps


def _box_grasps(path):
    """16 antipodal-ish 4-contact grasps on the built-in 60 x 40 x 80 mm box, one NaN row (3)."""
    hx, hy = 0.03, 0.02
    pts = np.array([
        [[hx, 0.01, 0.01], [hx, -0.01, -0.01], [-hx, 0.01, -0.01], [-hx, -0.01, 0.01]],
        [[0.0, hy, 0.0], [0.0, -hy, 0.0], [0.01, hy, 0.02], [0.01, -hy, -0.02]],
        [[hx, 0.0, 0.0], [hx, 0.01, 0.0], [hx, 0.0, 0.01], [hx, -0.01, -0.01]],
        [[hx, 0.0, 0.0], [-hx, 0.0, 0.0], [np.nan, 0.0, 0.0], [0.0, hy, 0.0]],
    ])
    nrm = np.zeros_like(pts)
    ax = np.array([[0, 0, 0, 0], [1, 1, 1, 1], [0, 0, 0, 0], [0, 0, 0, 1]])
    for g in range(4):
        for c in range(4):
            nrm[g, c, ax[g, c]] = -np.sign(pts[g, c, ax[g, c]]) if np.isfinite(pts[g, c, 0]) else 1
    # Three more copies of the three valid grasps make 16 rows: a batch of 16
    # m=4 grasps runs in the suite's shared 16-grasp program (k=8, L1).
    pts = np.concatenate([pts] + [pts[:3]] * 4)
    nrm = np.concatenate([nrm] + [nrm[:3]] * 4)
    save_grasps(path, GraspSet(pts, nrm, True, 0.5, meta={"mesh": "box"}))
    return path


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("gqjax ")


def test_score_and_render(tmp_path, capsys):
    grasps = _box_grasps(tmp_path / "g.csv")
    out = tmp_path / "scored.json"
    rc = cli.main(["score", "box", str(grasps), "--cone", "8", "--out", str(out),
                   "--histogram", str(tmp_path / "h.png"), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "scored 16 grasps" in text and "INVALID_INPUT 1" in text
    g = load_grasps(out)
    st = g.results["status"]
    assert st[3] & 32 and np.isneginf(g.results["value"][3])   # NaN row flagged, not NaN
    assert g.results["value"][0] > 0 and g.results["force_closure"][0]
    assert g.results["value"][2] <= 0        # one face only: not force closure
    assert g.meta["model"]["cone"] == 8 and g.meta["model"]["norm"] == "l1"
    png = tmp_path / "grasp.png"
    assert cli.main(["render", "box", str(out), "--out", str(png)]) == 0
    from PIL import Image

    with Image.open(png) as im:          # really a picture, not an empty file
        assert im.size[0] > 200 and len(np.unique(np.asarray(im.convert("L")))) > 10
    with Image.open(tmp_path / "h.png") as im:
        assert im.size[0] > 200


def test_score_config_preset_and_override(tmp_path, capsys):
    grasps = _box_grasps(tmp_path / "g.npz")
    out = tmp_path / "s.npz"
    assert cli.main(["score", "box", str(grasps), "--config", "graspit", "--friction", "0.9",
                     "--out", str(out), "--quiet"]) == 0
    meta = load_grasps(out).meta["model"]
    assert meta["cone"] == 8 and meta["friction"] == pytest.approx(0.9)
    # GraspIt!'s radius preset: 1 / max vertex distance of the box from its centre.
    assert meta["torque_scale"] == pytest.approx(1 / np.linalg.norm([0.03, 0.02, 0.04]))


@pytest.mark.parametrize("argv, code, needle", [
    (["score", "box", "missing.npz"], 3, "no such grasp file"),
    (["score", "nofile.stl", "g.npz"], 3, "no such mesh file"),
    (["score", "box", "g.npz", "--cone", "two"], 2, "--cone must be"),
    (["score", "box", "g.npz", "--friction", "-1"], 2, "friction"),
    (["score", "box", "g.npz", "--norm", "l2"], 2, "invalid choice"),
    (["score", "box", "g.npz", "--config", "nope"], 3, "neither a file nor a preset"),
    (["frobnicate"], 2, "invalid choice"),
])
def test_bad_input_gives_one_line_error(tmp_path, capsys, monkeypatch, argv, code, needle):
    monkeypatch.chdir(tmp_path)
    _box_grasps(tmp_path / "g.npz")
    try:
        rc = cli.main(argv)
    except SystemExit as exc:   # argparse errors
        rc = exc.code
    err = capsys.readouterr().err.strip()
    assert rc == code, err
    assert needle in err and len(err.splitlines()) == 1 and "Traceback" not in err


def test_bad_mesh_file_one_line(tmp_path):
    bad = tmp_path / "bad.stl"
    bad.write_bytes(b"\x00garbage")
    _box_grasps(tmp_path / "g.npz")
    r = subprocess.run([sys.executable, "-m", "gqjax.cli", "score", str(bad),
                        str(tmp_path / "g.npz")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 3, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_help_has_examples(capsys):
    for cmd in ("demo", "score", "plan", "ows", "validate", "common-grasp", "bench", "render"):
        with pytest.raises(SystemExit) as exc:
            cli.main([cmd, "--help"])
        assert exc.value.code == 0
        assert "examples:" in capsys.readouterr().out


def test_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "report"
    assert cli.main(["demo", "--out", str(out), "--seeds", "8", "--steps", "5", "--top", "2"]) == 0
    text = capsys.readouterr().out
    assert "best grasps on" in text and "Q (certified)" in text
    import json

    summary = json.loads((out / "summary.json").read_text())
    assert summary["seeds"] == 8 and summary["planner"]["steps"] == 5
    for name in ("quality_histogram.png", "convergence.png", "grasp_0.png", "grasp_1.png"):
        assert (out / name).stat().st_size > 5000, name
    g = load_grasps(out / "grasps.npz")
    assert g.points.shape == (8, 3, 3) and "value" in g.results


@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "glb", "off"])
def test_mesh_formats_load(tmp_path, ext):
    from gqjax.surface import builtin_object

    box = builtin_object("box")
    path = tmp_path / f"box.{ext}"
    box.export(path)
    mesh, name = cli.read_mesh(str(path))
    assert name == str(path)
    np.testing.assert_allclose(mesh.bounds, box.bounds, atol=1e-6)
    assert mesh.is_watertight


def test_textured_obj_and_open_mesh_warning(tmp_path, capsys):
    import trimesh
    from PIL import Image

    from gqjax.surface import builtin_object

    box = builtin_object("box")
    uv = np.random.default_rng(0).random((len(box.vertices), 2))
    img = Image.fromarray((np.random.default_rng(1).random((8, 8, 3)) * 255).astype(np.uint8))
    box.visual = trimesh.visual.TextureVisuals(uv=uv, image=img)
    path = tmp_path / "textured.obj"
    box.export(path)
    assert any(p.suffix == ".mtl" for p in tmp_path.iterdir())   # material names a texture
    mesh, _ = cli.read_mesh(str(path))
    np.testing.assert_allclose(mesh.bounds, box.bounds, atol=1e-6)
    open_mesh, _ = cli.read_mesh("open_cylinder")
    assert not open_mesh.is_watertight
    assert "not watertight" in capsys.readouterr().err
