"""Test configuration.

float64 is enabled for the whole suite so that reference comparisons can be
made at 1e-9; float32 tests pass float32 arrays explicitly (the engine follows
the input dtype).
"""

import os
import subprocess
import sys
import time
from pathlib import Path

# XLA's CPU compile of the solver dominates this suite.  Its MLIR fusion
# emitters (XLA's default CPU codegen) take about 1.4-1.6x as long on one
# core as the older elemental emitters: 17.0 s against 12.3 s for the m=4,
# k=8 16-grasp program, 37.2 s against 23.8 s for exact L1, with the same
# values and statuses and run times within 3%
# (benchmarks/bench_cpu_codegen.py, 2-core dev box, JAX 0.10.2).  So the
# tests use the elemental emitters.  An XLA that no longer knows the flag
# would abort on it, hence the probe in a subprocess; the outcome is passed
# on through XLA_FLAGS to xdist workers and CLI subprocesses.
# GQJAX_TEST_XLA_DEFAULTS=1 runs the suite on XLA's default codegen.
_FAST_COMPILE_FLAG = "--xla_cpu_use_fusion_emitters=false"


def _flag_is_known(flag: str) -> bool:
    env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} {flag}".strip(),
               JAX_PLATFORMS="cpu")
    probe = "import jax.numpy as jnp; jnp.zeros(1).block_until_ready()"
    try:
        return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                              timeout=120).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


if (not os.environ.get("GQJAX_TEST_XLA_DEFAULTS")
        and "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", "")
        and _flag_is_known(_FAST_COMPILE_FLAG)):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_FAST_COMPILE_FLAG}".strip()

import jax  # noqa: E402  (after XLA_FLAGS is final)
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

# The solver's CPU compile (15-20 s a program) dominates the suite.  Test
# modules, xdist workers and CLI subprocesses compile the same programs again
# (modules free theirs, below), so a persistent compilation cache shared by the
# whole run turns each repeat into a disk load.  It lives under pytest's cache
# folder of the checkout, so a fresh clone starts empty; the environment
# variables carry it into subprocesses.
# The library's own caches (exported programs, OWS samples, SDF grids, the
# CUDA handler: $XDG_CACHE_HOME/gqjax, or $GQJAX_CACHE_DIR) go there too, so
# the suite never writes into the user's home.  A CUDA handler the user built
# is still found first beside the installed extension (cuda_build).
_TEST_CACHE = Path(__file__).resolve().parents[1] / ".pytest_cache"
os.environ["XDG_CACHE_HOME"] = str(_TEST_CACHE / "xdg")
os.environ.pop("GQJAX_CACHE_DIR", None)
os.environ.setdefault(
    "JAX_COMPILATION_CACHE_DIR",
    str(Path(__file__).resolve().parents[1] / ".pytest_cache" / "jax-compilation"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", "0")
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))
jax.config.update("jax_persistent_cache_min_entry_size_bytes",
                  int(os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"]))

DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def object_meshes():
    """Five small household-like meshes the suite builds (helpers.object_meshes):
    two open (bottle, can), one with zero-area faces (cereal)."""
    from helpers import object_meshes as build

    return build()


@pytest.fixture(scope="session")
def shadow_hand_dir(tmp_path_factory):
    """The Shadow Hand MJCF (tests/data/shadow_hand) with a small box written
    in place of every STL it names (the 1.7 MB of real meshes are not shipped)."""
    import re
    import shutil

    import trimesh

    out = tmp_path_factory.mktemp("shadow_hand")
    for f in (DATA / "shadow_hand").glob("*.xml"):
        shutil.copy(f, out / f.name)
    (out / "stls").mkdir()
    assets = (out / "shared_asset.xml").read_text()
    for tag in re.findall(r"<mesh [^>]*>", assets):
        name = re.search(r'file="([^"]+)"', tag).group(1)
        scaled = 'scale="0.001' in tag          # millimetre meshes
        size = 10.0 if scaled else 0.01         # a 1 cm box either way
        trimesh.creation.box((size, size, size)).export(out / "stls" / name)
    return out


# Compiled programs are dropped after a test module only once a worker holds
# this much memory: keeping every module's solver variants alive made a worker
# grow past 5 GB on the 2-core CI box, while clearing after every module made
# later modules trace and lower the shared programs again (seconds each; the
# persistent cache below only saves the XLA compile).
_CLEAR_ABOVE_BYTES = float(os.environ.get("GQJAX_TEST_CLEAR_CACHES_GB", "5")) * 2**30


def _resident_bytes():
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None   # unknown: clear, as if over the limit


@pytest.fixture(autouse=True, scope="module")
def _free_compiled_programs(request):
    """Drop compiled programs after a test module when memory runs high."""
    yield
    rss = _resident_bytes()
    if os.environ.get("GQJAX_COMPILE_LOG") and rss is not None:
        with open(os.environ["GQJAX_COMPILE_LOG"], "a") as fh:
            fh.write(f"{request.module.__name__}\t{rss / 2**30:.2f}\trss_gb\t"
                     f"{os.environ.get('PYTEST_XDIST_WORKER', '-')}\t{time.time():.1f}\n")
    if rss is None or rss > _CLEAR_ABOVE_BYTES:
        jax.clear_caches()


# Opt-in diagnostic: GQJAX_COMPILE_LOG=path appends "test<TAB>seconds<TAB>kind"
# for every trace, lowering and XLA compile (and each module's resident
# memory), to find which tests pay for which programs.
if os.environ.get("GQJAX_COMPILE_LOG"):
    _LOGGED = {"/jax/core/compile/backend_compile_duration": "compile",
               "/jax/core/compile/jaxpr_trace_duration": "trace",
               "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower"}

    def _log_compile(event, duration, **_):
        if event in _LOGGED:
            test = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]
            with open(os.environ["GQJAX_COMPILE_LOG"], "a") as fh:
                fh.write(f"{test}\t{duration:.2f}\t{_LOGGED[event]}\t"
                         f"{os.environ.get('PYTEST_XDIST_WORKER', '-')}\t{time.time():.1f}\n")

    jax.monitoring.register_event_duration_secs_listener(_log_compile)
