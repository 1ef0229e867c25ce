// The rigid clumps' per-step work as XLA FFI kernels (CPU): the same arithmetic as
// jaxdem/engine/rigid.py and clump_step.py, one loop over the bodies or the spheres each.
// XLA:CPU fuses the NO_SQUISH sub-steps and the body <-> sphere maps into loops that
// recompute each shared intermediate once per output component, and the sums onto the
// bodies into a scatter; here each is computed once.
//
// Layout: per-body arrays (..., B, k), per-sphere arrays (..., N, k), row-major, with any
// leading axes a batch of copies (vmap_method "broadcast_all": every argument carries the
// batch axis); ``of`` holds each sphere's body index within its copy.
//
//   JaxdemBodyRotation  q, L, torque, I, dt -> q', L': the torque half kick
//       L += dt/2 R(q)^T torque, then the free NO_SQUISH step R3 R2 R1 R2 R3 (Miller et al.,
//       J. Chem. Phys. 116, 8649 (2002), eqs. 2.11-2.17; rigid.free_rotation), with the
//       short cos/sin series where every body's half angle is <= 0.04 (per copy).
//   JaxdemBodySpheres   pos, vel, q, L, I, force, torque, mass, of, offset, pos_s, h ->
//       the spheres' pos, vel, omega for the bodies kicked by h (v + h F/M, L + h R^T T):
//       omega = R(q) L / I; r = R(q) s (place = 1) or pos_s - pos[of]; v_s = v + omega x r.
//   JaxdemBodyWrench    F, T, pos_s, active, mass_s, pos, vel, q, L, mass, of, first, a,
//       dt -> the bodies' force and torque (the contact forces F - m a of active spheres,
//       T = sum r x f + t, the body force m a once per active body) and the second half
//       kick of v and L.

#include <cmath>
#include <cstdint>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

constexpr double kSmallHalfAngle = 0.04;  // rigid.SMALL_HALF_ANGLE

// q (0, e_k) as (sign, component of q) per component of the product: rigid._TIMES_AXIS
constexpr int kTimesAxis[3][4][2] = {{{-1, 1}, {1, 0}, {1, 3}, {-1, 2}},
                                     {{-1, 2}, {-1, 3}, {1, 0}, {1, 1}},
                                     {{-1, 3}, {1, 2}, {-1, 1}, {1, 0}}};

// R(q) v (rigid.rotate); sign -1 gives R(q)^T v (rigid.unrotate)
template <typename T>
inline void rotate(const T* q, const T* v, T* out, T sign = T(1)) {
  const T q0 = q[0], u0 = sign * q[1], u1 = sign * q[2], u2 = sign * q[3];
  const T t0 = T(2) * (u1 * v[2] - u2 * v[1]);
  const T t1 = T(2) * (u2 * v[0] - u0 * v[2]);
  const T t2 = T(2) * (u0 * v[1] - u1 * v[0]);
  out[0] = v[0] + q0 * t0 + (u1 * t2 - u2 * t1);
  out[1] = v[1] + q0 * t1 + (u2 * t0 - u0 * t2);
  out[2] = v[2] + q0 * t2 + (u0 * t1 - u1 * t0);
}

// rigid._taylor_cos_sin, rigid.cos_sin, rigid.small_cos_sin
template <typename T>
inline void taylor_cos_sin(T y, T& c, T& s) {
  const T y2 = y * y;
  s = y * (1 - y2 / 6 * (1 - y2 / 20 * (1 - y2 / 42 * (1 - y2 / 72 * (1 - y2 / 110 * (1 - y2 / 156 * (1 - y2 / 210)))))));
  c = 1 - y2 / 2 * (1 - y2 / 12 * (1 - y2 / 30 * (1 - y2 / 56 * (1 - y2 / 90 * (1 - y2 / 132 * (1 - y2 / 182 * (1 - y2 / 240)))))));
}

template <typename T>
inline void cos_sin(T x, bool small, T& c, T& s) {
  if (small) {
    const T y2 = x * x;
    c = 1 - y2 / 2 * (1 - y2 / 12 * (1 - y2 / 30 * (1 - y2 / 56)));
    s = x * (1 - y2 / 6 * (1 - y2 / 20 * (1 - y2 / 42)));
    return;
  }
  if (std::abs(x) <= T(0.5)) {
    taylor_cos_sin(x, c, s);
    return;
  }
  taylor_cos_sin(T(0.25) * x, c, s);
  for (int k = 0; k < 2; ++k) {
    const T c2 = c * c - s * s, s2 = T(2) * s * c;
    c = c2;
    s = s2;
  }
}

