"""A disk cache of traced and lowered programs (``jax.export``), for the CLI.

JAX's persistent compilation cache keeps XLA's compiled code, but a new
process must still trace and lower a program before it can look that code
up.  For the hand planner's step (MJX kinematics, the engine and its
gradient over all seeds) this re-trace was about 3 s of a 13 s warm
``gqjax demo`` on the 2-core dev box.  :func:`call` stores the lowered
program (StableHLO, serialised by ``jax.export``) and runs the stored one in
later processes instead of tracing again.

A stored program is reused only when everything that could change it is
unchanged; all of it goes into the file's key:

* the arguments' tree structure with its static data (an MJX model keeps
  numpy arrays there), and every leaf's shape, dtype and weak type;
* the caller's static arguments;
* Python, gqjax, JAX/jaxlib, NumPy, optax and MuJoCo versions; the bytes of
  every gqjax source file and compiled extension; ``gqjax.defaults``' values
  (the API may change them at run time); JAX's configuration; the
  ``GQJAX_*`` environment and ``XLA_FLAGS``; the devices.

Whatever cannot be described by value (a function, an object known only by
its address) makes the call uncacheable, and it runs the plain jitted
function.  A missing, unreadable, corrupt or mismatched file, and any error
while exporting, storing, loading or calling a stored program, also falls
back to tracing: the cache can cost a trace, never give a wrong program.

Off unless a caller turns it on with :func:`enabled`; the CLI does, for the
duration of a command, next to the compilation cache (``--no-cache`` and
``GQJAX_CACHE_DIR=0`` keep it off).  Files live in
``$XDG_CACHE_HOME/gqjax/export`` by default (:func:`default_dir`).
Serialisation needs the ``flatbuffers`` package; without it nothing is
stored and every call traces as before.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import hashlib
import importlib
import json
import os
import platform
import sys
from pathlib import Path
from typing import Callable, Optional

import jax
import numpy as np

# Bumped whenever the file layout or the key's contents change.
FORMAT = 1
_MAGIC = b"gqjax-export"
SUFFIX = ".jaxexport"

_dir: Optional[Path] = None
# Per process: call signature -> (compiled caller, output tree) or _PLAIN.
_memo: dict = {}
_PLAIN = object()
# What the cache did, for tests and diagnostics.
stats = {"loaded": 0, "stored": 0, "exported": 0, "plain": 0, "rejected": 0}


class Uncacheable(Exception):
    """Raised while building a key for a value that has no exact description."""


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/gqjax/export``, beside the compilation cache."""
    from gqjax import runtime

    return runtime.default_cache_dir().parent / "export"


def active_dir() -> Optional[Path]:
    """The directory in use, or None while the cache is off."""
    return _dir


@contextlib.contextmanager
def enabled(path=None):
    """Use the exported-program cache inside the ``with`` block.

    Args:
      path: the directory (created if needed); default :func:`default_dir`.
        If it cannot be created the cache stays off.
    Yields:
      the directory in use, or None.
    """
    global _dir
    before = _dir
    d = Path(path) if path is not None else default_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        d = None
    _dir = d
    try:
        yield d
    finally:
        _dir = before


def clear_memory() -> None:
    """Forget the programs loaded in this process (the files stay)."""
    _memo.clear()


# --- keys ---------------------------------------------------------------------------

