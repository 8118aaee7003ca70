"""Grasp files: lossless round trips between .npz, .json and .csv; clear errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gqjax.io.grasp_files import GraspFileError, GraspSet, load_grasps, save_grasps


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
               "upper": np.array([np.inf, 1.0, 2.0, 3.0, np.inf])[:n],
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
    ("bad.npz", "garbage", "not an .npz archive"),
    ("empty.npz", "", "not an .npz archive"),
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


def test_json_is_strict_with_null_for_non_finite(tmp_path):
    g = _grasps(np.random.default_rng(2))
    g.results["value"][1] = -np.inf
    g.results["lower"][1] = -np.inf
    g.points[2, 0, 0] = np.nan
    path = save_grasps(tmp_path / "g.json", g)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text

    def refuse(c):
        raise ValueError(c)
    doc = json.loads(text, parse_constant=refuse)      # a strict parser accepts it
    assert doc["grasps"][1]["result"]["value"] is None
    assert doc["grasps"][0]["result"]["upper"] is None   # +inf upper bound
    back = load_grasps(path)
    assert np.isneginf(back.results["value"][1]) and np.isposinf(back.results["upper"][0])
    assert np.isnan(back.points[2, 0, 0])


def test_empty_and_pointless_npz(tmp_path):
    empty = tmp_path / "e.npz"
    np.savez(empty)
    with pytest.raises(GraspFileError, match="archive is empty"):
        load_grasps(empty)
    none = tmp_path / "n.npz"
    np.savez(none, points=np.zeros((0, 3, 3)), normals=np.zeros((0, 3, 3)), friction=0.5)
    with pytest.raises(GraspFileError, match="no grasps"):
        load_grasps(none)


def test_friction_fill_and_shape_error_first(tmp_path):
    path = tmp_path / "nofric.npz"
    np.savez(path, points=np.zeros((2, 3, 3)), normals=np.ones((2, 3, 3)))
    with pytest.raises(GraspFileError, match="no per-contact friction"):
        load_grasps(path)
    g = load_grasps(path, friction=0.8)
    assert np.all(g.friction == 0.8)
    bad = tmp_path / "badshape.npz"
    np.savez(bad, points=np.zeros((2, 3, 3)), normals=np.ones((2, 2, 3)))
    with pytest.raises(GraspFileError, match="normals shape"):
        load_grasps(bad)


def test_negative_friction_is_one_short_line(tmp_path):
    path = tmp_path / "neg.npz"
    fr = np.full((50, 4), 0.5)
    fr[7, 2] = -0.3
    np.savez(path, points=np.zeros((50, 4, 3)), normals=np.ones((50, 4, 3)), friction=fr)
    with pytest.raises(GraspFileError, match="grasp 7 contact 2 has -0.3") as exc:
        load_grasps(path)
    assert "\n" not in str(exc.value) and len(str(exc.value)) < 200