template <typename T, ffi::DataType DT>
ffi::Error BodyRotation(ffi::Buffer<DT> q_, ffi::Buffer<DT> L_, ffi::Buffer<DT> torque_, ffi::Buffer<DT> I_,
                        ffi::Buffer<DT> dt_, ffi::ResultBuffer<DT> q_out, ffi::ResultBuffer<DT> L_out) {
  const auto d = q_.dimensions();
  const int64_t B = d.size() >= 2 ? d[d.size() - 2] : 1;
  const int64_t nc = B > 0 ? q_.element_count() / (4 * B) : 0;
  if (L_.element_count() != 3 * B * nc || torque_.element_count() != 3 * B * nc || I_.element_count() != 3 * B * nc ||
      (dt_.element_count() != nc && dt_.element_count() != 1))
    return ffi::Error::InvalidArgument("jaxdem body rotation: inconsistent shapes");
  const T *Q = q_.typed_data(), *Lin = L_.typed_data(), *Tq = torque_.typed_data(), *In = I_.typed_data();
  T *Qo = q_out->typed_data(), *Lo = L_out->typed_data();
  constexpr int kAxis[5] = {2, 1, 0, 1, 2};
  constexpr double kFrac[5] = {0.5, 0.5, 1.0, 0.5, 0.5};
  for (int64_t c = 0; c < nc; ++c) {
    const T dt = dt_.typed_data()[dt_.element_count() == 1 ? 0 : c];
    const int64_t o = c * B;
    // the torque half kick, and the bound on the half angles (rigid.small_angles)
    T worst = T(0);
    for (int64_t b = o; b < o + B; ++b) {
      T tb[3];
      rotate(Q + 4 * b, Tq + 3 * b, tb, T(-1));
      T* L = Lo + 3 * b;
      for (int k = 0; k < 3; ++k) L[k] = Lin[3 * b + k] + T(0.5) * dt * tb[k];
      const T* I = In + 3 * b;
      const T imin = std::fmin(std::fmin(I[0], I[1]), I[2]);
      const T rate = std::sqrt(L[0] * L[0] + L[1] * L[1] + L[2] * L[2]) / imin;
      worst = rate > worst || std::isnan(rate) ? rate : worst;
    }
    const bool small = T(0.5) * dt * worst <= T(kSmallHalfAngle);
    for (int64_t b = o; b < o + B; ++b) {
      T q[4] = {Q[4 * b], Q[4 * b + 1], Q[4 * b + 2], Q[4 * b + 3]};
      T* L = Lo + 3 * b;
      const T* I = In + 3 * b;
      for (int st = 0; st < 5; ++st) {
        const int k = kAxis[st];
        const T a = L[k] * (T(kFrac[st]) * dt) / I[k];
        T cs, sn;
        cos_sin(T(0.5) * a, small, cs, sn);
        T qn[4];
        for (int m = 0; m < 4; ++m) qn[m] = cs * q[m] + sn * (T(kTimesAxis[k][m][0]) * q[kTimesAxis[k][m][1]]);
        for (int m = 0; m < 4; ++m) q[m] = qn[m];
        const int i = (k + 1) % 3, j = (k + 2) % 3;
        const T ca = cs * cs - sn * sn, sa = T(2) * cs * sn;
        const T Li = L[i], Lj = L[j];
        L[i] = ca * Li + sa * Lj;
        L[j] = -sa * Li + ca * Lj;
      }
      const T norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
      for (int m = 0; m < 4; ++m) Qo[4 * b + m] = q[m] / norm;
    }
  }
  return ffi::Error::Success();
}

