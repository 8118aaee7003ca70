"""Set-up shared by the CPU reference benchmarks; import it before numpy.

BLAS/OpenMP are pinned to one thread (the C++ reference and scipy Qhull are
timed single-threaded, against one core of anything else), and JAX runs in
float64 (the reference's precision).
"""

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
