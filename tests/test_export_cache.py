"""The exported-program cache (gqjax.plan.export_cache): round trip, keys, fallbacks."""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import textwrap
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gqjax.cli import app as cli
from gqjax.plan import export_cache

try:
    import flatbuffers  # noqa: F401
    HAVE_FLATBUFFERS = True
except ImportError:
    HAVE_FLATBUFFERS = False
# Storing a program needs jax.export's serialisation (a gqjax dependency).
stores = pytest.mark.skipif(not HAVE_FLATBUFFERS, reason="jax.export serialisation needs flatbuffers")


class Pair(NamedTuple):
    a: jax.Array
    b: jax.Array


def _make(traces: list):
    """A fresh jitted function (its own trace cache) that records its traces."""

    @functools.partial(jax.jit, static_argnames=("scale",))
    def f(p, x, *, scale):
        traces.append(x.shape)
        return Pair(p.a * scale + x, jnp.sin(p.b)), {"sum": jnp.sum(x), "none": None}

    return f


def _args(n=3, dtype=jnp.float64):
    return (Pair(jnp.arange(n, dtype=dtype), jnp.ones(n, dtype)), jnp.full(n, 2.0, dtype))


def _call(traces, args, scale=2.0):
    fun = functools.partial(_make(traces), scale=scale)
    return export_cache.call("t", fun, args, static=("scale", scale))


