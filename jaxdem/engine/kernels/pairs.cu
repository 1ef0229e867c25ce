// The grain-grain contact pass as XLA FFI kernels for CUDA: the same slot as the CPU
// kernel's (pair_slot.h), one thread a slot of the half list, its force and torques added
// onto both grains atomically; then one block a copy finds the copy's worst overlap (the
// largest, the lowest grain index on ties, as the CPU kernel's scan).  The arguments,
// results and attributes are the CPU kernel's (pairs.cc, kernels/pair_kernel.py), so one
// ffi_call serves both platforms.  The sum of a grain's forces runs in the order the
// atomics land: a GPU run agrees with the CPU kernel to round-off, not bit for bit.

#include <cuda_runtime.h>

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>

#include "contact_laws.h"
#include "pair_slot.h"
#include "worst_block.cuh"
#include "xla/ffi/api/ffi.h"
#include "pair_ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxdem;

template <typename T>
__global__ void Slots(PairInputs<T> in, const T* tab, const T* dts, int64_t N, int64_t C, int64_t Cb, T* F, T* Tq,
                      T* rel) {
  const int64_t c = int64_t(blockIdx.x) * blockDim.x + threadIdx.x;
  if (c >= C) return;
  const int64_t b = c / Cb;
  const T dt = dts[b];
  const T onset_cut = T(-0.5 * kOnsetSpeed) * dt;
  Gap<T> g;
  if (!in_range(in, onset_cut, c, g)) {
    rel[c] = T(0);
    return;
  }
  const SlotOut<T> o = pair_slot(in, tab + b * in.M * in.M * NCOL, dt, onset_cut, c, g);
  rel[c] = o.rel;
  if (!o.hit) return;
  const uint32_t i = g.i, j = g.j;
  if (in.tangential != 0) {
    const T ri = in.Ri[c], rj = in.Rj[c];
    atomicAdd(Tq + i, -ri * o.qx); atomicAdd(Tq + N + i, -ri * o.qy); atomicAdd(Tq + 2 * N + i, -ri * o.qz);
    atomicAdd(Tq + j, -rj * o.qx); atomicAdd(Tq + N + j, -rj * o.qy); atomicAdd(Tq + 2 * N + j, -rj * o.qz);
  }
  atomicAdd(F + i, o.fx); atomicAdd(F + N + i, o.fy); atomicAdd(F + 2 * N + i, o.fz);
  atomicAdd(F + j, -o.fx); atomicAdd(F + N + j, -o.fy); atomicAdd(F + 2 * N + j, -o.fz);
}

// One block per copy b: the copy's largest rel and, among its slots with that rel, the
// lowest grain index (the CPU kernel's sequential scan gives the same pair).
template <typename T>
__global__ void Worst(const T* rel, const uint32_t* I, int64_t N, int64_t B, int64_t Cb, T* top, int32_t* pick) {
  const int64_t b = blockIdx.x;
  T best = -std::numeric_limits<T>::infinity();
  int32_t who = std::numeric_limits<int32_t>::max();
  for (int64_t c = b * Cb + threadIdx.x; c < (b + 1) * Cb; c += blockDim.x) {
    const int32_t gi = int32_t(I[c]) - int32_t(b * (N / B));
    if (worse(rel[c], gi, best, who)) { best = rel[c]; who = gi; }
  }
  block_worst(best, who, top + b, pick + b);
}

