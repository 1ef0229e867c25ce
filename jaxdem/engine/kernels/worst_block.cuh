// The worst overlap of one copy over a CUDA block (pairs.cu, walls.cu): each thread's own
// best (rel, grain) reduced in shared memory to the largest rel, the lowest grain index on
// ties (contact_laws.h worse, as the CPU kernels' sequential scans), written by thread 0.
// Launch with kThreads threads a block.

#pragma once

#include <cstdint>

#include "contact_laws.h"

namespace jaxdem {

constexpr int kThreads = 256;

template <typename T>
__device__ inline void block_worst(T best, int32_t who, T* top, int32_t* pick) {
  __shared__ T best_s[kThreads];
  __shared__ int32_t who_s[kThreads];
  best_s[threadIdx.x] = best;
  who_s[threadIdx.x] = who;
  __syncthreads();
  for (int s = blockDim.x / 2; s > 0; s >>= 1) {
    if (threadIdx.x < s && worse(best_s[threadIdx.x + s], who_s[threadIdx.x + s], best_s[threadIdx.x], who_s[threadIdx.x])) {
      best_s[threadIdx.x] = best_s[threadIdx.x + s];
      who_s[threadIdx.x] = who_s[threadIdx.x + s];
    }
    __syncthreads();
  }
  if (threadIdx.x == 0) { *top = best_s[0]; *pick = who_s[0]; }
}

}  // namespace jaxdem
