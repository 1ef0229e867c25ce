// The planes' and rectangles' contact pass as one XLA FFI kernel (CPU): the same physics
// as jaxdem/engine/wall_pass.py (_flat_walls_pass) for the laws of contact_laws.h, in one
// loop over the walls' slots that finds each grain's foot point, evaluates the contact
// and adds it onto the grain, where XLA:CPU runs the pass as some forty kernels.
//
// Layout as the XLA pass: vectors component-first (3, N).  The slots are the walls' in
// turn (wall a owns slots start[a] .. start[a+1]), each naming its grain (a grain index
// >= N is a padding slot of a near-wall list).  Per wall (a row of ``geo``, GEO columns):
// its kind (0 plane, 1 rectangle), the unit normal n, the shifted origin o, and for a
// rectangle the shifted vertex 0 with the unit edge directions u, w and lengths lu, lv,
// then the wall's velocity, and its velocity half a step earlier (the history spring's
// increment with onset "touch"; walls.py foot_point_t, _rectangle_foot, offset).  Wall models
// (wall_pass.py): flat, r = d, sigma = R, R_eff = R, m_eff = m; virtual grain, r = d + R,
// sigma = 2R, R_eff = R/2, m_eff = m/2, its elasticity the grain's own (row (m_i, m_i) of
// the table for K4_3, the grain-wall row (m_i, m_w) for the rest).
//
// With the history law (tangential 2) ``hist`` holds the scene's springs (N, W_all, 3),
// wall a's in column hist_wall[a]; the new springs of the walls here come back as
// (W, N, 3), zero off contact, each grain once per wall (a history law gives no wall a
// near-wall list).  With onset "touch" the increment is taken at the half-step velocity
// and spin (vel_half, omega_half, (3, N)); otherwise those, like hist without the law,
// are placeholders.
//
// Under vmap every argument carries a leading batch axis (vmap_method "broadcast_all"):
// the kernel runs each copy on its own slice.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "contact_laws.h"
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxdem;

// columns of a wall's row of geo (kernels/wall_kernel.py GEO_COLUMNS)
enum Geo { KIND = 0, NX, NY, NZ, OX, OY, OZ, VX, VY, VZ, UX, UY, UZ, WX, WY, WZ, LU, LV, VWX, VWY, VWZ, HWX, HWY, HWZ, GEO };

