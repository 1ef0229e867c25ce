// The grain-grain contact pass as one XLA FFI kernel (CPU): the same physics as
// jaxdem/engine/pairs.py (_pair_forces) for the laws in kernels/laws.py, in one loop over
// the half list that gathers, evaluates and scatters each contact, where XLA:CPU runs the
// pass as some tens of kernels that each write their (C,) intermediates to memory.
//
// Layout as the XLA pass: vectors component-first (3, N); the half list (C,) with
// padding clamped to a real grain (its mask is false through r2 = 0).  A batch is one
// flattened list of B copies of C/B slots each; slot c reads copy c / (C/B)'s row of the
// constants table and its dt.  The expressions follow the XLA pass's, with fewer square
// roots and divisions (their units bound the loop): the range tested on r2, reciprocals of
// r and sigma, the Hertz prefactor's constant from the table, the onset share and |v_t|
// computed only where they can differ from 1 and from the viscous branch.  The two agree
// to round-off (the tests hold them to 1e-12 relative in float64).
//
// The laws are contact_laws.h's (thesis Sec. 3.4); the tangential history law (3.18-3.19,
// Cundall-Strack) is here.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "contact_laws.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxdem;

template <typename T, ffi::DataType DT>
ffi::Error PairPass(ffi::Buffer<DT> pos, ffi::Buffer<DT> vel, ffi::Buffer<DT> omega,
                    ffi::Buffer<ffi::PRED> active, ffi::Buffer<ffi::S32> material,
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
  if (B < 1 || C % B != 0 || dt_.element_count() != B ||
      table.element_count() != B * M * M * NCOL ||
      (tangential == 2 && (hist.element_count() != 3 * C || hist_out->element_count() != 3 * C)) ||
      (tangential == 2 && touch && (vel_half.element_count() != 3 * N || omega_half.element_count() != 3 * N)))
    return ffi::Error::InvalidArgument("jaxdem pair kernel: inconsistent batch or table shape");
  const int64_t Cb = C / B;
  const T* p = pos.typed_data();
  const T* v = vel.typed_data();
  const T* w = omega.typed_data();
  const bool* act = active.typed_data();
  const int32_t* mat = material.typed_data();
  const int32_t* bod = body.typed_data();
  const uint32_t* I = pi.typed_data();
  const uint32_t* J = pj.typed_data();
  const T *Ri = Ri_.typed_data(), *Rj = Rj_.typed_data(), *sg = sigma_.typed_data();
  const T *sR = sqrt_R_eff_.typed_data(), *me = m_eff_.typed_data();
  const T* tab = table.typed_data();
  const T* dts = dt_.typed_data();
  T* F = force->typed_data();
  T* Tq = torque->typed_data();
  T* tp = top->typed_data();
  int32_t* pk = pick->typed_data();
  std::fill(F, F + 3 * N, T(0));
  std::fill(Tq, Tq + 3 * N, T(0));
  const T* H = hist.typed_data();  // the history springs (C, 3), with tangential 2
  T* Z = hist_out->typed_data();
  if (tangential == 2) std::fill(Z, Z + 3 * C, T(0));  // a slot out of contact: its spring reset
  const T* hv = vel_half.typed_data();
  const T* hw = omega_half.typed_data();
  const T* hvx = hv; const T* hvy = hv + N; const T* hvz = hv + 2 * N;
  const T* hwx = hw; const T* hwy = hw + N; const T* hwz = hw + 2 * N;
  const T* px = p; const T* py = p + N; const T* pz = p + 2 * N;
  const T* vx = v; const T* vy = v + N; const T* vz = v + 2 * N;
  const T* wx = w; const T* wy = w + N; const T* wz = w + 2 * N;
  for (int64_t b = 0; b < B; ++b) {
    const T dt = dts[b];
    const T onset_cut = T(-0.5 * kOnsetSpeed) * dt;
    const T* tb = tab + b * M * M * NCOL;
    T best = -std::numeric_limits<T>::infinity();
    int32_t who = std::numeric_limits<int32_t>::max();
    for (int64_t c = b * Cb; c < (b + 1) * Cb; ++c) {
      const uint32_t i = I[c], j = J[c];
      const T dx = px[i] - px[j], dy = py[i] - py[j], dz = pz[i] - pz[j];
      const T r2 = dx * dx + dy * dy + dz * dz;
      bool mask = act[i] && act[j] && r2 > T(0);
      if (has_body) mask = mask && bod[i] != bod[j];
      const T sigma = sg[c];
      // out of range by r2 alone, before the square root: r < sigma ("step"), or
      // xi > onset_cut, r < sigma - onset_cut ("touch", tested exactly below)
      const T reach = touch ? sigma - onset_cut : sigma;
      mask = mask && r2 < (touch ? reach * reach * T(1.0 + 1e-12) : reach * reach);
      T rel = T(0);
      if (mask) {
        const T r = std::sqrt(r2);
        const T inv_r = T(1) / r;
        const T nx = dx * inv_r, ny = dy * inv_r, nz = dz * inv_r;
        const T ux = vx[i] - vx[j], uy = vy[i] - vy[j], uz = vz[i] - vz[j];
        const T vn = ux * nx + uy * ny + uz * nz;
        const T xi = sigma - r;
        if (touch) mask = xi > onset_cut;
        if (mask) {
          const T* k = tb + (int64_t(mat[i]) * M + mat[j]) * NCOL;
          T wt;  // the step's share in contact (onset "touch")
          const T fn = normal_force(k, k[K4_3], sR[c], me[c], xi, vn, dt, normal, damping, touch, clamp, wt);
          T fx = fn * nx, fy = fn * ny, fz = fn * nz;
          if (tangential != 0) {
            const T ri = Ri[c], rj = Rj[c];
            const T inv_s = T(1) / sigma;
            // v_t = v_ij - vn n - w_avg x r_ij, w_avg = (R_i w_i + R_j w_j) / sigma (eq. 3.16)
            const T ax = (ri * wx[i] + rj * wx[j]) * inv_s;
            const T ay = (ri * wy[i] + rj * wy[j]) * inv_s;
            const T az = (ri * wz[i] + rj * wz[j]) * inv_s;
            const T tx = ux - vn * nx - (ay * dz - az * dy);
            const T ty = uy - vn * ny - (az * dx - ax * dz);
            const T tz = uz - vn * nz - (ax * dy - ay * dx);
            const T cap = std::abs(fn) * k[MU];
            T ftx, fty, ftz;
            if (tangential == 1) {  // viscous, capped by Coulomb (eq. 3.17)
              viscous(tx, ty, tz, cap, touch ? wt * k[GAMMA_T] : k[GAMMA_T], ftx, fty, ftz);
            } else {  // Cundall-Strack spring capped by Coulomb (eqs. 3.18-3.19; tangential.history)
              T* zo = Z + 3 * c;
              const T zx0 = H[3 * c], zy0 = H[3 * c + 1], zz0 = H[3 * c + 2];
              // the old spring turned into the tangent plane, its length kept
              const T zn = zx0 * nx + zy0 * ny + zz0 * nz;
              const T px_ = zx0 - zn * nx, py_ = zy0 - zn * ny, pz_ = zz0 - zn * nz;
              const T l_old2 = zx0 * zx0 + zy0 * zy0 + zz0 * zz0;
              const T l_proj2 = px_ * px_ + py_ * py_ + pz_ * pz_;
              const T scale = l_proj2 > T(0) ? std::sqrt(l_old2) / std::sqrt(l_proj2) : T(1);
              // the increment's velocity: v_t at the half step with onset "touch", else v_t
              T gx = tx, gy = ty, gz = tz;
              if (touch) {
                const T hx = hvx[i] - hvx[j], hy = hvy[i] - hvy[j], hz = hvz[i] - hvz[j];
                const T hn = hx * nx + hy * ny + hz * nz;
                const T bx = (ri * hwx[i] + rj * hwx[j]) * inv_s;
                const T by = (ri * hwy[i] + rj * hwy[j]) * inv_s;
                const T bz = (ri * hwz[i] + rj * hwz[j]) * inv_s;
                gx = hx - hn * nx - (by * dz - bz * dy);
                gy = hy - hn * ny - (bz * dx - bx * dz);
                gz = hz - hn * nz - (bx * dy - by * dx);
              }
              const T kt = k[K_T], gt = k[GAMMA_T];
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
              ftx = trx * ratio; fty = tr_y * ratio; ftz = trz * ratio;
              if (slip && !fresh) {  // the spring back onto the cone
                const T w_safe = (touch && wt > T(0)) ? wt : T(1);
                if (kt > T(0)) {
                  zx = -(ftx / w_safe + gt * tx) / kt; zy = -(fty / w_safe + gt * ty) / kt;
                  zz = -(ftz / w_safe + gt * tz) / kt;
                } else {
                  zx = zy = zz = T(0);
                }
              }
              zo[0] = zx; zo[1] = zy; zo[2] = zz;
            }
            fx += ftx; fy += fty; fz += ftz;
            // the torques are -R (r_ij x F_t) / sigma on both grains
            const T qx = (dy * ftz - dz * fty) * inv_s;
            const T qy = (dz * ftx - dx * ftz) * inv_s;
            const T qz = (dx * fty - dy * ftx) * inv_s;
            Tq[i] += -ri * qx; Tq[N + i] += -ri * qy; Tq[2 * N + i] += -ri * qz;
            Tq[j] += -rj * qx; Tq[N + j] += -rj * qy; Tq[2 * N + j] += -rj * qz;
          }
          F[i] += fx; F[N + i] += fy; F[2 * N + i] += fz;
          F[j] -= fx; F[N + j] -= fy; F[2 * N + j] -= fz;
          rel = xi / (T(2) * std::min(Ri[c], Rj[c]));
        }
      }
      // the worst overlap: the largest rel, the lowest grain index on ties (guard.worst)
      const int32_t gi = int32_t(i) - int32_t(b * (N / B));
      if (rel > best || (rel == best && gi < who)) { best = rel; who = gi; }
    }
    tp[b] = best;
    pk[b] = who;
  }
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_PAIR_BIND(DT)                                                                   \
  ffi::Ffi::Bind()                                                                             \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<ffi::PRED>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::S32>>() \
      .Arg<ffi::Buffer<ffi::U32>>().Arg<ffi::Buffer<ffi::U32>>()                               \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                    \
      .Arg<ffi::Buffer<DT>>()                                                                  \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()                    \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<DT>>()                                     \
      .Attr<int64_t>("normal").Attr<int64_t>("damping").Attr<int64_t>("tangential")            \
      .Attr<int64_t>("touch").Attr<int64_t>("clamp").Attr<int64_t>("has_body")                 \
      .Attr<int64_t>("n_copies").Attr<int64_t>("n_materials")

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassF64, (PairPass<double, ffi::F64>), JAXDEM_PAIR_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassF32, (PairPass<float, ffi::F32>), JAXDEM_PAIR_BIND(ffi::F32));