def _describe(obj, depth: int = 0):
    """A JSON-able description of ``obj`` that is equal iff the values are."""
    if depth > 64:
        raise Uncacheable("nested too deep")
    if obj is None or isinstance(obj, (bool, int, float, str, complex)):
        return [type(obj).__name__, repr(obj)]
    if isinstance(obj, bytes):
        return ["bytes", hashlib.sha256(obj).hexdigest()]
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise Uncacheable("object array")
        data = np.ascontiguousarray(obj).tobytes()
        return ["ndarray", obj.dtype.str, list(obj.shape), hashlib.sha256(data).hexdigest()]
    if isinstance(obj, np.generic):
        return ["np", obj.dtype.str, repr(obj.item())]
    if isinstance(obj, np.dtype):
        return ["dtype", obj.str]
    if isinstance(obj, enum.Enum):
        return ["enum", _type_name(type(obj)), repr(obj.value)]
    if isinstance(obj, type):
        return ["type", _type_name(obj)]
    if isinstance(obj, (list, tuple)):
        return [_type_name(type(obj)), [_describe(x, depth + 1) for x in obj]]
    if isinstance(obj, dict):
        items = sorted(((repr(k), _describe(v, depth + 1)) for k, v in obj.items()),
                       key=lambda kv: kv[0])
        return ["dict", items]
    if callable(obj):
        # Code is known by identity only (a function, a partial, a jitted
        # function, an optax transformation's update).
        raise Uncacheable(f"callable {obj!r}")
    if dataclasses.is_dataclass(obj):
        return [_type_name(type(obj)),
                [[f.name, _describe(getattr(obj, f.name), depth + 1)]
                 for f in dataclasses.fields(obj)]]
    # Any other object is described by its attributes, e.g. MJX's wrapper of
    # a static numpy array (slots, default repr with an address).
    slots = [s for c in type(obj).__mro__ for s in getattr(c, "__slots__", ())
             if s not in ("__dict__", "__weakref__")]
    attrs = dict(getattr(obj, "__dict__", {}))
    for s in slots:
        if hasattr(obj, s):
            attrs[s] = getattr(obj, s)
    if not attrs:
        raise Uncacheable(f"{type(obj).__name__} has no value-based description")
    return [_type_name(type(obj)), _describe(attrs, depth + 1)]


def _type_name(t) -> str:
    return f"{t.__module__}:{t.__qualname__}"


def _treedef_description(treedef):
    nd = treedef.node_data()
    if nd is None:
        return "*"
    ty, aux = nd
    return [_type_name(ty), _describe(aux), [_treedef_description(c) for c in treedef.children()]]


def _aval(x):
    """``(shape, dtype, weak_type)`` of a leaf, hashable."""
    a = jax.typeof(x) if hasattr(jax, "typeof") else jax.core.get_aval(x)
    return (tuple(a.shape), str(a.dtype), bool(getattr(a, "weak_type", False)))


_environment_digest: Optional[str] = None


def _environment() -> str:
    """Digest of what, besides the arguments, the trace depends on (per process)."""
    global _environment_digest
    if _environment_digest is not None:
        return _environment_digest
    import importlib.metadata as md

    from gqjax import defaults
    from gqjax._version import __version__

    h = hashlib.sha256()

    def add(*parts):
        for p in parts:
            h.update(p if isinstance(p, bytes) else str(p).encode())
            h.update(b"\0")

    add(FORMAT, sys.version, platform.machine(), __version__)
    for dist in ("jax", "jaxlib", "numpy", "optax", "mujoco", "mujoco-mjx", "ml_dtypes"):
        try:
            add(dist, md.version(dist))
        except md.PackageNotFoundError:
            add(dist, "-")
    root = Path(__file__).resolve().parents[1]          # the gqjax package
    for f in sorted(root.rglob("*.py")):
        add(f.relative_to(root).as_posix(), f.read_bytes())
    for name in ("gqjax._engine_ext", "gqjax._reference_ext"):
        mod = sys.modules.get(name)
        if mod is None:
            with contextlib.suppress(ImportError):
                mod = importlib.import_module(name)
        path = getattr(mod, "__file__", None)
        add(name, Path(path).read_bytes() if path else "-")
    add(json.dumps(_describe({k: v for k, v in vars(defaults).items()
                              if k.isupper() and not callable(v)})))
    _environment_digest = h.hexdigest()
    return _environment_digest


