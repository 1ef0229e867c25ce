// The grain-grain contact pass as one XLA FFI kernel (CPU): the same physics as
// jaxdem/engine/pairs.py (_pair_forces) for the laws in kernels/laws.py, in one loop over
// the half list that gathers, evaluates and scatters each contact, where XLA:CPU runs the
// pass as some tens of kernels that each write their (C,) intermediates to memory.
//
// Layout as the XLA pass: vectors component-first (3, N); the half list (C,) with
// padding clamped to a real grain (its mask is false through r2 = 0).  A batch is one
// flattened list of B copies of C/B slots each; slot c reads copy c / (C/B)'s row of the
// constants table and its dt.  Each expression is written in the XLA pass's order, so the
// two agree to round-off (the tests hold them to 1e-12 relative in float64).
//
// Laws (thesis Sec. 3.4): normal 0 hertz (eq. 3.7/3.9), 1 linear (3.6); damping 0 none,
// 1 dashpot (3.11), 2 dashpot_e (3.11 with 3.13), 3 tsuji, 4 brilliantov (3.14/3.15);
// tangential 0 none, 1 viscous (3.17); onset touch weights the jump by the step's share in
// contact (contact/table.py onset_weights).

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

// columns of the constants table (B, M, M, NCOL): kernels/laws.py TABLE_COLUMNS
enum Col { INV = 0, K_N, GAMMA_N, GAMMA_T, MU, BETA, ALPHA, A_VISC, NCOL };

constexpr double kOnsetSpeed = 20.0;  // contact/table.py ONSET_SPEED

template <typename T>
inline T sqrt_pos(T x) { return x > T(0) ? std::sqrt(x) : T(0); }

template <typename T, ffi::DataType DT>
ffi::Error PairPass(ffi::Buffer<DT> pos, ffi::Buffer<DT> vel, ffi::Buffer<DT> omega,
                    ffi::Buffer<ffi::PRED> active, ffi::Buffer<ffi::S32> material,
                    ffi::Buffer<ffi::S32> body, ffi::Buffer<ffi::U32> pi, ffi::Buffer<ffi::U32> pj,
                    ffi::Buffer<DT> Ri_, ffi::Buffer<DT> Rj_, ffi::Buffer<DT> sigma_,
                    ffi::Buffer<DT> sqrt_R_eff_, ffi::Buffer<DT> m_eff_, ffi::Buffer<DT> table,
                    ffi::Buffer<DT> dt_, ffi::ResultBuffer<DT> force, ffi::ResultBuffer<DT> torque,
                    ffi::ResultBuffer<DT> top, ffi::ResultBuffer<ffi::S32> pick, int64_t normal,
                    int64_t damping, int64_t tangential, int64_t touch, int64_t clamp,
                    int64_t has_body, int64_t n_copies, int64_t n_materials) {
  const int64_t N = pos.dimensions()[1];
  const int64_t C = pi.element_count();
  const int64_t B = n_copies, M = n_materials;
  if (B < 1 || C % B != 0 || dt_.element_count() != B ||
      table.element_count() != B * M * M * NCOL)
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
  const T* px = p; const T* py = p + N; const T* pz = p + 2 * N;
  const T* vx = v; const T* vy = v + N; const T* vz = v + 2 * N;
  const T* wx = w; const T* wy = w + N; const T* wz = w + 2 * N;
  for (int64_t b = 0; b < B; ++b) {
    const T dt = dts[b];
    const T onset_cut = T(-0.5 * kOnsetSpeed) * dt;
    const T* tb = tab + b * M * M * NCOL;
    T best = T(0);
    int32_t who = std::numeric_limits<int32_t>::max();
    for (int64_t c = b * Cb; c < (b + 1) * Cb; ++c) {
      const uint32_t i = I[c], j = J[c];
      const T dx = px[i] - px[j], dy = py[i] - py[j], dz = pz[i] - pz[j];
      const T r2 = dx * dx + dy * dy + dz * dz;
      bool mask = act[i] && act[j] && r2 > T(0);
      if (has_body) mask = mask && bod[i] != bod[j];
      const T sigma = sg[c];
      if (!touch) mask = mask && r2 < sigma * sigma;
      T rel = T(0);
      if (mask) {
        const T r = std::sqrt(r2);
        const T nx = dx / r, ny = dy / r, nz = dz / r;
        const T ux = vx[i] - vx[j], uy = vy[i] - vy[j], uz = vz[i] - vz[j];
        const T vn = ux * nx + uy * ny + uz * nz;
        const T xi = sigma - r;
        if (touch) mask = xi > onset_cut;
        if (mask) {
          const T* k = tb + (int64_t(mat[i]) * M + mat[j]) * NCOL;
          const T xp = std::max(xi, T(0));
          T K = T(0);
          if (normal == 0 || damping == 3 || damping == 4) K = T(4.0 / 3.0) * sR[c] / k[INV];
          const T fel = normal == 0 ? K * xp * sqrt_pos(xp) : k[K_N] * xp;
          const T m = me[c];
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
          T wt = T(1);  // the step's share in contact (onset "touch")
          if (touch) {
            const T a = std::abs(vn) * dt;
            wt = std::min(std::max(xi / std::max(a, T(1e-30)) + T(0.5), T(0)), T(1));
          }
          T fn = touch ? fel + wt * fd : fel + fd;
          if (clamp) fn = std::max(fn, T(0));
          T fx = fn * nx, fy = fn * ny, fz = fn * nz;
          if (tangential == 1) {
            const T ri = Ri[c], rj = Rj[c];
            const T ax = (ri * wx[i] + rj * wx[j]) / sigma;
            const T ay = (ri * wy[i] + rj * wy[j]) / sigma;
            const T az = (ri * wz[i] + rj * wz[j]) / sigma;
            // v_t = v_ij - vn n - w_avg x r_ij (eq. 3.16)
            const T tx = ux - vn * nx - (ay * dz - az * dy);
            const T ty = uy - vn * ny - (az * dx - ax * dz);
            const T tz = uz - vn * nz - (ax * dy - ay * dx);
            const T sq = tx * tx + ty * ty + tz * tz;
            const T vt = sq > T(0) ? std::sqrt(sq) : T(0);
            const T cap = std::abs(fn) * k[MU];
            const T g_t = touch ? wt * k[GAMMA_T] : k[GAMMA_T];
            const T coef = vt > T(0) ? std::min(cap / vt, g_t) : g_t;
            const T ftx = -coef * tx, fty = -coef * ty, ftz = -coef * tz;
            fx += ftx; fy += fty; fz += ftz;
            // torques -R (r_ij x F_t) / sigma on both grains
            const T qx = (dy * ftz - dz * fty) / sigma;
            const T qy = (dz * ftx - dx * ftz) / sigma;
            const T qz = (dx * fty - dy * ftx) / sigma;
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
      .Arg<ffi::Buffer<DT>>()                                                                  \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()                    \
      .Ret<ffi::Buffer<ffi::S32>>()                                                            \
      .Attr<int64_t>("normal").Attr<int64_t>("damping").Attr<int64_t>("tangential")            \
      .Attr<int64_t>("touch").Attr<int64_t>("clamp").Attr<int64_t>("has_body")                 \
      .Attr<int64_t>("n_copies").Attr<int64_t>("n_materials")

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassF64, (PairPass<double, ffi::F64>), JAXDEM_PAIR_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassF32, (PairPass<float, ffi::F32>), JAXDEM_PAIR_BIND(ffi::F32));
