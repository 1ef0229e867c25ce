// The contact laws of one contact, shared by the fused pair and wall kernels (pairs.cc,
// walls.cc, pairs.cu): the same expressions as the XLA pass's contact.table and contact.tangential,
// with fewer square roots and divisions.
//
// Laws (thesis Sec. 3.4): normal 0 hertz (eq. 3.7/3.9), 1 linear (3.6); damping 0 none,
// 1 dashpot (3.11), 2 dashpot_e (3.11 with 3.13), 3 tsuji, 4 brilliantov (3.14/3.15);
// onset touch weights the jump by the step's share in contact (contact/table.py
// onset_weights); the viscous friction is eq. 3.17.

#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

// Host and device: the CPU kernels (g++) and the CUDA ones (nvcc, kernels/*.cu) share
// these functions; under nvcc, std::min, std::max (constexpr) need --expt-relaxed-constexpr,
// and std::sqrt, std::abs are CUDA's device overloads.
#ifdef __CUDACC__
#define JAXDEM_HD __host__ __device__
#define JAXDEM_INLINE __forceinline__
#else
#define JAXDEM_HD
#define JAXDEM_INLINE __attribute__((always_inline)) inline
#endif

namespace jaxdem {

// columns of the constants table (B, M, M, NCOL): kernels/laws.py TABLE_COLUMNS
enum Col { K4_3 = 0, K_N, GAMMA_N, GAMMA_T, MU, BETA, ALPHA, A_VISC, K_T, NCOL };

constexpr double kOnsetSpeed = 20.0;  // contact/table.py ONSET_SPEED

template <typename T>
JAXDEM_HD inline T sqrt_pos(T x) { return x > T(0) ? std::sqrt(x) : T(0); }

// The normal force along n and the step's share in contact wt (1 unless onset "touch").
// ``k``: the pair's row of the table; ``k43``: its Hertz constant (a wall's virtual grain
// takes the grain's own elasticity, so it may come from another row).
template <typename T>
JAXDEM_HD inline T normal_force(const T* k, T k43, T sqrt_R_eff, T m, T xi, T vn, T dt, int64_t normal, int64_t damping,
                      int64_t touch, int64_t clamp, T& wt) {
  const T xp = std::max(xi, T(0));
  T K = T(0);
  if (normal == 0 || damping == 3 || damping == 4) K = sqrt_R_eff * k43;
  const T fel = normal == 0 ? K * xp * sqrt_pos(xp) : k[K_N] * xp;
  T fd = T(0);
  if (damping == 1) {
    fd = -k[GAMMA_N] * m * vn;
  } else if (damping == 2) {
    const T g = T(2) * k[BETA] * std::sqrt(k[K_N] / m);
    fd = -g * m * vn;
  } else if (damping == 3) {
    const T eta = k[ALPHA] * std::sqrt(T(2) * m * K) * std::sqrt(sqrt_pos(xp));
    fd = -eta * vn;
  } else if (damping == 4) {
    fd = -K * k[A_VISC] * sqrt_pos(xp) * vn;
  }
  wt = T(1);
  if (touch) {  // w = clip(xi / (|vn| dt) + 1/2, 0, 1): 1 once xi >= |vn| dt / 2
    const T a = std::abs(vn) * dt;
    if (xi < T(0.5) * a) wt = std::min(std::max(xi / std::max(a, T(1e-30)) + T(0.5), T(0)), T(1));
  }
  T fn = touch ? fel + wt * fd : fel + fd;
  if (clamp) fn = std::max(fn, T(0));
  return fn;
}

// Viscous friction capped by Coulomb (eq. 3.17): f_t = -min(cap / |v_t|, g_t) v_t; |v_t|
// is needed only when the cap binds.
template <typename T>
JAXDEM_HD inline void viscous(T tx, T ty, T tz, T cap, T g_t, T& fx, T& fy, T& fz) {
  const T sq = tx * tx + ty * ty + tz * tz;
  const T coef = cap * cap >= g_t * g_t * sq ? g_t : cap / std::sqrt(sq);
  fx = -coef * tx; fy = -coef * ty; fz = -coef * tz;
}

}  // namespace jaxdem