def _runtime_state():
    """The parts of the key that may change within a process."""
    env = {k: v for k, v in os.environ.items()
           if (k.startswith("GQJAX_") and k != "GQJAX_CACHE_DIR") or k == "XLA_FLAGS"}
    devices = []
    for d in jax.devices():
        mem = None
        with contextlib.suppress(Exception):   # backends without memory stats
            mem = (d.memory_stats() or {}).get("bytes_limit")
        devices.append([d.platform, d.device_kind, mem])
    config = {k: repr(v) for k, v in jax.config.values.items()}
    return [jax.default_backend(), devices, sorted(env.items()), sorted(config.items())]


def key(name: str, args, static=()) -> str:
    """The hex key of ``name`` called on ``args`` (a pytree) with ``static``.

    Raises:
      Uncacheable: some part of the arguments has no exact description.
    """
    leaves, treedef = jax.tree_util.tree_flatten(args)
    return _key(name, leaves, treedef, static)


def _key(name, leaves, treedef, static) -> str:
    desc = [name, _environment(), _runtime_state(), _treedef_description(treedef),
            [list(_aval(x)) for x in leaves], _describe(static)]
    return hashlib.sha256(json.dumps(desc, sort_keys=True).encode()).hexdigest()


# --- output trees (no pickle: rebuilt from builtin containers and namedtuples) ----------

def _encode_tree(treedef):
    nd = treedef.node_data()
    if nd is None:
        return "*"
    ty, aux = nd
    kids = [_encode_tree(c) for c in treedef.children()]
    if ty in (tuple, list, type(None)):
        return [ty.__name__, kids]
    if ty is dict:
        return ["dict", [str(k) for k in aux], kids]
    if issubclass(ty, tuple) and hasattr(ty, "_fields"):
        return ["namedtuple", _type_name(ty), kids]
    raise Uncacheable(f"output node {ty!r}")


def _decode_tree(code):
    """A pytree with the encoded structure (leaves 0), for ``tree_structure``."""
    if code == "*":
        return 0
    kind = code[0]
    if kind == "NoneType":
        return None
    if kind in ("tuple", "list"):
        kids = [_decode_tree(c) for c in code[1]]
        return tuple(kids) if kind == "tuple" else kids
    if kind == "dict":
        return dict(zip(code[1], (_decode_tree(c) for c in code[2])))
    if kind == "namedtuple":
        module, qual = code[1].split(":")
        ty = importlib.import_module(module)
        for part in qual.split("."):
            ty = getattr(ty, part)
        if not (isinstance(ty, type) and issubclass(ty, tuple) and hasattr(ty, "_fields")):
            raise ValueError(f"{code[1]} is not a namedtuple")
        return ty(*(_decode_tree(c) for c in code[2]))
    raise ValueError(f"unknown node {kind!r}")


# --- export, store, load --------------------------------------------------------------

def _disabled_checks():
    """The engine's own FFI targets.

    jax.export refuses custom calls without a cross-version compatibility
    promise; none is needed here, as the key holds the extension's bytes, so
    a stored program only ever runs against the handlers it was made with.
    """
    from gqjax import engine

    return [jax.export.DisabledSafetyCheck.custom_call(name)
            for name in engine.ffi_target_names()]


def _register_handlers() -> None:
    """Register the engine's FFI targets, as tracing the engine would.

    A loaded program skips that trace, and XLA refuses (or recompiles) a
    program whose custom-call targets are unknown to the process.
    """
    from gqjax import engine

    engine.register_ffi_targets()


def _export(fun, leaves, treedef):
    out_trees = []

    def flat(*xs):
        out = fun(*jax.tree_util.tree_unflatten(treedef, xs))
        out_leaves, out_tree = jax.tree_util.tree_flatten(out)
        out_trees.append(out_tree)
        return out_leaves

    exp = jax.export.export(jax.jit(flat), disabled_checks=_disabled_checks())(*leaves)
    out_tree = out_trees[-1]
    code = _encode_tree(out_tree)
    if jax.tree_util.tree_structure(_decode_tree(code)) != out_tree:
        raise Uncacheable("output tree does not round-trip")
    return exp, out_tree, code


