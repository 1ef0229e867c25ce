// One slot of the half list: the contact of grains (i, j) = (I[c], J[c]), shared by the
// CPU pair kernel (pairs.cc, one loop over the slots) and the CUDA one (pairs.cu, one
// thread a slot).  Each returns the pair's force on i (minus that on j), the torque lever
// q (the torques are -R_i q on i and -R_j q on j), whether the slot is in contact and its
// overlap over the smaller diameter; the slot's history spring, which no other slot
// touches, is written in place.  The expressions are the XLA pass's (pairs.cc's header).

#pragma once

#include <cstdint>

#include "contact_laws.h"

namespace jaxdem {

// The pass's inputs (component-first (3, N) vectors split into their rows), as pointers,
// with the laws chosen (kernels/laws.py codes).
template <typename T>
struct PairInputs {
  const T *px, *py, *pz, *vx, *vy, *vz, *wx, *wy, *wz;
  const bool* act;
  const int32_t* mat;
  const int32_t* bod;
  const uint32_t *I, *J;
  const T *Ri, *Rj, *sg, *sR, *me;
  const T* H;  // the history springs (C, 3), with tangential 2
  T* Z;        // their update (C, 3)
  const T *hvx, *hvy, *hvz, *hwx, *hwy, *hwz;  // the half-step velocities (onset touch, history)
  int64_t M;
  int64_t normal, damping, tangential, touch, clamp, has_body;
};

template <typename T>
struct SlotOut {
  T fx, fy, fz;  // the force on i; j gets minus it
  T qx, qy, qz;  // the torque lever (tangential != 0)
  T rel;         // xi / (2 min(R_i, R_j)) in contact, else 0
  bool hit;
};

// The range test alone, from r2 before any square root: whether slot c may be in contact
// (r < sigma, or with onset "touch" r < sigma - onset_cut, tested exactly in pair_slot),
// with the pair's separation.  The CPU loop runs it for every slot; most fail it.
template <typename T>
struct Gap {
  uint32_t i, j;
  T dx, dy, dz, r2;
};

template <typename T>
JAXDEM_HD JAXDEM_INLINE bool in_range(const PairInputs<T>& in, T onset_cut, int64_t c, Gap<T>& g) {
  g.i = in.I[c];
  g.j = in.J[c];
  const uint32_t i = g.i, j = g.j;
  g.dx = in.px[i] - in.px[j]; g.dy = in.py[i] - in.py[j]; g.dz = in.pz[i] - in.pz[j];
  const T r2 = g.dx * g.dx + g.dy * g.dy + g.dz * g.dz;
  g.r2 = r2;
  bool mask = in.act[i] && in.act[j] && r2 > T(0);
  if (in.has_body) mask = mask && in.bod[i] != in.bod[j];
  const T sigma = in.sg[c];
  // out of range by r2 alone, before the square root: r < sigma ("step"), or
  // xi > onset_cut, r < sigma - onset_cut ("touch", tested exactly in pair_slot)
  const T reach = in.touch ? sigma - onset_cut : sigma;
  return mask && r2 < (in.touch ? reach * reach * T(1.0 + 1e-12) : reach * reach);
}

// The contact of a slot in range (``g`` from in_range).  ``tb``: the copy's constants table
// (M, M, NCOL); ``dt`` and ``onset_cut`` its step and -ONSET_SPEED dt / 2.
template <typename T>
JAXDEM_HD JAXDEM_INLINE SlotOut<T> pair_slot(const PairInputs<T>& in, const T* tb, T dt, T onset_cut, int64_t c,
                                             const Gap<T>& g) {
  SlotOut<T> o{T(0), T(0), T(0), T(0), T(0), T(0), T(0), false};
  const uint32_t i = g.i, j = g.j;
  const T dx = g.dx, dy = g.dy, dz = g.dz, r2 = g.r2;
  const T sigma = in.sg[c];
  const int64_t touch = in.touch;
  const T r = std::sqrt(r2);
  const T inv_r = T(1) / r;
  const T nx = dx * inv_r, ny = dy * inv_r, nz = dz * inv_r;
  const T ux = in.vx[i] - in.vx[j], uy = in.vy[i] - in.vy[j], uz = in.vz[i] - in.vz[j];
  const T vn = ux * nx + uy * ny + uz * nz;
  const T xi = sigma - r;
  if (touch && !(xi > onset_cut)) return o;
  const T* k = tb + (int64_t(in.mat[i]) * in.M + in.mat[j]) * NCOL;
  T wt;  // the step's share in contact (onset "touch")
  const T fn = normal_force(k, k[K4_3], in.sR[c], in.me[c], xi, vn, dt, in.normal, in.damping, touch, in.clamp, wt);
  T fx = fn * nx, fy = fn * ny, fz = fn * nz;
  if (in.tangential != 0) {
    const T ri = in.Ri[c], rj = in.Rj[c];
    const T inv_s = T(1) / sigma;
    // v_t = v_ij - vn n - w_avg x r_ij, w_avg = (R_i w_i + R_j w_j) / sigma (eq. 3.16)
    const T ax = (ri * in.wx[i] + rj * in.wx[j]) * inv_s;
    const T ay = (ri * in.wy[i] + rj * in.wy[j]) * inv_s;
    const T az = (ri * in.wz[i] + rj * in.wz[j]) * inv_s;
    const T tx = ux - vn * nx - (ay * dz - az * dy);
    const T ty = uy - vn * ny - (az * dx - ax * dz);
    const T tz = uz - vn * nz - (ax * dy - ay * dx);
    const T cap = std::abs(fn) * k[MU];
    T ftx, fty, ftz;
    if (in.tangential == 1) {  // viscous, capped by Coulomb (eq. 3.17)
      viscous(tx, ty, tz, cap, touch ? wt * k[GAMMA_T] : k[GAMMA_T], ftx, fty, ftz);
    } else {  // Cundall-Strack spring capped by Coulomb (eqs. 3.18-3.19; tangential.history)
      // the increment's velocity: v_t at the half step with onset "touch", else v_t
      T gx = tx, gy = ty, gz = tz;
      if (touch) {
        const T hx = in.hvx[i] - in.hvx[j], hy = in.hvy[i] - in.hvy[j], hz = in.hvz[i] - in.hvz[j];
        const T hn = hx * nx + hy * ny + hz * nz;
        const T bx = (ri * in.hwx[i] + rj * in.hwx[j]) * inv_s;
        const T by = (ri * in.hwy[i] + rj * in.hwy[j]) * inv_s;
        const T bz = (ri * in.hwz[i] + rj * in.hwz[j]) * inv_s;
        gx = hx - hn * nx - (by * dz - bz * dy);
        gy = hy - hn * ny - (bz * dx - bx * dz);
        gz = hz - hn * nz - (bx * dy - by * dx);
      }
      T ft[3];
      history_spring(in.H + 3 * c, nx, ny, nz, tx, ty, tz, gx, gy, gz, cap, k[K_T], k[GAMMA_T], xi, vn, dt, wt, touch,
                     in.Z + 3 * c, ft);
      ftx = ft[0]; fty = ft[1]; ftz = ft[2];
    }
    fx += ftx; fy += fty; fz += ftz;
    // the torques are -R (r_ij x F_t) / sigma on both grains
    o.qx = (dy * ftz - dz * fty) * inv_s;
    o.qy = (dz * ftx - dx * ftz) * inv_s;
    o.qz = (dx * fty - dy * ftx) * inv_s;
  }
  o.fx = fx; o.fy = fy; o.fz = fz;
  o.rel = xi / (T(2) * std::min(in.Ri[c], in.Rj[c]));
  o.hit = true;
  return o;
}

// The pass's shapes (element counts) agree: B copies of C / B slots each, a table row per
// copy, the springs with the history law and the half-step velocities with onset touch.
inline bool pair_shapes_ok(int64_t N, int64_t C, int64_t B, int64_t M, int64_t n_dt, int64_t n_table, int64_t n_hist,
                           int64_t n_hist_out, int64_t n_vel_half, int64_t n_omega_half, int64_t tangential,
                           int64_t touch) {
  return B >= 1 && C % B == 0 && n_dt == B && n_table == B * M * M * NCOL &&
         !(tangential == 2 && (n_hist != 3 * C || n_hist_out != 3 * C)) &&
         !(tangential == 2 && touch && (n_vel_half != 3 * N || n_omega_half != 3 * N));
}

}  // namespace jaxdem
