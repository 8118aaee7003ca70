// Device-toolchain probe: the smallest CUDA XLA FFI handler (adds 1.0 to a
// float64 buffer).  Built and run by benchmarks/probe/probe.sh on the device
// to check nvcc + jax.ffi headers + registration before the engine's kernel.
#include <cuda_runtime.h>
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

__global__ void add_one_kernel(const double* x, double* y, long n) {
  long i = blockIdx.x * (long)blockDim.x + threadIdx.x;
  if (i < n) y[i] = x[i] + 1.0;
}

static ffi::Error AddOneImpl(cudaStream_t stream, ffi::Buffer<ffi::F64> x,
                             ffi::ResultBuffer<ffi::F64> y) {
  long n = (long)x.element_count();
  add_one_kernel<<<(n + 255) / 256, 256, 0, stream>>>(x.typed_data(), y->typed_data(), n);
  cudaError_t e = cudaGetLastError();
  if (e != cudaSuccess) return ffi::Error::Internal(cudaGetErrorString(e));
  return ffi::Error::Success();
}

XLA_FFI_DEFINE_HANDLER_SYMBOL(AddOne, AddOneImpl,
                              ffi::Ffi::Bind()
                                  .Ctx<ffi::PlatformStream<cudaStream_t>>()
                                  .Arg<ffi::Buffer<ffi::F64>>()
                                  .Ret<ffi::Buffer<ffi::F64>>());