template <typename T, ffi::DataType DT>
ffi::Error BodySpheres(ffi::Buffer<DT> pos_, ffi::Buffer<DT> vel_, ffi::Buffer<DT> q_, ffi::Buffer<DT> L_,
                       ffi::Buffer<DT> I_, ffi::Buffer<DT> force_, ffi::Buffer<DT> torque_, ffi::Buffer<DT> mass_,
                       ffi::Buffer<ffi::S32> of_, ffi::Buffer<DT> offset_, ffi::Buffer<DT> pos_s_, ffi::Buffer<DT> h_,
                       ffi::ResultBuffer<DT> pos_out, ffi::ResultBuffer<DT> vel_out, ffi::ResultBuffer<DT> omega_out,
                       ffi::ResultBuffer<DT> omega_body, int64_t place) {
  const auto dm = mass_.dimensions();
  const auto ds = of_.dimensions();
  const int64_t B = dm.size() ? dm[dm.size() - 1] : 1;
  const int64_t N = ds.size() ? ds[ds.size() - 1] : 1;
  const int64_t nc = N > 0 ? of_.element_count() / N : 0;
  if (mass_.element_count() != B * nc || q_.element_count() != 4 * B * nc || offset_.element_count() != 3 * N * nc ||
      (!place && pos_s_.element_count() != 3 * N * nc) || (h_.element_count() != nc && h_.element_count() != 1))
    return ffi::Error::InvalidArgument("jaxdem body spheres: inconsistent shapes");
  const T *P = pos_.typed_data(), *V = vel_.typed_data(), *Q = q_.typed_data(), *Lb = L_.typed_data();
  const T *In = I_.typed_data(), *F = force_.typed_data(), *Tq = torque_.typed_data(), *M = mass_.typed_data();
  const int32_t* of = of_.typed_data();
  const T *S = offset_.typed_data(), *Ps = pos_s_.typed_data();
  T *Po = pos_out->typed_data(), *Vo = vel_out->typed_data(), *Wo = omega_out->typed_data();
  T* W = omega_body->typed_data();  // (.., B, 3) the bodies' omega, then their kicked v in Po's place
  for (int64_t c = 0; c < nc; ++c) {
    const T h = h_.typed_data()[h_.element_count() == 1 ? 0 : c];
    for (int64_t b = c * B; b < (c + 1) * B; ++b) {
      T tb[3], Lk[3];
      rotate(Q + 4 * b, Tq + 3 * b, tb, T(-1));
      for (int k = 0; k < 3; ++k) Lk[k] = (Lb[3 * b + k] + h * tb[k]) / In[3 * b + k];
      rotate(Q + 4 * b, Lk, W + 3 * b);
    }
    for (int64_t s = c * N; s < (c + 1) * N; ++s) {
      const int64_t b = c * B + of[s];
      T r[3];
      if (place) {
        rotate(Q + 4 * b, S + 3 * s, r);
        for (int k = 0; k < 3; ++k) Po[3 * s + k] = P[3 * b + k] + r[k];
      } else {
        for (int k = 0; k < 3; ++k) r[k] = Ps[3 * s + k] - P[3 * b + k];
      }
      const T* w = W + 3 * b;
      const T inv_m = h / M[b];
      Vo[3 * s + 0] = V[3 * b + 0] + inv_m * F[3 * b + 0] + (w[1] * r[2] - w[2] * r[1]);
      Vo[3 * s + 1] = V[3 * b + 1] + inv_m * F[3 * b + 1] + (w[2] * r[0] - w[0] * r[2]);
      Vo[3 * s + 2] = V[3 * b + 2] + inv_m * F[3 * b + 2] + (w[0] * r[1] - w[1] * r[0]);
      for (int k = 0; k < 3; ++k) Wo[3 * s + k] = w[k];
    }
  }
  if (!place) {
    const int64_t n = pos_out->element_count();
    for (int64_t k = 0; k < n; ++k) Po[k] = Ps[k];
  }
  return ffi::Error::Success();
}

