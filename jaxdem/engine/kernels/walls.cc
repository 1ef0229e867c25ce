// The walls' contact pass (planes, rectangles and convex polygons) as one XLA FFI kernel
// (CPU): the same physics as jaxdem/engine/wall_pass.py (_flat_walls_pass) for the laws
// of contact_laws.h, in one loop over the walls' slots that finds each grain's foot point,
// evaluates the contact and adds it onto the grain, where XLA:CPU runs the pass as some
// forty kernels.
//
// Layout as the XLA pass: vectors component-first (3, N).  The slots are the walls' in
// turn (wall a owns slots start[a] .. start[a+1]), each naming its grain (a grain index
// >= N is a padding slot of a near-wall list).  Per wall (a row of ``geo``, G >= GEO
// columns): its kind (0 plane, 1 rectangle, 2 convex polygon), the unit normal n, the
// shifted origin o, for a rectangle the shifted vertex 0 with the unit edge directions
// u, w and lengths lu, lv, then the wall's velocity, its velocity half a step earlier (the
// history spring's increment with onset "touch"), and for a polygon its number of
// vertices and, after the GEO columns, the shifted vertices in order (walls.py
// foot_point_t, _rectangle_foot, offset).  Wall models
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
// the kernel runs each copy on its own slice.  The slot's contact is wall_slot.h's, which
// the CUDA kernel (walls.cu) runs too.

#include <algorithm>
#include <cstdint>
#include <limits>

#include "contact_laws.h"
#include "wall_slot.h"
#include "xla/ffi/api/ffi.h"
#include "wall_ffi.h"

namespace ffi = xla::ffi;

namespace {

using namespace jaxdem;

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
  const WallLaws L{normal, damping, tangential, touch, clamp, virtual_grain, lever_radius};
  int64_t B;
  const WallCopy<T> c0 = wall_inputs<T, DT>(pos, vel, omega, radius, mass, active, material, slot_grain, start, geo,
                                            wall_material, table, dt_, hist, hist_wall, vel_half, omega_half, on_wall,
                                            hist_out, L, n_materials, B);
  if (B == 0) return ffi::Error::InvalidArgument("jaxdem wall kernel: inconsistent shapes");
  const int64_t N = c0.N, W = c0.W;
  const bool spring = tangential == 2;
  for (int64_t b = 0; b < B; ++b) {
    const WallCopy<T> in = copy_at(c0, b, spring, spring && touch);
    T* F = force->typed_data() + b * 3 * N;
    T* Tq = torque->typed_data() + b * 3 * N;
    T* fw = on_wall->typed_data() + b * W * 3;
    if (spring) std::fill(in.Z, in.Z + W * N * 3, T(0));  // a grain off the wall: its spring reset
    std::fill(F, F + 3 * N, T(0));
    std::fill(Tq, Tq + 3 * N, T(0));
    T best = -std::numeric_limits<T>::infinity();
    int32_t who = std::numeric_limits<int32_t>::max();
    for (int64_t a = 0; a < W; ++a) {
      T sx = T(0), sy = T(0), sz = T(0);  // minus the force on the wall
      for (int64_t c = in.st[a]; c < in.st[a + 1]; ++c) {
        const WallOut<T> o = wall_slot(in, L, a, c);
        if (o.hit) {
          const int64_t i = o.grain;
          F[i] += o.fx; F[N + i] += o.fy; F[2 * N + i] += o.fz;
          Tq[i] += o.tx; Tq[N + i] += o.ty; Tq[2 * N + i] += o.tz;
          sx -= o.fx; sy -= o.fy; sz -= o.fz;
        }
        // the worst overlap: the largest rel, the lowest grain index on ties (guard.worst)
        if (worse(o.rel, o.grain, best, who)) { best = o.rel; who = o.grain; }
      }
      fw[3 * a] = sx; fw[3 * a + 1] = sy; fw[3 * a + 2] = sz;
    }
    top->typed_data()[b] = best;
    pick->typed_data()[b] = who;
  }
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_WALL_BIND(DT) ffi::Ffi::Bind() JAXDEM_WALL_SIGNATURE(DT)

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemWallPassF64, (WallPass<double, ffi::F64>), JAXDEM_WALL_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemWallPassF32, (WallPass<float, ffi::F32>), JAXDEM_WALL_BIND(ffi::F32));
