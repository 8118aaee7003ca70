#!/usr/bin/env bash
# Device-toolchain probe (one short call): versions, and a CUDA FFI handler
# built with nvcc against jax.ffi's headers, registered and run from JAX.
set -u
OUT="${OUT:-/tmp/probe_out}"; mkdir -p "$OUT"
D="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
{
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader
nvcc --version | tail -2; cmake --version | head -1; python3 --version
python3 -c "import jax, jaxlib; print('jax', jax.__version__, jaxlib.__version__, jax.devices()); print('ffi include', jax.ffi.include_dir())"
python3 -c "import nanobind, scikit_build_core; print('nanobind', nanobind.__version__, 'skbuild', scikit_build_core.__version__)"
python3 -m pip --version
INC="$(python3 -c 'import jax; print(jax.ffi.include_dir())')"
nvcc -O3 -std=c++17 -arch=sm_90 -shared -Xcompiler -fPIC -I"$INC" "$D/add_one.cu" -o /tmp/libaddone.so && echo "nvcc ok"
python3 - <<'PY'
import ctypes, jax, jax.numpy as jnp, numpy as np
jax.config.update("jax_enable_x64", True)
lib = ctypes.cdll.LoadLibrary("/tmp/libaddone.so")
jax.ffi.register_ffi_target("probe_add_one", jax.ffi.pycapsule(lib.AddOne), platform="CUDA")
x = jnp.arange(1000, dtype=jnp.float64)
y = jax.jit(lambda a: jax.ffi.ffi_call("probe_add_one", jax.ShapeDtypeStruct(a.shape, a.dtype))(a))(x)
print("ffi cuda ok:", bool(np.allclose(np.asarray(y), np.arange(1000) + 1.0)))
PY
} 2>&1 | tee "$OUT/probe.log"