template <typename T, ffi::DataType DT>
ffi::Error BodyWrench(ffi::Buffer<DT> F_, ffi::Buffer<DT> Ts_, ffi::Buffer<DT> pos_s_, ffi::Buffer<ffi::PRED> active_,
                      ffi::Buffer<DT> mass_s_, ffi::Buffer<DT> pos_, ffi::Buffer<DT> vel_, ffi::Buffer<DT> q_,
                      ffi::Buffer<DT> L_, ffi::Buffer<DT> mass_, ffi::Buffer<ffi::S32> of_, ffi::Buffer<ffi::S32> first_,
                      ffi::Buffer<DT> a_, ffi::Buffer<DT> dt_, ffi::ResultBuffer<DT> Fb_out, ffi::ResultBuffer<DT> Tb_out,
                      ffi::ResultBuffer<DT> vel_out, ffi::ResultBuffer<DT> L_out, int64_t has_torque) {
  const auto dm = mass_.dimensions();
  const auto ds = of_.dimensions();
  const int64_t B = dm.size() ? dm[dm.size() - 1] : 1;
  const int64_t N = ds.size() ? ds[ds.size() - 1] : 1;
  const int64_t nc = N > 0 ? of_.element_count() / N : 0;
  if (mass_.element_count() != B * nc || F_.element_count() != 3 * N * nc || first_.element_count() != B * nc ||
      (has_torque && Ts_.element_count() != 3 * N * nc) || (a_.element_count() != 3 * nc && a_.element_count() != 3) ||
      (dt_.element_count() != nc && dt_.element_count() != 1))
    return ffi::Error::InvalidArgument("jaxdem body wrench: inconsistent shapes");
  const T *F = F_.typed_data(), *Ts = Ts_.typed_data(), *Ps = pos_s_.typed_data(), *ms = mass_s_.typed_data();
  const bool* act = active_.typed_data();
  const T *P = pos_.typed_data(), *V = vel_.typed_data(), *Q = q_.typed_data(), *Lb = L_.typed_data();
  const T* M = mass_.typed_data();
  const int32_t *of = of_.typed_data(), *first = first_.typed_data();
  T *Fb = Fb_out->typed_data(), *Tb = Tb_out->typed_data(), *Vo = vel_out->typed_data(), *Lo = L_out->typed_data();
  for (int64_t k = 0; k < 3 * B * nc; ++k) Fb[k] = Tb[k] = T(0);
  for (int64_t c = 0; c < nc; ++c) {
    const T* a = a_.typed_data() + (a_.element_count() == 3 ? 0 : 3 * c);
    const T dt = dt_.typed_data()[dt_.element_count() == 1 ? 0 : c];
    for (int64_t s = c * N; s < (c + 1) * N; ++s) {
      const int64_t b = c * B + of[s];
      T f[3] = {T(0), T(0), T(0)};
      if (act[s])
        for (int k = 0; k < 3; ++k) f[k] = F[3 * s + k] - ms[s] * a[k];
      const T r0 = Ps[3 * s] - P[3 * b], r1 = Ps[3 * s + 1] - P[3 * b + 1], r2 = Ps[3 * s + 2] - P[3 * b + 2];
      for (int k = 0; k < 3; ++k) Fb[3 * b + k] += f[k];
      const T t0 = has_torque ? Ts[3 * s] : T(0), t1 = has_torque ? Ts[3 * s + 1] : T(0), t2 = has_torque ? Ts[3 * s + 2] : T(0);
      Tb[3 * b + 0] += (r1 * f[2] - r2 * f[1]) + t0;
      Tb[3 * b + 1] += (r2 * f[0] - r0 * f[2]) + t1;
      Tb[3 * b + 2] += (r0 * f[1] - r1 * f[0]) + t2;
    }
    for (int64_t b = c * B; b < (c + 1) * B; ++b) {
      if (act[c * N + first[b]])
        for (int k = 0; k < 3; ++k) Fb[3 * b + k] += M[b] * a[k];
      for (int k = 0; k < 3; ++k) Vo[3 * b + k] = V[3 * b + k] + T(0.5) * dt * Fb[3 * b + k] / M[b];
      T tb[3];
      rotate(Q + 4 * b, Tb + 3 * b, tb, T(-1));
      for (int k = 0; k < 3; ++k) Lo[3 * b + k] = Lb[3 * b + k] + T(0.5) * dt * tb[k];
    }
  }
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_ROTATION_BIND(DT)                                                                         \
  ffi::Ffi::Bind()                                                                                       \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()       \
      .Arg<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()

#define JAXDEM_SPHERES_BIND(DT)                                                                          \
  ffi::Ffi::Bind()                                                                                       \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()       \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()       \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>() \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()       \
      .Attr<int64_t>("place")

#define JAXDEM_WRENCH_BIND(DT)                                                                           \
  ffi::Ffi::Bind()                                                                                       \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::PRED>>() \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()       \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>()                        \
      .Arg<ffi::Buffer<ffi::S32>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                        \
      .Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>().Ret<ffi::Buffer<DT>>()       \
      .Attr<int64_t>("has_torque")

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemBodyRotationF64, (BodyRotation<double, ffi::F64>), JAXDEM_ROTATION_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemBodyRotationF32, (BodyRotation<float, ffi::F32>), JAXDEM_ROTATION_BIND(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemBodySpheresF64, (BodySpheres<double, ffi::F64>), JAXDEM_SPHERES_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemBodySpheresF32, (BodySpheres<float, ffi::F32>), JAXDEM_SPHERES_BIND(ffi::F32));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemBodyWrenchF64, (BodyWrench<double, ffi::F64>), JAXDEM_WRENCH_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemBodyWrenchF32, (BodyWrench<float, ffi::F32>), JAXDEM_WRENCH_BIND(ffi::F32));