def _same(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    assert ta == tb
    for x, y in zip(la, lb):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.fixture
def cache(tmp_path):
    export_cache.clear_memory()
    before = dict(export_cache.stats)
    with export_cache.enabled(tmp_path) as d:
        yield d, (lambda k: export_cache.stats[k] - before[k])
    export_cache.clear_memory()


def test_off_by_default_runs_the_plain_function():
    assert export_cache.active_dir() is None
    traces = []
    out = export_cache.call("t", functools.partial(_make(traces), scale=2.0), _args())
    assert len(traces) == 1 and float(out[1]["sum"]) == 6.0


@stores
def test_round_trip_loads_without_tracing(cache):
    d, delta = cache
    traces = []
    want = functools.partial(_make([]), scale=2.0)(*_args())
    first = _call(traces, _args())
    files = list(d.glob("t-*" + export_cache.SUFFIX))
    assert len(files) == 1 and delta("exported") == 1 and delta("stored") == 1
    _same(first, want)
    export_cache.clear_memory()                      # as a new process would start
    traces.clear()
    again = _call(traces, _args())
    assert traces == [] and delta("loaded") == 1      # the stored program ran, no trace
    _same(again, want)
    assert isinstance(again[0], Pair) and again[1]["none"] is None
    again2 = _call(traces, _args())                   # later calls: the loaded program
    assert traces == [] and delta("loaded") == 1
    _same(again2, want)


@stores
@pytest.mark.parametrize("change", ["shape", "dtype", "static", "weak_type"])
def test_a_changed_program_does_not_reuse_the_file(cache, change):
    d, delta = cache
    p = _args()[0]
    base, args, scale = _args(), _args(), 2.0
    if change == "shape":
        args = _args(n=4)
    elif change == "dtype":
        args = _args(dtype=jnp.float32)
    elif change == "static":
        scale = 3.0
    else:   # a Python scalar traces weakly typed: another program
        base, args = (p, jnp.asarray(2.0, jnp.float64)), (p, 2.0)
    _call([], base)
    export_cache.clear_memory()
    traces = []
    out = _call(traces, args, scale)
    assert len(traces) == 1 and delta("loaded") == 0 and delta("exported") == 2
    assert len(list(d.glob("t-*" + export_cache.SUFFIX))) == 2
    _same(out, functools.partial(_make([]), scale=scale)(*args))


def test_key_covers_static_tree_data_and_the_environment(monkeypatch):
    base = export_cache.key("t", _args(), ("scale", 2.0))
    assert export_cache.key("t", _args(), ("scale", 2.0)) == base
    assert export_cache.key("u", _args(), ("scale", 2.0)) != base
    assert export_cache.key("t", _args(), ("scale", 2.5)) != base
    # Static data inside the tree (an MJX model keeps numpy arrays there) is
    # keyed by value, not by the address in its repr.
    from gqjax.hands import three_finger

    mx = three_finger().mjx_model
    k1 = export_cache.key("t", (mx,))
    assert export_cache.key("t", (three_finger().mjx_model,)) == k1
    monkeypatch.setenv("GQJAX_THREADS", "3")        # read while the engine traces
    assert export_cache.key("t", _args(), ("scale", 2.0)) != base


def test_uncacheable_statics_run_plain(cache):
    d, delta = cache
    with pytest.raises(export_cache.Uncacheable):
        export_cache.key("t", _args(), (lambda x: x,))
    traces = []
    fun = functools.partial(_make(traces), scale=2.0)
    out = export_cache.call("t", fun, _args(), static=(lambda x: x,))
    assert len(traces) == 1 and delta("plain") == 1 and not list(d.iterdir())
    assert float(out[1]["sum"]) == 6.0


@stores
@pytest.mark.parametrize("damage", ["garbage", "truncated", "flipped", "other_key", "empty"])
def test_a_corrupt_file_falls_back_and_is_rewritten(cache, damage):
    d, delta = cache
    want = _call([], _args())
    (path,) = d.glob("t-*" + export_cache.SUFFIX)
    data = path.read_bytes()
    if damage == "garbage":
        path.write_bytes(os.urandom(len(data)))
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flipped":          # one byte of the program: the checksum catches it
        b = bytearray(data)
        b[-100] ^= 0x01
        path.write_bytes(bytes(b))
    elif damage == "other_key":
        magic, header, blob = data.split(b"\n", 2)
        meta = json.loads(header)
        meta["key"] = "0" * 64
        path.write_bytes(magic + b"\n" + json.dumps(meta).encode() + b"\n" + blob)
    else:
        path.write_bytes(b"")
    export_cache.clear_memory()
    traces = []
    out = _call(traces, _args())
    assert len(traces) == 1 and delta("rejected") == 1 and delta("loaded") == 0
    _same(out, want)
    export_cache.clear_memory()                       # the rewritten file loads again
    traces = []
    _same(_call(traces, _args()), want)
    assert traces == [] and delta("loaded") == 1


def test_a_cache_that_cannot_be_written_still_computes(tmp_path, monkeypatch):
    (tmp_path / "file").write_text("")
    with export_cache.enabled(tmp_path / "file" / "export") as d:
        assert d is None and export_cache.active_dir() is None
        assert float(_call([], _args())[1]["sum"]) == 6.0

    for error in (OSError("read-only file system"), ImportError("no flatbuffers")):
        def refuse(*_, error=error):
            raise error

        monkeypatch.setattr(export_cache, "_store", refuse)
        export_cache.clear_memory()
        with export_cache.enabled(tmp_path / "ro") as d:
            assert float(_call([], _args())[1]["sum"]) == 6.0
            assert not list(d.iterdir())
    export_cache.clear_memory()


def test_cli_turns_it_on_per_command_and_no_cache_turns_it_off(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("GQJAX_CACHE_DIR", raising=False)
    with cli._export_cache(argparse.Namespace(no_cache=False)):
        assert export_cache.active_dir() == tmp_path / "gqjax" / "export"
    assert export_cache.active_dir() is None
    with cli._export_cache(argparse.Namespace(no_cache=True)):
        assert export_cache.active_dir() is None
    monkeypatch.setenv("GQJAX_CACHE_DIR", "0")
    with cli._export_cache(argparse.Namespace(no_cache=False)):
        assert export_cache.active_dir() is None


_PLAN_SCRIPT = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import gqjax
    from gqjax import hands, plan
    from gqjax.geometry import surface
    from gqjax.plan import export_cache
    mesh = surface.builtin_object("cylinder")
    model = gqjax.GraspModel(friction=0.5, cone=8, norm="l1", torque_scale="radius")
    with export_cache.enabled(sys.argv[1]):
        r = plan.plan_hand(mesh, hands.three_finger(), model, num_seeds=4, steps=2, key=1)
    np.savez(sys.argv[2], value=np.asarray(r.quality.value), qpos=np.asarray(r.qpos),
             objective=np.asarray(r.objective))
    print(json.dumps(export_cache.stats))
""")


@stores
@pytest.mark.slow
def test_hand_planner_step_reloads_in_a_new_process(tmp_path):
    """A second process runs the stored planner step (engine FFI calls inside)
    without tracing it, and plans the same grasps."""
    script = tmp_path / "plan.py"
    script.write_text(_PLAN_SCRIPT)
    runs = []
    for i in range(2):
        r = subprocess.run([sys.executable, str(script), str(tmp_path / "export"),
                            str(tmp_path / f"r{i}.npz")], capture_output=True, text=True,
                           timeout=900)
        assert r.returncode == 0, r.stderr[-3000:]
        assert "Error reading persistent compilation cache" not in r.stderr
        runs.append(json.loads(r.stdout.strip().splitlines()[-1]))
    assert runs[0]["exported"] == 1 and runs[0]["stored"] == 1 and runs[0]["loaded"] == 0
    assert runs[1]["loaded"] == 1 and runs[1]["exported"] == 0 and runs[1]["rejected"] == 0
    a, b = np.load(tmp_path / "r0.npz"), np.load(tmp_path / "r1.npz")
    for k in ("value", "qpos", "objective"):
        np.testing.assert_array_equal(a[k], b[k])