template <typename T, ffi::DataType DT>
ffi::Error PairPassCuda(cudaStream_t stream, ffi::ScratchAllocator scratch, ffi::Buffer<DT> pos, ffi::Buffer<DT> vel,
                        ffi::Buffer<DT> omega, ffi::Buffer<ffi::PRED> active, ffi::Buffer<ffi::S32> material,
                        ffi::Buffer<ffi::S32> body, ffi::Buffer<ffi::U32> pi, ffi::Buffer<ffi::U32> pj,
                        ffi::Buffer<DT> Ri_, ffi::Buffer<DT> Rj_, ffi::Buffer<DT> sigma_,
                        ffi::Buffer<DT> sqrt_R_eff_, ffi::Buffer<DT> m_eff_, ffi::Buffer<DT> table,
                        ffi::Buffer<DT> dt_, ffi::Buffer<DT> hist, ffi::Buffer<DT> vel_half,
                        ffi::Buffer<DT> omega_half, ffi::ResultBuffer<DT> force, ffi::ResultBuffer<DT> torque,
                        ffi::ResultBuffer<DT> top, ffi::ResultBuffer<ffi::S32> pick,
                        ffi::ResultBuffer<DT> hist_out, int64_t normal,
                        int64_t damping, int64_t tangential, int64_t touch, int64_t clamp,
                        int64_t has_body, int64_t n_copies, int64_t n_materials) {
  const int64_t N = pos.dimensions()[1];
  const int64_t C = pi.element_count();
  const int64_t B = n_copies, M = n_materials;
  if (!pair_shapes_ok(N, C, B, M, dt_.element_count(), table.element_count(), hist.element_count(),
                      hist_out->element_count(), vel_half.element_count(), omega_half.element_count(), tangential, touch))
    return ffi::Error::InvalidArgument("jaxdem pair kernel: inconsistent batch or table shape");
  const int64_t Cb = C / B;
  const T* p = pos.typed_data();
  const T* v = vel.typed_data();
  const T* w = omega.typed_data();
  const T* hv = vel_half.typed_data();
  const T* hw = omega_half.typed_data();
  T* F = force->typed_data();
  T* Tq = torque->typed_data();
  T* Z = hist_out->typed_data();
  cudaMemsetAsync(F, 0, sizeof(T) * 3 * N, stream);
  cudaMemsetAsync(Tq, 0, sizeof(T) * 3 * N, stream);
  if (tangential == 2) cudaMemsetAsync(Z, 0, sizeof(T) * 3 * C, stream);  // a slot out of contact: its spring reset
  auto rel = scratch.Allocate(sizeof(T) * std::max<int64_t>(C, 1));
  if (!rel.has_value()) return ffi::Error::Internal("jaxdem pair kernel: no scratch memory for the overlaps");
  T* r = static_cast<T*>(rel.value());
  PairInputs<T> in{p, p + N, p + 2 * N, v, v + N, v + 2 * N, w, w + N, w + 2 * N, active.typed_data(),
                   material.typed_data(), body.typed_data(), pi.typed_data(), pj.typed_data(), Ri_.typed_data(),
                   Rj_.typed_data(), sigma_.typed_data(), sqrt_R_eff_.typed_data(), m_eff_.typed_data(),
                   hist.typed_data(), Z, hv, hv + N, hv + 2 * N, hw, hw + N, hw + 2 * N, M,
                   normal, damping, tangential, touch, clamp, has_body};
  if (C > 0)
    Slots<T><<<(C + kThreads - 1) / kThreads, kThreads, 0, stream>>>(in, table.typed_data(), dt_.typed_data(), N, C, Cb,
                                                                     F, Tq, r);
  Worst<T><<<B, kThreads, 0, stream>>>(r, pi.typed_data(), N, B, Cb, top->typed_data(), pick->typed_data());
  const cudaError_t e = cudaGetLastError();
  if (e != cudaSuccess) return ffi::Error::Internal(std::string("jaxdem pair kernel: ") + cudaGetErrorString(e));
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_PAIR_BIND_CUDA(DT) \
  ffi::Ffi::Bind().Ctx<ffi::PlatformStream<cudaStream_t>>().Ctx<ffi::ScratchAllocator>() JAXDEM_PAIR_SIGNATURE(DT)

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassCudaF64, (PairPassCuda<double, ffi::F64>), JAXDEM_PAIR_BIND_CUDA(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassCudaF32, (PairPassCuda<float, ffi::F32>), JAXDEM_PAIR_BIND_CUDA(ffi::F32));