template <typename T, ffi::DataType DT>
ffi::Error WallPass(ffi::Buffer<DT> pos, ffi::Buffer<DT> vel, ffi::Buffer<DT> omega, ffi::Buffer<DT> radius,
                    ffi::Buffer<DT> mass, ffi::Buffer<ffi::PRED> active, ffi::Buffer<ffi::S32> material,
                    ffi::Buffer<ffi::U32> slot_grain, ffi::Buffer<ffi::S32> start, ffi::Buffer<DT> geo,
                    ffi::Buffer<ffi::S32> wall_material, ffi::Buffer<DT> table, ffi::Buffer<DT> dt_,
                    ffi::Buffer<DT> hist, ffi::Buffer<ffi::S32> hist_wall, ffi::Buffer<DT> vel_half,
                    ffi::Buffer<DT> omega_half, ffi::ResultBuffer<DT> force, ffi::ResultBuffer<DT> torque,
                    ffi::ResultBuffer<DT> on_wall, ffi::ResultBuffer<DT> top, ffi::ResultBuffer<ffi::S32> pick,
                    ffi::ResultBuffer<DT> hist_out, int64_t normal, int64_t damping,
                    int64_t tangential, int64_t touch, int64_t clamp, int64_t virtual_grain, int64_t lever_radius,
                    int64_t n_materials) {
  const auto pd = pos.dimensions();
  const int64_t N = pd[pd.size() - 1];
  if (N < 1 || pos.element_count() % (3 * N) != 0)
    return ffi::Error::InvalidArgument("jaxdem wall kernel: positions are not (..., 3, N)");
  const int64_t B = pos.element_count() / (3 * N);
  const int64_t M = n_materials;
  const int64_t S = slot_grain.element_count() / B;
  const int64_t W = wall_material.element_count() / B;
  const bool spring = tangential == 2;
  const int64_t WH = spring ? hist.element_count() / (B * N * 3) : 0;  // the scene's walls
  if (tangential > 2 || radius.element_count() != B * N || start.element_count() != B * (W + 1) ||
      geo.element_count() != B * W * GEO || table.element_count() != B * M * M * NCOL || dt_.element_count() != B ||
      on_wall->element_count() != B * W * 3 ||
      (spring && (hist.element_count() != B * N * WH * 3 || hist_wall.element_count() != B * W ||
                  hist_out->element_count() != B * W * N * 3 || S != W * N)) ||
      (spring && touch && (vel_half.element_count() != B * 3 * N || omega_half.element_count() != B * 3 * N)))
    return ffi::Error::InvalidArgument("jaxdem wall kernel: inconsistent shapes");
  for (int64_t b = 0; b < B; ++b) {
    const T* px = pos.typed_data() + b * 3 * N; const T* py = px + N; const T* pz = py + N;
    const T* vx = vel.typed_data() + b * 3 * N; const T* vy = vx + N; const T* vz = vy + N;
    const T* wx = omega.typed_data() + b * 3 * N; const T* wy = wx + N; const T* wz = wy + N;
    const T* Rg = radius.typed_data() + b * N;
    const T* mg = mass.typed_data() + b * N;
    const bool* act = active.typed_data() + b * N;
    const int32_t* mat = material.typed_data() + b * N;
    const uint32_t* sg = slot_grain.typed_data() + b * S;
    const int32_t* st = start.typed_data() + b * (W + 1);
    const T* gw = geo.typed_data() + b * W * GEO;
    const int32_t* mw = wall_material.typed_data() + b * W;
    const T* tab = table.typed_data() + b * M * M * NCOL;
    const T dt = dt_.typed_data()[b];
    T* F = force->typed_data() + b * 3 * N;
    T* Tq = torque->typed_data() + b * 3 * N;
    T* fw = on_wall->typed_data() + b * W * 3;
    const T* H = spring ? hist.typed_data() + b * N * WH * 3 : nullptr;
    const int32_t* hw = spring ? hist_wall.typed_data() + b * W : nullptr;
    const bool half = spring && touch;
    const T* hvx = half ? vel_half.typed_data() + b * 3 * N : nullptr;
    const T* hwx = half ? omega_half.typed_data() + b * 3 * N : nullptr;
    T* Z = spring ? hist_out->typed_data() + b * W * N * 3 : nullptr;
    if (spring) std::fill(Z, Z + W * N * 3, T(0));
    std::fill(F, F + 3 * N, T(0));
    std::fill(Tq, Tq + 3 * N, T(0));
    const T onset_cut = T(-0.5 * kOnsetSpeed) * dt;
    T best = -std::numeric_limits<T>::infinity();
    int32_t who = std::numeric_limits<int32_t>::max();
    for (int64_t a = 0; a < W; ++a) {
      const T* g = gw + a * GEO;
      const bool rect = g[KIND] != T(0);
      const T nx = g[NX], ny = g[NY], nz = g[NZ];
      T sx = T(0), sy = T(0), sz = T(0);  // minus the force on the wall
      for (int64_t c = st[a]; c < st[a + 1]; ++c) {
        const uint32_t i = sg[c];
        const bool ok = i < uint32_t(N);
        const int64_t ii = ok ? int64_t(i) : N - 1;  // padding reads grain N - 1, masked out
        const T x = px[ii], y = py[ii], z = pz[ii];
        const T h = (x - g[OX]) * nx + (y - g[OY]) * ny + (z - g[OZ]) * nz;
        T d, mx, my, mz;  // distance to the foot, and the normal from the foot to the grain
        if (!rect) {
          d = h; mx = nx; my = ny; mz = nz;
        } else {
          const T rx = x - g[VX], ry = y - g[VY], rz = z - g[VZ];
          const T s = std::min(std::max(rx * g[UX] + ry * g[UY] + rz * g[UZ], T(0)), g[LU]);
          const T t = std::min(std::max(rx * g[WX] + ry * g[WY] + rz * g[WZ], T(0)), g[LV]);
          const T ex = rx - s * g[UX] - t * g[WX], ey = ry - s * g[UY] - t * g[WY], ez = rz - s * g[UZ] - t * g[WZ];
          const T d2 = ex * ex + ey * ey + ez * ez;
          if (d2 > T(0)) {
            d = std::sqrt(d2);
            mx = ex / d; my = ey / d; mz = ez / d;
          } else {
            const T sign = h >= T(0) ? T(1) : T(-1);
            d = T(0); mx = sign * nx; my = sign * ny; mz = sign * nz;
          }
        }
        const T R = Rg[ii], m = mg[ii];
        const T rc = virtual_grain ? d + R : d;
        const T sigma = virtual_grain ? T(2) * R : R;
        const T xi = R - d;
        bool mask = ok && act[ii];
        mask = mask && (touch ? xi > onset_cut : rc < sigma);
        T rel = T(0);
        if (mask) {
          const T ux = vx[ii] - g[VWX], uy = vy[ii] - g[VWY], uz = vz[ii] - g[VWZ];
          const T vn = ux * mx + uy * my + uz * mz;
          const int32_t mi = mat[ii];
          const T* k = tab + (int64_t(mi) * M + mw[a]) * NCOL;
          const T k43 = virtual_grain ? tab[(int64_t(mi) * M + mi) * NCOL + K4_3] : k[K4_3];
          const T R_eff = virtual_grain ? T(0.5) * R : R;
          const T m_eff = virtual_grain ? T(0.5) * m : m;
          T wt;
          const T fn = normal_force(k, k43, std::sqrt(R_eff), m_eff, xi, vn, dt, normal, damping, touch, clamp, wt);
          T fx = fn * mx, fy = fn * my, fz = fn * mz;
          if (tangential != 0) {
            // the lever x - contact point (wall_pass._tangential)
            const T arm = lever_radius ? R : (virtual_grain ? T(0.5) * (d + R) : d);
            const T lx = arm * mx, ly = arm * my, lz = arm * mz;
            const T tx = ux - vn * mx - (wy[ii] * lz - wz[ii] * ly);
            const T ty = uy - vn * my - (wz[ii] * lx - wx[ii] * lz);
            const T tz = uz - vn * mz - (wx[ii] * ly - wy[ii] * lx);
            T ftx, fty, ftz;
            if (tangential == 1) {
              viscous(tx, ty, tz, std::abs(fn) * k[MU], touch ? wt * k[GAMMA_T] : k[GAMMA_T], ftx, fty, ftz);
            } else {  // the spring (contact_laws.h), its increment at the half step with onset "touch"
              T gx = tx, gy = ty, gz = tz;
              if (half) {
                const T hx = hvx[ii] - g[HWX], hy = hvx[N + ii] - g[HWY], hz = hvx[2 * N + ii] - g[HWZ];
                const T hn = hx * mx + hy * my + hz * mz;
                const T ax = hwx[ii], ay = hwx[N + ii], az = hwx[2 * N + ii];
                gx = hx - hn * mx - (ay * lz - az * ly);
                gy = hy - hn * my - (az * lx - ax * lz);
                gz = hz - hn * mz - (ax * ly - ay * lx);
              }
              T ft[3];
              history_spring(H + (ii * WH + hw[a]) * 3, mx, my, mz, tx, ty, tz, gx, gy, gz, std::abs(fn) * k[MU], k[K_T],
                             k[GAMMA_T], xi, vn, dt, wt, touch, Z + (a * N + ii) * 3, ft);
              ftx = ft[0]; fty = ft[1]; ftz = ft[2];
            }
            fx += ftx; fy += fty; fz += ftz;
            Tq[ii] -= ly * ftz - lz * fty; Tq[N + ii] -= lz * ftx - lx * ftz; Tq[2 * N + ii] -= lx * fty - ly * ftx;
          }
          F[ii] += fx; F[N + ii] += fy; F[2 * N + ii] += fz;
          sx -= fx; sy -= fy; sz -= fz;
          rel = xi / (virtual_grain ? sigma : T(2) * sigma);
        }
        // the worst overlap: the largest rel, the lowest grain index on ties (guard.worst)
        const int32_t gi = int32_t(ii);
        if (rel > best || (rel == best && gi < who)) { best = rel; who = gi; }
      }
      fw[3 * a] = sx; fw[3 * a + 1] = sy; fw[3 * a + 2] = sz;
    }
    top->typed_data()[b] = best;
    pick->typed_data()[b] = who;
  }
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_WALL_BIND(DT)                                                                    \
  ffi::Ffi::Bind()                                                                              \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                     \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::PRED>>()              \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<ffi::U32>>().Arg<ffi::Buffer<ffi::S32>>()   \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>()               \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>()               \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                                            \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()                     \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<DT>>()               \
      .Attr<int64_t>("normal").Attr<int64_t>("damping").Attr<int64_t>("tangential")             \
      .Attr<int64_t>("touch").Attr<int64_t>("clamp").Attr<int64_t>("virtual_grain")             \
      .Attr<int64_t>("lever_radius").Attr<int64_t>("n_materials")

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemWallPassF64, (WallPass<double, ffi::F64>), JAXDEM_WALL_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemWallPassF32, (WallPass<float, ffi::F32>), JAXDEM_WALL_BIND(ffi::F32));
