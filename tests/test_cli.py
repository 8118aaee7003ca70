"""The gqjax command line end to end on CPU: score, render, demo, errors."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gqjax.cli import app as cli
from gqjax.io.grasp_files import GraspSet, load_grasps, save_grasps


def _box_grasps(path, friction=True):
    """16 antipodal-ish 4-contact grasps on the built-in 60 x 40 x 80 mm box, one NaN row (3).

    ``friction=False`` writes no friction at all (the CLI's --friction fills it).
    """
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
    gs = GraspSet(pts, nrm, True, 0.5, meta={"mesh": "box"})
    if not friction:
        np.savez(path, points=gs.points, normals=gs.normals)
        return path
    save_grasps(path, gs)
    return path


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.startswith("gqjax ")


def test_score_and_render(tmp_path, capsys):
    grasps = _box_grasps(tmp_path / "g.npz", friction=False)   # --friction fills it
    out = tmp_path / "scored.json"
    rc = cli.main(["score", "box", str(grasps), "--cone", "8", "--friction", "0.5",
                   "--out", str(out), "--histogram", str(tmp_path / "h.png"), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "scored 16 grasps" in text and "INVALID_INPUT 1" in text
    # Exclusive outcomes: each grasp counted once, and they add up.
    counts = {name: int(line.split()[len(name.split())])
              for line in text.splitlines() for name, _ in cli.OUTCOMES
              if line.startswith(name + " ")}
    assert sum(counts.values()) == 16 and counts["invalid input"] == 1, text
    assert len(counts) == len(cli.OUTCOMES)
    assert "off the surface" in text
    import json

    def refuse(c):
        raise ValueError(f"non-strict JSON constant {c}")
    doc = json.loads(out.read_text(), parse_constant=refuse)
    assert doc["grasps"][3]["result"]["value"] is None        # null, and the status says why
    assert doc["grasps"][3]["result"]["status"] & 32
    assert doc["meta"]["units"] == "m"
    g = load_grasps(out)
    assert not g.results["off_surface"].any()                  # contacts lie on the box
    assert np.nanmax(g.results["surface_distance"]) < 1e-9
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

    def refuse(c):
        raise ValueError(f"non-strict JSON constant {c}")
    summary = json.loads((out / "summary.json").read_text(), parse_constant=refuse)
    assert summary["seeds"] == 8 and summary["planner"]["steps"] == 5
    assert summary["mesh"] == "builtin:cylinder" and "object" not in summary["planner"]
    assert sum(summary["outcomes"].values()) == 8            # exclusive, unlike the flags
    assert "all 8 seeds:" in text and "converged, force closure" in text
    # Hand plans say which configurations are valid and how deep they sink.
    assert "penetration mm" in text and "no collision sphere deeper than 0.80 mm" in text
    hs = summary["hand"]
    assert hs["penetration_tol_mm"] == pytest.approx(0.8)
    assert len(hs["penetration_mm"]) == 8 and 0 <= hs["valid_force_closure"] <= hs["valid"] <= 8
    if hs["valid"]:
        assert hs["max_penetration_mm_valid"] <= 0.8 * (1 + 1e-5)
    assert not [p for p in out.parent.iterdir() if "partial" in p.name]
    for name in ("quality_histogram.png", "convergence.png", "grasp_0.png", "grasp_1.png"):
        assert (out / name).stat().st_size > 5000, name
    g = load_grasps(out / "grasps.npz")
    assert g.points.shape == (8, 3, 3) and "value" in g.results


@pytest.mark.parametrize("ext", ["obj", "stl", "ply", "glb", "off"])
def test_mesh_formats_load(tmp_path, ext):
    from gqjax.geometry.surface import builtin_object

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

    from gqjax.geometry.surface import builtin_object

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


# --- issue 22: what a robotics user meets -------------------------------------------

def _run(argv, capsys):
    """cli.main's exit code and stderr (argparse errors included)."""
    try:
        rc = cli.main(argv)
    except SystemExit as exc:
        rc = exc.code
    return rc, capsys.readouterr().err.strip()


def _one_line(err):
    lines = [ln for ln in err.splitlines() if not ln.startswith("warning:")]
    return len(lines) == 1 and "Traceback" not in err


def test_units_warning_names_the_likely_unit(tmp_path, capsys):
    from gqjax.geometry.surface import builtin_object

    big = builtin_object("box")
    big.apply_scale(25.0)                      # 2 m: a box in cm, read as metres
    path = tmp_path / "big.stl"
    big.export(path)
    mesh, _ = cli.read_mesh(str(path))
    err = capsys.readouterr().err
    assert "2 m across" in err and "--units cm" in err and len(err.splitlines()) == 1
    mesh, _ = cli.read_mesh(str(path), factor=0.01)
    assert capsys.readouterr().err == ""        # 2 cm: plausible, no warning
    assert np.max(mesh.extents) == pytest.approx(0.02)
    tiny = builtin_object("box")
    tiny.apply_scale(1e-3)
    from gqjax.geometry import mesh as contacts
    with pytest.warns(contacts.MeshScaleWarning, match="small"):   # the API warns too
        contacts.load_mesh(tiny)


def test_contacts_off_the_surface_are_flagged(capsys):
    from gqjax.io.grasp_files import GraspSet
    from gqjax.geometry.surface import builtin_object

    box = builtin_object("box")
    pts = np.array([[[0.03, 0, 0], [-0.03, 0, 0]],          # on the faces
                    [[0.03, 0, 0], [0.0, 0.0, 0.001]],      # one contact at the centre
                    [[np.nan, 0, 0], [-0.03, 0, 0]]])       # invalid: not counted here
    gs = GraspSet(pts, -pts, True, 0.5)
    d, off, tol = cli.check_contacts_on_surface(box, gs, quiet=True)
    assert off.tolist() == [False, True, False] and np.isnan(d[2])
    assert d[1] == pytest.approx(0.02, abs=1e-6)   # the y = +-20 mm faces and tol == pytest.approx(0.0016)
    err = capsys.readouterr().err
    assert "1 of 3 grasps have a contact farther than" in err and "--units" in err


def test_degenerate_and_corrupt_meshes_refused_the_same_everywhere(tmp_path, capsys):
    line = tmp_path / "line.obj"
    line.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    bad = tmp_path / "bad.obj"
    bad.write_bytes(b"v 1 2\nf x y\n\xff\xfe\x00")
    g = _box_grasps(tmp_path / "g.npz")
    for mesh, needle in ((line, "degenerate mesh"), (bad, "cannot parse")):
        for argv in (["score", str(mesh), str(g)], ["render", str(mesh), str(g)],
                     ["validate", str(mesh), str(g)], ["ows", str(mesh)],
                     ["plan", str(mesh), "--out", str(tmp_path / "p")],
                     ["common-grasp", str(mesh), "box"]):
            rc, err = _run(argv + ["--quiet"], capsys)
            assert rc == 3 and needle in err and _one_line(err), (argv, err)
            assert "ModuleNotFoundError" not in err
    assert not (tmp_path / "p").exists()


@pytest.mark.parametrize("argv, needle", [
    (["score", "box", "G", "--out", "o.txt"], "unknown extension '.txt'"),
    (["score", "box", "G", "--out", "sub"], "is a folder"),
    (["score", "box", "G", "--histogram", "h.jpg"], "unknown extension"),
    (["plan", "box", "--out", "afile"], "exists and is not a folder"),
    (["demo", "--out", "afile/report"], "is a file, not a folder"),
    (["render", "box", "G", "--out", "g.pdf"], "unknown extension"),
    (["ows", "box", "--out", "o.npz"], "--out needs --grasps"),
    (["plan", "box", "--seeds", "1e8"], "needs about"),
    (["demo", "--seeds", "100000000"], "needs about"),
    (["bench", "--batch", "1e11"], "needs about"),
    (["ows", "box", "--cone-samples", "1e8"], "needs about"),
    (["common-grasp", "box", "sphere", "--vertices", "1e6"], "needs about"),
    (["bench", "--batch", "2.5"], "must be a positive integer"),
    (["bench", "--batch", "0"], "must be a positive integer"),
    (["bench", "--batch", "-5"], "must be a positive integer"),
    (["score", "box", "G", "--friction", "nan"], "must be a finite number"),
    (["render", "box", "G", "--config", "nosuch"], "neither a file nor a preset"),
    (["score", "box", "NOFRIC"], "no per-contact friction"),
    (["score", "box", "BADSHAPE", "--friction", "0.5"], "normals shape"),
    (["score", "box", "EMPTY"], "the archive is empty"),
    (["score", "box", "CORRUPT"], "not an .npz archive"),
    (["score", "box", "NEGFRIC"], "grasp 1 contact 2 has -0.2"),
])
def test_refused_before_any_work(tmp_path, capsys, monkeypatch, argv, needle):
    """Bad outputs, oversized requests and bad values: one line, exit 2 or 3, at once."""
    import time

    monkeypatch.chdir(tmp_path)
    _box_grasps(tmp_path / "G.npz")
    _box_grasps(tmp_path / "NOFRIC.npz", friction=False)
    np.savez(tmp_path / "BADSHAPE.npz", points=np.zeros((2, 3, 3)), normals=np.ones((2, 2, 3)))
    np.savez(tmp_path / "EMPTY.npz")
    (tmp_path / "CORRUPT.npz").write_bytes(b"\x80\x04garbage")
    fr = np.full((16, 4), 0.5)
    fr[1, 2] = -0.2
    np.savez(tmp_path / "NEGFRIC.npz", points=np.zeros((16, 4, 3)), normals=np.ones((16, 4, 3)),
             friction=fr)
    (tmp_path / "sub").mkdir()
    (tmp_path / "afile").write_text("x")
    argv = [f"{a}.npz" if a in ("G", "NOFRIC", "BADSHAPE", "EMPTY", "CORRUPT", "NEGFRIC")
            else a for a in argv]
    before = set(tmp_path.iterdir())
    t0 = time.perf_counter()
    rc, err = _run(argv + ["--quiet"], capsys)
    assert rc in (2, 3) and needle in err and _one_line(err), err
    assert time.perf_counter() - t0 < 20          # no compile, no solve
    assert set(tmp_path.iterdir()) == before      # no file written


def test_summary_without_valid_grasps_prints_no_nan():
    from gqjax import Quality

    n = 4
    q = Quality(value=np.full(n, -np.inf), lower=np.full(n, -np.inf), upper=np.full(n, np.inf),
                status=np.full(n, 32, np.int32), iterations=np.zeros(n, np.int32),
                direction=np.zeros((n, 6)), **{k: np.zeros(n) for k in Quality._fields
                                               if k not in ("value", "lower", "upper", "status",
                                                            "iterations", "direction")})
    rows = dict(cli.quality_summary(q, 1.0))
    assert rows["Q median"] == "n/a (no valid grasp)" and rows["Q max"] == "n/a (no valid grasp)"
    assert cli.outcome_counts(q.status)["invalid input"] == n


def test_status_outcomes_partition_and_names():
    from gqjax import Status

    st = np.array([1, 3, 4, 8 | 2, 32, 1 | 4, 16, 1 | 64, 32 | 1], np.int32)
    masks = cli.outcome_masks(st)
    assert np.all(np.sum(masks, axis=0) == 1)         # every grasp in exactly one outcome
    assert cli.outcome_counts(st) == {"converged, force closure": 2,
                                      "converged, not force closure": 1,
                                      "converged, on the boundary": 1,
                                      "bounded only": 3, "invalid input": 2}
    assert cli.status_names(int(Status.CONVERGED | Status.NOT_FORCE_CLOSURE)) == \
        "CONVERGED|NOT_FORCE_CLOSURE"


def test_help_shows_defaults_and_every_option_has_help(capsys):
    ap = cli.build_parser()
    sub = next(a for a in ap._actions if isinstance(a, __import__("argparse")._SubParsersAction))
    for name, p in sub.choices.items():
        for action in p._actions:
            assert action.help, (name, action.dest)
    with pytest.raises(SystemExit):
        cli.main(["bench", "--help"])
    out = capsys.readouterr().out
    assert "(default: quick)" in out and "--batch" in out
    with pytest.raises(SystemExit):
        cli.main(["ows", "--help"])
    assert "(default: 8)" in capsys.readouterr().out


def test_atomic_output_leaves_nothing_on_failure(tmp_path):
    from gqjax.runtime import atomic_output

    target = tmp_path / "out.npz"
    with pytest.raises(RuntimeError):
        with atomic_output(target) as tmp:
            tmp.write_bytes(b"half")
            raise RuntimeError("interrupted midway")
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_exits_130_at_once_without_partial_output(tmp_path):
    """SIGINT while JAX compiles: exit 130 within about a second, nothing written."""
    import os
    import signal
    import time

    env = dict(os.environ, XDG_CACHE_HOME=str(tmp_path / "cache"))
    env.pop("JAX_COMPILATION_CACHE_DIR", None)       # a cold cache: it must compile
    proc = subprocess.Popen([sys.executable, "-m", "gqjax.cli", "demo", "--out",
                             str(tmp_path / "report"), "--seeds", "8", "--steps", "3"],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 120
    while "planning grasps" not in (proc.stdout.readline() or "") and time.time() < deadline:
        pass
    time.sleep(3.0)                                   # inside the planner's first compile
    assert proc.poll() is None
    t0 = time.perf_counter()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    waited = time.perf_counter() - t0
    assert proc.returncode == 130, err
    assert waited < 3.0, waited                       # ~0.1 s on the dev box; slack for load
    assert "interrupted" in err and "Traceback" not in err
    assert not (tmp_path / "report").exists()
    assert not [p for p in tmp_path.iterdir() if "partial" in p.name]


def test_closed_pipe_ends_quietly(tmp_path):
    """`gqjax score ... | head -0`: exit 141 (SIGPIPE) with nothing on stderr."""
    import os

    g = _box_grasps(tmp_path / "g.npz")
    proc = subprocess.Popen([sys.executable, "-m", "gqjax.cli", "score", "box", str(g)],
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    proc.stdout.close()              # gone before the first line: every write fails
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == cli.EXIT_BROKEN_PIPE, err
    assert "Broken pipe" not in err and "Traceback" not in err, err


def test_compilation_cache_dir_is_xdg(monkeypatch, tmp_path):
    from gqjax import runtime

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert runtime.default_cache_dir() == tmp_path / "gqjax" / "jax"
    monkeypatch.setenv("GQJAX_CACHE_DIR", "0")
    assert runtime.cache_disabled_by_env()


def test_suite_caches_stay_in_the_checkout():
    """The suite's library caches (exported programs, OWS, SDF grids, CUDA
    handler) live under the checkout's .pytest_cache, never the user's home."""
    from gqjax import runtime
    from gqjax.engine import cuda_build
    from gqjax.metrics import object_wrench_space
    from gqjax.plan import export_cache

    checkout = Path(__file__).resolve().parents[1] / ".pytest_cache"
    for d in (runtime.default_cache_dir(), export_cache.default_dir(),
              cuda_build._cache_dir(), object_wrench_space.ows_cache_dir()):
        assert Path(d).resolve().is_relative_to(checkout.resolve()), d


def test_degenerate_mesh_in_a_fresh_process_prints_one_line_only(tmp_path):
    """No MJX import chatter on stdout, no traceback: validate used to exit 1 here."""
    line = tmp_path / "line.obj"
    line.write_text("v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\n")
    g = _box_grasps(tmp_path / "g.npz")
    r = subprocess.run([sys.executable, "-m", "gqjax.cli", "validate", str(line), str(g)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 3 and r.stdout == "", (r.stdout, r.stderr)
    assert "degenerate mesh" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_sdf_grid_cache_round_trip(tmp_path, monkeypatch):
    from gqjax.geometry.surface import builtin_object

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    mesh = builtin_object("box")
    first = cli.cached_sdf_grid(mesh)
    files = list((tmp_path / "gqjax" / "sdf").glob("*.npz"))
    assert len(files) == 1
    again = cli.cached_sdf_grid(mesh)
    for a, b in zip(first, again):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    moved = mesh.copy()
    moved.apply_translation([0.01, 0, 0])              # another mesh, another entry
    cli.cached_sdf_grid(moved)
    assert len(list((tmp_path / "gqjax" / "sdf").glob("*.npz"))) == 2


def _captured_figure(monkeypatch):
    from gqjax.io import render

    got = {}

    def keep(fig, plt, path):
        got["fig"] = fig
        return path
    monkeypatch.setattr(render, "_save", keep)
    return got


def test_convergence_picture_best_never_below_median(monkeypatch):
    from gqjax.io.render import render_convergence

    got = _captured_figure(monkeypatch)
    rng = np.random.default_rng(0)
    q = rng.normal(size=(8, 5))
    valid = np.ones((8, 5), bool)
    valid[:3] = False                      # no feasible seed before step 3
    q[:3] += 5.0                           # infeasible seeds can score higher
    render_convergence({"quality": q, "valid": valid}, "unused.png")
    ax = got["fig"].axes[0]
    lines = {ln.get_label(): ln.get_ydata() for ln in ax.get_lines() if ln.get_label()[0] != "_"}
    best, med = lines["best so far (valid seeds)"], lines["median (valid seeds)"]
    both = np.isfinite(best) & np.isfinite(med)
    assert both.sum() == 5 and np.all(best[both] >= med[both])
    assert np.all(np.isnan(best[:3]))      # not drawn before the first valid seed
    render_convergence({"quality": q, "valid": np.zeros_like(valid)}, "unused.png")
    ax = got["fig"].axes[0]
    labels = [ln.get_label() for ln in ax.get_lines()]
    assert "best so far (valid seeds)" not in labels           # not in a legend, undrawn
    assert any("no valid seed" in t.get_text() for t in ax.texts)


def test_grasp_picture_legend_units_and_hand(monkeypatch):
    from gqjax.io.render import render_grasp
    from gqjax.geometry.surface import builtin_object

    got = _captured_figure(monkeypatch)
    pts = np.array([[0.03, 0, 0], [-0.03, 0, 0], [0, 0.02, 0]])
    render_grasp(builtin_object("box"), pts, -pts / np.linalg.norm(pts, axis=1)[:, None],
                 "unused.png", direction=np.ones(6), tips=pts * 1.3,
                 wrist=np.array([0.0, 0.0, 0.08]))
    ax = got["fig"].axes[0]
    labels = set(ax.get_legend_handles_labels()[1])
    assert {"contact", "friction cone edges", "contact normal (inward)", "fingertip",
            "hand (wrist)", "weakest force direction"} <= labels
    assert ax.get_xlabel() == "x (m)" and ax.get_zlabel() == "z (m)"


def test_validate_states_protocol_and_writes_results(tmp_path, capsys, monkeypatch):
    """validate prints its protocol (forces in N and m g, time line, thresholds in mm
    and degrees, MuJoCo contact parameters) and writes per-grasp results. The MJX
    program is stubbed (its physics is tests/test_validate.py's): the model, the
    squeeze LP and the settings are the real ones."""
    from gqjax.sim import validate

    calls = {}

    def program(batch):
        def run(mx, d0, state, forces, **kw):
            calls.setdefault("batches", []).append(len(forces))
            b = len(forces)
            z = np.zeros((b, 6))
            return z + 1e-4, z, np.zeros(b), np.zeros(b), np.ones(b, bool)
        return run

    monkeypatch.setattr(validate, "_batch_program", program)
    g = _box_grasps(tmp_path / "g.npz")
    out = tmp_path / "v.npz"
    rc = cli.main(["validate", "box", str(g), "--out", str(out), "--batch", "8", "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0
    # Row 3 has a NaN contact: not simulated, counted as failed; the other
    # 15 run in chunks of 8.
    assert calls["batches"] == [8, 8]
    for needle in ("validated 16 grasps", "chunks of 8", "1 grasps with non-finite", "3 x m g", "1 x m g",
                   "100 steps of 2 ms", "150 steps (0.3 s)", "< 8 mm", "< 10 deg",
                   "elliptic cones, condim 3", "solref 0.004 1",
                   "solimp 0.99 0.999 0.0005 0.5 2", "margin 0, gap 0", "balanced:",
                   "in equilibrium (balanced)"):
        assert needle in text, needle
    res = load_grasps(out)
    assert res.results["sim_success"].shape == (16,) and res.results["sim_success"][3] == 0
    assert np.all(np.isnan(res.results["sim_displacement"][3]))
    assert set(np.unique(res.results["sim_balanced"])) <= {0, 1}
    # Every simulated row touches the box's hull; the warning stays silent.
    assert res.results["sim_on_hull"][np.arange(16) != 3].all()
    assert "off the simulated convex hull" not in text
    sim = res.meta["simulation"]
    assert sim["squeeze_mode"] == "balanced" and len(sim["protocol"]) == 4
    assert sim["on_hull_distance_tol_m"] > 0 and sim["on_hull_angle_tol_rad"] > 0
    # A contact 10 mm inside the box is off the hull the simulation uses.
    inside = load_grasps(g)
    pts = np.array(inside.points)
    pts[0, 0] = [0.02, 0.01, 0.01]
    save_grasps(tmp_path / "inside.npz", GraspSet(pts, inside.normals, True, 0.5,
                                                  meta={"mesh": "box"}))
    rc = cli.main(["validate", "box", str(tmp_path / "inside.npz"), "--out",
                   str(tmp_path / "vi.npz"), "--batch", "8", "--quiet"])
    text_inside = capsys.readouterr().out
    assert rc == 0 and "1 of 15 grasps have a contact off the simulated convex hull" in text_inside
    on = load_grasps(tmp_path / "vi.npz").results["sim_on_hull"]
    assert on[0] == 0 and on[1] == 1
    rc = cli.main(["validate", "box", str(g), "--squeeze-mode", "equal", "--quiet"])
    assert rc == 0 and "equal: every finger along its normal" in capsys.readouterr().out
    assert "friction margin per unit of the strongest" in text       # the default objective
    rc = cli.main(["validate", "box", str(g), "--squeeze-objective", "edge", "--quiet"])
    assert rc == 0 and "least edge weight per unit total" in capsys.readouterr().out
