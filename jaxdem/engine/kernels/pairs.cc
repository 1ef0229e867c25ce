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
// The laws are contact_laws.h's (thesis Sec. 3.4); one slot's contact, the tangential
// history law (3.18-3.19, Cundall-Strack) included, is pair_slot.h's, which the CUDA
// kernel (pairs.cu) shares.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "contact_laws.h"
#include "pair_slot.h"
#include "xla/ffi/api/ffi.h"
#include "pair_ffi.h"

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
  if (!pair_shapes_ok(N, C, B, M, dt_.element_count(), table.element_count(), hist.element_count(),
                      hist_out->element_count(), vel_half.element_count(), omega_half.element_count(), tangential, touch))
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
  PairInputs<T> in{p, p + N, p + 2 * N, v, v + N, v + 2 * N, w, w + N, w + 2 * N, act, mat, bod, I, J,
                   Ri, Rj, sg, sR, me, H, Z, hv, hv + N, hv + 2 * N, hw, hw + N, hw + 2 * N, M,
                   normal, damping, tangential, touch, clamp, has_body};
  for (int64_t b = 0; b < B; ++b) {
    const T dt = dts[b];
    const T onset_cut = T(-0.5 * kOnsetSpeed) * dt;
    const T* tb = tab + b * M * M * NCOL;
    T best = -std::numeric_limits<T>::infinity();
    int32_t who = std::numeric_limits<int32_t>::max();
    for (int64_t c = b * Cb; c < (b + 1) * Cb; ++c) {
      Gap<T> g;
      T rel = T(0);
      if (in_range(in, onset_cut, c, g)) {
        const SlotOut<T> o = pair_slot(in, tb, dt, onset_cut, c, g);
        if (o.hit) {
          const uint32_t i = g.i, j = g.j;
          if (tangential != 0) {
            const T ri = Ri[c], rj = Rj[c];
            Tq[i] += -ri * o.qx; Tq[N + i] += -ri * o.qy; Tq[2 * N + i] += -ri * o.qz;
            Tq[j] += -rj * o.qx; Tq[N + j] += -rj * o.qy; Tq[2 * N + j] += -rj * o.qz;
          }
          F[i] += o.fx; F[N + i] += o.fy; F[2 * N + i] += o.fz;
          F[j] -= o.fx; F[N + j] -= o.fy; F[2 * N + j] -= o.fz;
          rel = o.rel;
        }
      }
      const uint32_t i = g.i;
      const int32_t gi = int32_t(i) - int32_t(b * (N / B));
      if (worse(rel, gi, best, who)) { best = rel; who = gi; }
    }
    tp[b] = best;
    pk[b] = who;
  }
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_PAIR_BIND(DT) ffi::Ffi::Bind() JAXDEM_PAIR_SIGNATURE(DT)

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassF64, (PairPass<double, ffi::F64>), JAXDEM_PAIR_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemPairPassF32, (PairPass<float, ffi::F32>), JAXDEM_PAIR_BIND(ffi::F32));
