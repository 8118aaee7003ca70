"""Grasp files: lossless round trips between .npz, .json and .csv; clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gqjax.grasp_io import GraspFileError, GraspSet, load_grasps, save_grasps


def _grasps(rng, n=5, m=3, results=True):
    p = rng.normal(size=(n, m, 3))
    nrm = rng.normal(size=(n, m, 3))
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    mask = np.ones((n, m), bool)
    mask[1, 2] = False
    fr = rng.uniform(0.2, 1.0, size=(n, m))
    res = {}
    if results:
        res = {"value": rng.normal(size=n), "lower": rng.normal(size=n),
               "upper": np.array([np.inf, 1.0, 2.0, 3.0, -np.inf])[:n],
               "status": rng.integers(0, 64, size=n).astype(np.int32),
               "iterations": rng.integers(0, 100, size=n).astype(np.int32),
               "force_closure": rng.random(n) > 0.5,
               "direction": rng.normal(size=(n, 6))}
    return GraspSet(p, nrm, mask, fr, res, {"mesh": "x.stl", "model": {"cone": 8}})


def _same(a: GraspSet, b: GraspSet):
    for k in ("points", "normals", "mask", "friction"):
        x, y = getattr(a, k), getattr(b, k)
        assert x.dtype == y.dtype and np.array_equal(x, y), k
    assert set(a.results) == set(b.results)
    for k in a.results:
        assert a.results[k].dtype == b.results[k].dtype, k
        assert np.array_equal(a.results[k], b.results[k]), k
    assert a.meta["mesh"] == b.meta["mesh"] and a.meta["model"] == b.meta["model"]


@pytest.mark.parametrize("first", [".npz", ".json", ".csv"])
@pytest.mark.parametrize("second", [".npz", ".json", ".csv"])
def test_round_trip_between_formats_is_lossless(tmp_path, first, second):
    g = _grasps(np.random.default_rng(0))
    a = load_grasps(save_grasps(tmp_path / f"a{first}", g))
    b = load_grasps(save_grasps(tmp_path / f"b{second}", a))
    _same(g, a)
    _same(g, b)


def test_without_results(tmp_path):
    g = _grasps(np.random.default_rng(1), results=False)
    for ext in (".npz", ".json", ".csv"):
        back = load_grasps(save_grasps(tmp_path / f"g{ext}", g))
        assert back.results == {}
        _same(g, back)


def test_json_friction_from_meta(tmp_path):
    doc = {"schema": "gqjax-grasps/1", "meta": {"friction": 0.7},
           "grasps": [{"points": [[0, 0, 1], [0, 0, -1]], "normals": [[0, 0, -1], [0, 0, 1]]}]}
    path = tmp_path / "g.json"
    path.write_text(json.dumps(doc))
    g = load_grasps(path)
    assert g.points.shape == (1, 2, 3) and np.all(g.friction == 0.7) and g.mask.all()


@pytest.mark.parametrize("name, text, needle", [
    ("bad.json", "{not json", "not a gqjax-grasps/1 file"),
    ("bad.json", json.dumps({"meta": {}}), "'grasps'"),
    ("bad.csv", "a,b\n1,2\n", "CSV header"),
    ("bad.npz", "garbage", "not a gqjax-grasps/1 file"),
    ("bad.txt", "", "unknown grasp file extension"),
])
def test_bad_files_give_one_clear_error(tmp_path, name, text, needle):
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(GraspFileError, match=needle.replace("(", r"\(")) as exc:
        load_grasps(path)
    assert "\n" not in str(exc.value)


def test_missing_file_and_bad_shapes(tmp_path):
    with pytest.raises(GraspFileError, match="no such grasp file"):
        load_grasps(tmp_path / "none.npz")
    with pytest.raises(GraspFileError, match="normals shape"):
        GraspSet(np.zeros((2, 3, 3)), np.zeros((2, 2, 3)), True, 0.5)
    with pytest.raises(GraspFileError, match="leading dimension"):
        GraspSet(np.zeros((2, 3, 3)), np.zeros((2, 3, 3)), True, 0.5, {"value": np.zeros(3)})
