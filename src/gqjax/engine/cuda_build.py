"""Finding and building the engine's CUDA handler (host code, no JAX tracing).

The CUDA handler (kernels/engine/ffi_cuda.cu) is a plain shared library whose
XLA FFI symbols :mod:`gqjax.engine.ffi` registers for the ``CUDA`` platform.
It comes from one of two places, first found wins:

1. ``gqjax/_engine_cuda.so``, built by ``pip install .`` when CMake finds a
   CUDA compiler (a CUDA toolkit's ``nvcc``, ``$CUDACXX``, or the
   ``nvidia-cuda-nvcc`` pip package in the build environment);
2. a per-user cache (``$GQJAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/gqjax``,
   default ``~/.cache/gqjax``), built here on first use with the ``nvcc``
   of ``pip install "gqjax[cuda]"`` (the ``nvidia-cuda-nvcc`` wheel), for
   the GPU's own architecture.  A pip
   install cannot use a compiler that its own extras bring (the build runs
   before they are installed), hence this second path.

Run as a script, ``python cuda_build.py --nvcc`` prints the compiler found
(CMakeLists.txt uses it; it imports nothing from gqjax).
"""

from __future__ import annotations

import glob
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Optional

_SOURCES = ("ffi_cuda.cu", "ffi_common.hpp", "handler.hpp", "solver.hpp", "support.hpp",
            "twice_double.hpp")
_LIB_NAME = "_engine_cuda.so"


def find_nvcc() -> Optional[str]:
    """Path of a CUDA compiler: ``$CUDACXX``, ``nvcc`` on PATH, the CUDA
    toolkit's default location, or the ``nvidia-cuda-nvcc`` pip package."""
    env = os.environ.get("CUDACXX")
    if env and os.path.exists(env):
        return env
    on_path = shutil.which("nvcc")
    if on_path:
        return on_path
    for home in (os.environ.get("CUDA_HOME"), os.environ.get("CUDA_PATH"), "/usr/local/cuda"):
        if home and os.path.exists(os.path.join(home, "bin", "nvcc")):
            return os.path.join(home, "bin", "nvcc")
    try:  # nvidia-cuda-nvcc: nvidia/cu13/bin/nvcc (13.x), nvidia/cuda_nvcc/bin/nvcc (12.x)
        import nvidia  # noqa: PLC0415 - optional namespace package
    except ImportError:
        return None
    found = []
    for root in getattr(nvidia, "__path__", []):
        found += glob.glob(os.path.join(root, "*", "bin", "nvcc"))
    return sorted(found)[-1] if found else None


def _wheel_dirs(nvcc: str, kind: str):
    """``include``/``lib`` folders of the nvidia-* wheels beside a pip nvcc."""
    parts = Path(nvcc).resolve().parts
    if "nvidia" not in parts:
        return []
    root = Path(*parts[:parts.index("nvidia") + 1])
    return sorted(str(d) for d in root.glob(f"*/{kind}") if d.is_dir())


def source_dir() -> Optional[Path]:
    """Where the handler's sources are: the checkout's kernels/engine, or the
    copy a wheel ships in gqjax/engine/csrc."""
    here = Path(__file__).resolve().parent
    for d in (here.parents[2] / "kernels" / "engine", here / "csrc"):
        if all((d / s).exists() for s in _SOURCES):
            return d
    return None


def installed_library() -> Optional[Path]:
    """The library ``pip install`` built, if it did: beside the compiled
    modules (which an editable install keeps apart from the sources)."""
    import importlib.util  # noqa: PLC0415 - script mode imports nothing else

    dirs = [Path(__file__).resolve().parents[1]]
    try:
        spec = importlib.util.find_spec("gqjax._engine_ext")
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        dirs.insert(0, Path(spec.origin).parent)
    for d in dirs:
        if (d / _LIB_NAME).exists():
            return d / _LIB_NAME
    return None


def _cache_dir() -> Path:
    # The same root as the library's other caches (runtime.default_cache_dir).
    root = os.environ.get("GQJAX_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"),
        "gqjax")
    return Path(root) / "cuda"


def build(arch: str, *, nvcc: Optional[str] = None, include_dir: Optional[str] = None,
          quiet: bool = True) -> Path:
    """Compile the CUDA handler for ``arch`` (e.g. ``"sm_90"``) into the cache.

    Args:
      arch: the GPU's architecture, ``sm_<major><minor>``.
      nvcc: the compiler (default :func:`find_nvcc`).
      include_dir: XLA FFI headers (default ``jax.ffi.include_dir()``).
      quiet: hide the compiler's output unless it fails.
    Returns:
      Path of the shared library (reused when sources, compiler and arch
      are unchanged).
    Raises:
      RuntimeError: no compiler, no sources, or a failed compile (with the
        compiler's message).
    """
    nvcc = nvcc or find_nvcc()
    if nvcc is None:
        raise RuntimeError("no CUDA compiler: install the CUDA toolkit or "
                           "pip install 'gqjax[cuda]' (nvidia-cuda-nvcc)")
    src = source_dir()
    if src is None:
        raise RuntimeError("the CUDA handler's sources are missing from this install")
    if include_dir is None:
        import jax  # noqa: PLC0415 - only needed here

        include_dir = jax.ffi.include_dir()
    h = hashlib.sha256()
    for s in _SOURCES:
        h.update((src / s).read_bytes())
    h.update(f"{nvcc}|{arch}|{include_dir}".encode())
    out = _cache_dir() / f"engine_cuda-{h.hexdigest()[:16]}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(f".{os.getpid()}.tmp")
    # -fmad=false: no fused multiply-adds, as the CPU build (-ffp-contract=off),
    # so the two handlers round alike and agree row for row.
    cmd = [nvcc, "-std=c++17", "-O3", f"-arch={arch}", "-fmad=false", "-shared", "-Xcompiler",
           "-fPIC", "-isystem", include_dir, "-I", str(src)]
    # The CUDA 12 wheels keep the runtime's headers and static library in
    # sibling packages (nvidia/cuda_runtime); the CUDA 13 wheel holds both.
    for d in _wheel_dirs(nvcc, "include"):
        cmd += ["-isystem", d]
    for d in _wheel_dirs(nvcc, "lib"):
        cmd += ["-L", d]
    cmd += [str(src / "ffi_cuda.cu"), "-o", str(tmp)]
    proc = subprocess.run(cmd, capture_output=quiet, text=True)
    if proc.returncode != 0:
        raise RuntimeError("building the CUDA handler failed:\n" + (proc.stderr or "")[-4000:])
    os.replace(tmp, out)
    return out


if __name__ == "__main__":
    if sys.argv[1:] == ["--nvcc"]:
        print(find_nvcc() or "")
    else:
        print(__doc__)
