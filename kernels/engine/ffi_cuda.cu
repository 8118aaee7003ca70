// XLA FFI CUDA handlers of the engine's solver: the same row functors as the
// CPU handler (handler.hpp), one thread per grasp.
//
// A persistent grid: as many threads as the GPU keeps resident (capped by
// the workspace budget and the batch), each owning one slot of the
// workspace, pulling grasps from an atomic counter until the batch is done.
// The workspace is a structure of arrays across slots (element j of slot t
// at j * slots + t, so a warp's loads of the same element coalesce) or, with
// kGpuLayout = 1, one contiguous block per slot (better when a warp's
// threads touch different facets, as hull growth does); both are measured
// (benchmarks/bench_engine_gpu.py --layouts).  Long grasps therefore never hold short
// ones, and the workspace is slots x Workspace::bytes whatever the batch.
//
// The call's parameter arrays live on the device; they are copied to the
// host (a few dozen bytes, one stream sync) because the launch needs the
// buffer sizes.  Scratch comes from XLA's allocator (ffi::ScratchAllocator),
// so the solver shares the memory JAX has reserved.
#include <cuda_runtime.h>

#include <algorithm>
#include <cstdint>
#include <string>

#include "ffi_common.hpp"

namespace ffi = xla::ffi;
using namespace gqeng;

namespace {

constexpr int kBlock = 128;

template <class Rows>
__global__ void __launch_bounds__(kBlock) solve_rows(Rows rows, char* scratch, int64_t slots,
                                                     int64_t per, int contiguous,
                                                     unsigned long long* counter, int64_t B) {
  const int64_t slot = (int64_t)blockIdx.x * blockDim.x + threadIdx.x;
  if (slot >= slots) return;
  Workspace ws;
  if (contiguous)
    ws.bind(scratch + slot * per, rows.sz, 1, 0);
  else
    ws.bind(scratch, rows.sz, slots, slot);
  for (;;) {
    const int64_t g = (int64_t)atomicAdd(counter, 1ULL);
    if (g >= B) break;
    rows(g, ws);
  }
}

ffi::Error cuda_error(cudaError_t e, const char* what) {
  return ffi::Error::Internal(std::string("gqjax engine (CUDA): ") + what + ": " +
                              cudaGetErrorString(e));
}

// Resident threads of `kernel` on the current device.
template <class Kernel>
int64_t resident_threads(Kernel kernel) {
  int dev = 0, sms = 0, per_sm = 0;
  cudaGetDevice(&dev);
  cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, dev);
  cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, kernel, kBlock, 0);
  return (int64_t)std::max(per_sm, 1) * std::max(sms, 1) * kBlock;
}

struct CudaRunner {
  cudaStream_t stream;
  ffi::ScratchAllocator* scratch;
  int64_t budget_bytes;
  int contiguous;

  template <class Rows>
  ffi::Error operator()(int64_t B, const Rows& rows) const {
    if (B <= 0) return ffi::Error::Success();
    auto kernel = solve_rows<Rows>;
    // Rounded so that each contiguous block keeps the doubles aligned.
    const int64_t per = (Workspace::bytes(rows.sz) + 255) & ~int64_t(255);
    int64_t slots = std::min(resident_threads(kernel), budget_bytes / per);
    slots = std::min(slots, (B + kBlock - 1) / kBlock * kBlock);
    if (slots < 1)
      return ffi::Error(ffi::ErrorCode::kResourceExhausted,
                        "gqjax engine (CUDA): one grasp's workspace (" + std::to_string(per) +
                            " bytes) exceeds the scratch budget; raise gqjax.defaults."
                            "FFI_GPU_SCRATCH_MIB or lower the buffer sizes");
    auto mem = scratch->Allocate((size_t)(slots * per + 256), 256);
    if (!mem.has_value())
      return ffi::Error(ffi::ErrorCode::kResourceExhausted,
                        "gqjax engine (CUDA): cannot allocate " +
                            std::to_string(slots * per >> 20) + " MiB of solver workspace");
    auto* counter = static_cast<unsigned long long*>(*mem);
    char* base = static_cast<char*>(*mem) + 256;
    if (auto e = cudaMemsetAsync(counter, 0, sizeof(unsigned long long), stream))
      return cuda_error(e, "memset");
    const int64_t grid = (slots + kBlock - 1) / kBlock;
    kernel<<<(unsigned)grid, kBlock, 0, stream>>>(rows, base, slots, per, contiguous, counter, B);
    if (auto e = cudaGetLastError()) return cuda_error(e, "launch");
    return ffi::Error::Success();
  }
};

// Host copies of the call's parameter arrays.
struct HostParams {
  float f[kNumF];
  int32_t i[kNumI];
};

ffi::Error host_params(cudaStream_t stream, const FBuf& fp, const IBuf& ip, HostParams* h) {
  if (auto e = check_params(fp, ip); e.failure()) return e;
  cudaMemcpyAsync(h->f, fp.typed_data(), sizeof(h->f), cudaMemcpyDeviceToHost, stream);
  cudaMemcpyAsync(h->i, ip.typed_data(), sizeof(h->i), cudaMemcpyDeviceToHost, stream);
  if (auto e = cudaStreamSynchronize(stream)) return cuda_error(e, "parameter copy");
  return ffi::Error::Success();
}

int64_t budget(const HostParams& h) {
  return (int64_t)std::max<int32_t>(h.i[kScratchMiB], 1) << 20;
}

ffi::Error ContactsImpl(cudaStream_t stream, ffi::ScratchAllocator scratch, ffi::AnyBuffer basis,
                        ffi::AnyBuffer rim, Mask mask, ffi::AnyBuffer task, FBuf fp, IBuf ip,
                        Out lo, Out hi, Out dir, Out wts, Out ts, IOut st, IOut it, IOut dg,
                        Out labels) {
  HostParams h;
  if (auto e = host_params(stream, fp, ip, &h); e.failure()) return e;
  CudaRunner run{stream, &scratch, budget(h), h.i[kGpuLayout]};
  Rets r{lo, hi, dir, wts, ts, st, it, dg};
  return contacts_call(run, h.f, h.i, basis, rim, mask, task, r, labels);
}

template <bool kMinkowski>
ffi::Error SetsImpl(cudaStream_t stream, ffi::ScratchAllocator scratch, ffi::AnyBuffer pts,
                    Mask mask, ffi::AnyBuffer task, FBuf fp, IBuf ip, Out lo, Out hi, Out dir,
                    Out wts, Out ts, IOut st, IOut it, IOut dg, IOut labels) {
  HostParams h;
  if (auto e = host_params(stream, fp, ip, &h); e.failure()) return e;
  CudaRunner run{stream, &scratch, budget(h), h.i[kGpuLayout]};
  Rets r{lo, hi, dir, wts, ts, st, it, dg};
  return sets_call<kMinkowski>(run, h.f, h.i, pts, mask, task, r, labels);
}

}  // namespace

#define GQ_CUDA_CTX \
  .Ctx<ffi::PlatformStream<cudaStream_t>>().Ctx<ffi::ScratchAllocator>()

XLA_FFI_DEFINE_HANDLER_SYMBOL(GqContactsCuda, ContactsImpl, GQ_CONTACTS_BINDING(GQ_CUDA_CTX));
XLA_FFI_DEFINE_HANDLER_SYMBOL(GqPointsCuda, SetsImpl<false>, GQ_SETS_BINDING(GQ_CUDA_CTX));
XLA_FFI_DEFINE_HANDLER_SYMBOL(GqMinkowskiCuda, SetsImpl<true>, GQ_SETS_BINDING(GQ_CUDA_CTX));
