// The walls' contact pass (planes, rectangles, convex polygons) as XLA FFI kernels for
// CUDA: the same slot as the CPU kernel's (wall_slot.h), one thread a slot of every copy,
// its force and torque added onto the grain and its force onto the wall atomically; then
// one block a copy finds the copy's worst overlap (the largest, the lowest grain index on
// ties, as the CPU kernel's scan).  The arguments, results and attributes are the CPU kernel's (walls.cc,
// kernels/wall_kernel.py), so one ffi_call serves both platforms.  The sums run in the
// order the atomics land: a GPU run agrees with the CPU kernel to round-off, not bit for
// bit.

#include <cuda_runtime.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>

#include "contact_laws.h"
#include "wall_slot.h"
#include "worst_block.cuh"
#include "xla/ffi/api/ffi.h"
#include "wall_ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxdem;

template <typename T>
__global__ void WallSlots(WallCopy<T> c0, WallLaws L, int64_t B, T* F, T* Tq, T* fw, T* rel, int32_t* who) {
  const int64_t k = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (k >= B * c0.S) return;
  const int64_t b = k / c0.S, c = k - b * c0.S;
  const bool spring = L.tangential == 2;
  const WallCopy<T> in = copy_at(c0, b, spring, spring && L.touch);
  int64_t a = 0;  // the slot's wall: the walls are a handful
  while (c >= in.st[a + 1]) ++a;
  const WallOut<T> o = wall_slot(in, L, a, c);
  rel[k] = o.rel;
  who[k] = o.grain;
  if (!o.hit) return;
  const int64_t N = in.N, i = o.grain;
  T* Fb = F + b * 3 * N;
  T* Tb = Tq + b * 3 * N;
  atomicAdd(Fb + i, o.fx); atomicAdd(Fb + N + i, o.fy); atomicAdd(Fb + 2 * N + i, o.fz);
  if (L.tangential != 0) { atomicAdd(Tb + i, o.tx); atomicAdd(Tb + N + i, o.ty); atomicAdd(Tb + 2 * N + i, o.tz); }
  T* fa = fw + (b * in.W + a) * 3;
  atomicAdd(fa, -o.fx); atomicAdd(fa + 1, -o.fy); atomicAdd(fa + 2, -o.fz);
}

// One block per copy b: the copy's largest rel and, among its slots with that rel, the
// lowest grain index (the CPU kernel's sequential scan gives the same pair).
template <typename T>
__global__ void WallWorst(const T* rel, const int32_t* grain, int64_t S, T* top, int32_t* pick) {
  const int64_t b = blockIdx.x;
  T best = -std::numeric_limits<T>::infinity();
  int32_t who = std::numeric_limits<int32_t>::max();
  for (int64_t c = b * S + threadIdx.x; c < (b + 1) * S; c += blockDim.x)
    if (worse(rel[c], grain[c], best, who)) { best = rel[c]; who = grain[c]; }
  block_worst(best, who, top + b, pick + b);
}

template <typename T, ffi::DataType DT>
ffi::Error WallPassCuda(cudaStream_t stream, ffi::ScratchAllocator scratch, ffi::Buffer<DT> pos, ffi::Buffer<DT> vel,
                        ffi::Buffer<DT> omega, ffi::Buffer<DT> radius, ffi::Buffer<DT> mass,
                        ffi::Buffer<ffi::PRED> active, ffi::Buffer<ffi::S32> material, ffi::Buffer<ffi::U32> slot_grain,
                        ffi::Buffer<ffi::S32> start, ffi::Buffer<DT> geo, ffi::Buffer<ffi::S32> wall_material,
                        ffi::Buffer<DT> table, ffi::Buffer<DT> dt_, ffi::Buffer<DT> hist,
                        ffi::Buffer<ffi::S32> hist_wall, ffi::Buffer<DT> vel_half, ffi::Buffer<DT> omega_half,
                        ffi::ResultBuffer<DT> force, ffi::ResultBuffer<DT> torque, ffi::ResultBuffer<DT> on_wall,
                        ffi::ResultBuffer<DT> top, ffi::ResultBuffer<ffi::S32> pick, ffi::ResultBuffer<DT> hist_out,
                        int64_t normal, int64_t damping, int64_t tangential, int64_t touch, int64_t clamp,
                        int64_t virtual_grain, int64_t lever_radius, int64_t n_materials) {
  const WallLaws L{normal, damping, tangential, touch, clamp, virtual_grain, lever_radius};
  int64_t B;
  const WallCopy<T> c0 = wall_inputs<T, DT>(pos, vel, omega, radius, mass, active, material, slot_grain, start, geo,
                                            wall_material, table, dt_, hist, hist_wall, vel_half, omega_half, on_wall,
                                            hist_out, L, n_materials, B);
  if (B == 0) return ffi::Error::InvalidArgument("jaxdem wall kernel: inconsistent shapes");
  const int64_t N = c0.N, W = c0.W, S = c0.S;
  T* F = force->typed_data();
  T* Tq = torque->typed_data();
  T* fw = on_wall->typed_data();
  cudaMemsetAsync(F, 0, sizeof(T) * B * 3 * N, stream);
  cudaMemsetAsync(Tq, 0, sizeof(T) * B * 3 * N, stream);
  cudaMemsetAsync(fw, 0, sizeof(T) * B * W * 3, stream);
  if (tangential == 2) cudaMemsetAsync(c0.Z, 0, sizeof(T) * B * W * N * 3, stream);  // off the wall: spring reset
  const int64_t total = B * S;
  auto rel = scratch.Allocate(sizeof(T) * std::max<int64_t>(total, 1));
  auto grain = scratch.Allocate(sizeof(int32_t) * std::max<int64_t>(total, 1));
  if (!rel.has_value() || !grain.has_value())
    return ffi::Error::Internal("jaxdem wall kernel: no scratch memory for the overlaps");
  T* r = static_cast<T*>(rel.value());
  int32_t* g = static_cast<int32_t*>(grain.value());
  if (total > 0)
    WallSlots<T><<<(total + kThreads - 1) / kThreads, kThreads, 0, stream>>>(c0, L, B, F, Tq, fw, r, g);
  WallWorst<T><<<B, kThreads, 0, stream>>>(r, g, S, top->typed_data(), pick->typed_data());
  const cudaError_t e = cudaGetLastError();
  if (e != cudaSuccess) return ffi::Error::Internal(std::string("jaxdem wall kernel: ") + cudaGetErrorString(e));
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_WALL_BIND_CUDA(DT) \
  ffi::Ffi::Bind().Ctx<ffi::PlatformStream<cudaStream_t>>().Ctx<ffi::ScratchAllocator>() JAXDEM_WALL_SIGNATURE(DT)

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemWallPassCudaF64, (WallPassCuda<double, ffi::F64>), JAXDEM_WALL_BIND_CUDA(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemWallPassCudaF32, (WallPassCuda<float, ffi::F32>), JAXDEM_WALL_BIND_CUDA(ffi::F32));