def _store(path: Path, k: str, exp, code) -> None:
    from gqjax.runtime import atomic_output

    blob = bytes(exp.serialize())
    header = json.dumps({"format": FORMAT, "key": k, "out_tree": code,
                         "sha256": hashlib.sha256(blob).hexdigest()}).encode()
    with atomic_output(path) as tmp, open(tmp, "wb") as f:
        f.write(_MAGIC + b"\n" + header + b"\n" + blob)


def _load(path: Path, k: str, leaves):
    """``(exported, out_tree)`` from ``path`` if it holds the program of key ``k``."""
    data = path.read_bytes()
    magic, header, blob = data.split(b"\n", 2)
    meta = json.loads(header)
    if (magic != _MAGIC or meta.get("format") != FORMAT or meta.get("key") != k
            or hashlib.sha256(blob).hexdigest() != meta.get("sha256")):
        raise ValueError("not this program's file")
    exp = jax.export.deserialize(bytearray(blob))
    got = [(tuple(a.shape), str(a.dtype)) for a in exp.in_avals]
    want = [_aval(x)[:2] for x in leaves]
    if got != want or jax.default_backend() not in exp.platforms:
        raise ValueError("stored program has other inputs or platform")
    out_tree = jax.tree_util.tree_structure(_decode_tree(meta["out_tree"]))
    if out_tree.num_leaves != len(exp.out_avals):
        raise ValueError("stored output tree does not match the program")
    return exp, out_tree


def _prepare(d: Path, name, fun, leaves, treedef, static):
    try:
        k = _key(name, leaves, treedef, static)
    except Uncacheable:
        return _PLAIN
    path = d / f"{name}-{k[:32]}{SUFFIX}"
    exp = None
    if path.exists():
        try:
            exp, out_tree = _load(path, k, leaves)
            _register_handlers()
            stats["loaded"] += 1
        except Exception:  # noqa: BLE001 - unreadable or corrupt: export again
            stats["rejected"] += 1
    if exp is None:
        try:
            exp, out_tree, code = _export(fun, leaves, treedef)
            stats["exported"] += 1
        except Exception:  # noqa: BLE001 - e.g. a host callback: not exportable
            return _PLAIN
        try:
            _store(path, k, exp, code)
            stats["stored"] += 1
        except Exception:  # noqa: BLE001 - read-only cache, no flatbuffers: trace next time
            pass
    return jax.jit(exp.call), out_tree


def call(name: str, fun: Callable, args: tuple, *, static=()):
    """``fun(*args)``, through a stored exported program while the cache is on.

    Args:
      name: the program's name (the file's prefix).
      fun: a pure function of array pytrees (typically a jitted function
        with its static arguments bound); its outputs must be built from
        tuples, lists, dicts, None and namedtuples.
      args: the positional arguments, a tuple of pytrees.
      static: what else the program depends on (the bound static
        arguments), described by value in the key; a function or other
        object known only by identity makes the call uncacheable.
    Returns:
      what ``fun(*args)`` returns.
    """
    d = _dir
    if d is None:
        return fun(*args)
    leaves, treedef = jax.tree_util.tree_flatten(args)
    try:
        # Within a process the memo plays the part of jit's own cache, keyed
        # the same way (tree, avals, statics); the full key is built once.
        sig = (str(d), name, treedef, tuple(_aval(x) for x in leaves), static)
        entry = _memo.get(sig)
    except TypeError:            # an unhashable static: no memo, no cache
        stats["plain"] += 1
        return fun(*args)
    if entry is None:
        entry = _prepare(d, name, fun, leaves, treedef, static)
        _memo[sig] = entry
    if entry is _PLAIN:
        stats["plain"] += 1
        return fun(*args)
    caller, out_tree = entry
    try:
        out = caller(*leaves)
    except Exception:  # noqa: BLE001 - a stored program JAX will not run here
        stats["rejected"] += 1
        _memo[sig] = _PLAIN
        return fun(*args)
    return jax.tree_util.tree_unflatten(out_tree, out)
