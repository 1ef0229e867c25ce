// The contact laws of one contact, shared by the fused pair and wall kernels (pairs.cc,
// walls.cc, pairs.cu): the same expressions as the XLA pass's contact.table and contact.tangential,
// with fewer square roots and divisions.
//
// Laws (thesis Sec. 3.4): normal 0 hertz (eq. 3.7/3.9), 1 linear (3.6); damping 0 none,
// 1 dashpot (3.11), 2 dashpot_e (3.11 with 3.13), 3 tsuji, 4 brilliantov (3.14/3.15);
// onset touch weights the jump by the step's share in contact (contact/table.py
// onset_weights); the viscous friction is eq. 3.17, the history spring eqs. 3.18-3.19.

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

// The Cundall-Strack spring capped by Coulomb (eqs. 3.18-3.19; contact/tangential.py
// history) of one contact in range, shared by the pair and wall kernels.  From the old
// spring z0 (3), the unit normal n, the tangential velocity v_t at the step (t), the
// velocity the increment is taken at (g: v_t, or that at the half step with onset
// "touch"), the cap mu |F_n|, the constants k_t, gamma_t, the overlap xi, the normal
// speed vn and the step's share in contact wt: the tangential force f (3), and the new
// spring written to z (3).
template <typename T>
JAXDEM_HD JAXDEM_INLINE void history_spring(const T* z0, T nx, T ny, T nz, T tx, T ty, T tz, T gx, T gy, T gz, T cap,
                                            T kt, T gt, T xi, T vn, T dt, T wt, int64_t touch, T* z, T* f) {
  const T zx0 = z0[0], zy0 = z0[1], zz0 = z0[2];
  // the old spring turned into the tangent plane, its length kept
  const T zn = zx0 * nx + zy0 * ny + zz0 * nz;
  const T px_ = zx0 - zn * nx, py_ = zy0 - zn * ny, pz_ = zz0 - zn * nz;
  const T l_old2 = zx0 * zx0 + zy0 * zy0 + zz0 * zz0;
  const T l_proj2 = px_ * px_ + py_ * py_ + pz_ * pz_;
  const T scale = l_proj2 > T(0) ? std::sqrt(l_old2) / std::sqrt(l_proj2) : T(1);
  T zx, zy, zz, trx, tr_y, trz;
  bool fresh = false;
  if (!touch) {
    zx = px_ * scale + gx * dt; zy = py_ * scale + gy * dt; zz = pz_ * scale + gz * dt;
    trx = -kt * zx - gt * tx; tr_y = -kt * zy - gt * ty; trz = -kt * zz - gt * tz;
  } else {  // the step in which the contact closes (contact.table.onset_weights)
    const T ap = std::max(-vn, T(0)) * dt;
    const T f_s = ap > T(0) ? std::min(std::max(xi / ap, T(0)), T(1)) : T(1);
    fresh = vn < T(0) && wt < T(1);
    const T inc = dt * f_s;
    zx = px_ * scale + gx * inc; zy = py_ * scale + gy * inc; zz = pz_ * scale + gz * inc;
    T fx_ = zx, fy_ = zy, fz_ = zz;
    if (fresh) { const T h = T(0.5) * dt * wt; fx_ = gx * h; fy_ = gy * h; fz_ = gz * h; }
    trx = -wt * (kt * fx_ + gt * tx); tr_y = -wt * (kt * fy_ + gt * ty); trz = -wt * (kt * fz_ + gt * tz);
  }
  const T f2 = trx * trx + tr_y * tr_y + trz * trz;
  const bool slip = f2 > T(0) && std::sqrt(f2) > cap;
  const T ratio = slip ? cap / std::sqrt(f2) : T(1);
  f[0] = trx * ratio; f[1] = tr_y * ratio; f[2] = trz * ratio;
  if (slip && !fresh) {  // the spring back onto the cone
    const T w_safe = (touch && wt > T(0)) ? wt : T(1);
    if (kt > T(0)) {
      zx = -(f[0] / w_safe + gt * tx) / kt; zy = -(f[1] / w_safe + gt * ty) / kt; zz = -(f[2] / w_safe + gt * tz) / kt;
    } else {
      zx = zy = zz = T(0);
    }
  }
  z[0] = zx; z[1] = zy; z[2] = zz;
}

// The worst overlap of a copy, as guard.worst: the largest rel, the lowest grain index on
// ties; ``gi`` the slot's grain within its copy (pair and wall kernels).
template <typename T>
JAXDEM_HD inline bool worse(T rel, int32_t gi, T best, int32_t who) {
  return rel > best || (rel == best && gi < who);
}

}  // namespace jaxdem
