// One slot of the walls' pass (planes, rectangles, convex polygons): the contact of wall
// a with the slot's grain, shared by the CPU wall kernel (walls.cc, one loop over the
// slots) and the CUDA one (walls.cu, one thread a slot).  It returns the force and torque on the grain (the
// wall gets minus the force), whether the slot is in contact and its overlap ratio; the
// history spring of the grain at the wall, which no other slot touches, is written in
// place.  The physics is walls.cc's header's.

#pragma once

#include <cstdint>

#include "contact_laws.h"

namespace jaxdem {

// columns of a wall's row of geo (kernels/wall_kernel.py GEO_COLUMNS); a row is G >= GEO
// wide: a convex polygon's NV shifted vertices follow the GEO columns, x, y, z each
enum Geo { KIND = 0, NX, NY, NZ, OX, OY, OZ, VX, VY, VZ, UX, UY, UZ, WX, WY, WZ, LU, LV, VWX, VWY, VWZ, HWX, HWY, HWZ,
           NV, GEO };
// a row's KIND
enum WallKind { PLANE = 0, RECTANGLE = 1, POLYGON = 2 };

// The laws and wall model (kernels/laws.py codes, wall_kernel.py attributes).
struct WallLaws {
  int64_t normal, damping, tangential, touch, clamp, virtual_grain, lever_radius;
};

// The pass's inputs for copy 0 of B; copy_at gives copy b's.  Vectors are component-first
// (3, N): row k at + k N.  ``dts``: each copy's step.  The history springs ``H`` (N, WH, 3),
// each wall's column ``hw``, the half-step velocity and spin ``hv``, ``hwo`` and the new
// springs ``Z`` (W, N, 3) only with the history law (``hv``, ``hwo`` also with "touch").
template <typename T>
struct WallCopy {
  const T *p, *v, *w, *R, *m;
  const bool* act;
  const int32_t* mat;
  const uint32_t* sg;  // each slot's grain (>= N: a padding slot)
  const int32_t* st;   // wall a's slots: st[a] .. st[a + 1]
  const T* geo;        // (W, G)
  const int32_t* mw;   // each wall's material
  const T* tab;        // (M, M, NCOL)
  const T* dts;
  const T* H;
  const int32_t* hw;
  const T *hv, *hwo;
  T* Z;
  int64_t N, M, W, S, WH, G;
  T dt;
};

template <typename T>
JAXDEM_HD inline WallCopy<T> copy_at(const WallCopy<T>& c0, int64_t b, bool spring, bool half) {
  WallCopy<T> c = c0;
  const int64_t N = c0.N;
  c.p += b * 3 * N; c.v += b * 3 * N; c.w += b * 3 * N; c.R += b * N; c.m += b * N; c.act += b * N; c.mat += b * N;
  c.sg += b * c0.S; c.st += b * (c0.W + 1); c.geo += b * c0.W * c0.G; c.mw += b * c0.W; c.tab += b * c0.M * c0.M * NCOL;
  c.dt = c0.dts[b];
  if (spring) { c.H += b * N * c0.WH * 3; c.hw += b * c0.W; c.Z += b * c0.W * N * 3; }
  if (half) { c.hv += b * 3 * N; c.hwo += b * 3 * N; }
  return c;
}

template <typename T>
struct WallOut {
  T fx, fy, fz;  // the force on the grain; the wall gets minus it
  T tx, ty, tz;  // the torque on the grain
  T rel;         // xi / (2R) (flat) or xi / sigma (virtual grain) in contact, else 0
  int32_t grain; // the slot's grain (N - 1 for a padding slot)
  bool hit;
};

// The grain at (x, y, z), height h above the plane of a convex polygon with unit normal n
// and nv shifted vertices vtx (x, y, z each, in order), minus its closest point of the
// polygon (walls.py foot_point_t): h n where its projection falls inside every edge, else
// the offset from the closest point of the nearest edge (the first on ties, as argmin).
template <typename T>
JAXDEM_HD JAXDEM_INLINE void polygon_offset(const T* vtx, int64_t nv, T nx, T ny, T nz, T x, T y, T z, T h, T& ex,
                                            T& ey, T& ez) {
  const T qx = x - h * nx, qy = y - h * ny, qz = z - h * nz;  // the projection
  bool inside = true;
  T best = T(0);
  for (int64_t j = 0; j < nv; ++j) {
    const T* a = vtx + 3 * j;
    const T* b = vtx + 3 * (j + 1 < nv ? j + 1 : 0);
    const T sx = b[0] - a[0], sy = b[1] - a[1], sz = b[2] - a[2];  // the edge
    // its in-plane normal pointing inside, -(e x n)
    const T ix = -(sy * nz - sz * ny), iy = -(sz * nx - sx * nz), iz = -(sx * ny - sy * nx);
    if (ix * (qx - a[0]) + iy * (qy - a[1]) + iz * (qz - a[2]) < T(0)) inside = false;
    const T rx = x - a[0], ry = y - a[1], rz = z - a[2];
    const T s = std::min(std::max((rx * sx + ry * sy + rz * sz) / (sx * sx + sy * sy + sz * sz), T(0)), T(1));
    const T ox = rx - s * sx, oy = ry - s * sy, oz = rz - s * sz;
    const T d2 = ox * ox + oy * oy + oz * oz;
    if (j == 0 || d2 < best) { best = d2; ex = ox; ey = oy; ez = oz; }
  }
  if (inside) { ex = h * nx; ey = h * ny; ez = h * nz; }
}

// The contact of slot c of wall a (c in st[a] .. st[a + 1]).
template <typename T>
JAXDEM_HD JAXDEM_INLINE WallOut<T> wall_slot(const WallCopy<T>& in, const WallLaws& L, int64_t a, int64_t c) {
  const int64_t N = in.N;
  const T* g = in.geo + a * in.G;
  const T* px = in.p; const T* py = px + N; const T* pz = py + N;
  const uint32_t i = in.sg[c];
  const bool ok = i < uint32_t(N);
  const int64_t ii = ok ? int64_t(i) : N - 1;  // padding reads grain N - 1, masked out
  WallOut<T> o{T(0), T(0), T(0), T(0), T(0), T(0), T(0), int32_t(ii), false};
  const T nx = g[NX], ny = g[NY], nz = g[NZ];
  const T x = px[ii], y = py[ii], z = pz[ii];
  const T h = (x - g[OX]) * nx + (y - g[OY]) * ny + (z - g[OZ]) * nz;
  T d, mx, my, mz;  // distance to the foot, and the normal from the foot to the grain
  if (g[KIND] == T(PLANE)) {
    d = h; mx = nx; my = ny; mz = nz;
  } else {
    T ex, ey, ez;  // the grain minus its foot point (walls.py _foot_from_offset)
    if (g[KIND] == T(RECTANGLE)) {
      const T rx = x - g[VX], ry = y - g[VY], rz = z - g[VZ];
      const T s = std::min(std::max(rx * g[UX] + ry * g[UY] + rz * g[UZ], T(0)), g[LU]);
      const T t = std::min(std::max(rx * g[WX] + ry * g[WY] + rz * g[WZ], T(0)), g[LV]);
      ex = rx - s * g[UX] - t * g[WX]; ey = ry - s * g[UY] - t * g[WY]; ez = rz - s * g[UZ] - t * g[WZ];
    } else {
      polygon_offset(g + GEO, int64_t(g[NV]), nx, ny, nz, x, y, z, h, ex, ey, ez);
    }
    const T d2 = ex * ex + ey * ey + ez * ez;
    if (d2 > T(0)) {
      d = std::sqrt(d2);
      mx = ex / d; my = ey / d; mz = ez / d;
    } else {
      const T sign = h >= T(0) ? T(1) : T(-1);
      d = T(0); mx = sign * nx; my = sign * ny; mz = sign * nz;
    }
  }
  const bool vg = L.virtual_grain != 0;
  const int64_t touch = L.touch;
  const T dt = in.dt;
  const T R = in.R[ii], m = in.m[ii];
  const T rc = vg ? d + R : d;
  const T sigma = vg ? T(2) * R : R;
  const T xi = R - d;
  const T onset_cut = T(-0.5 * kOnsetSpeed) * dt;
  if (!(ok && in.act[ii] && (touch ? xi > onset_cut : rc < sigma))) return o;
  const int64_t M = in.M;
  const T* vx = in.v; const T* vy = vx + N; const T* vz = vy + N;
  const T* wx = in.w; const T* wy = wx + N; const T* wz = wy + N;
  const T ux = vx[ii] - g[VWX], uy = vy[ii] - g[VWY], uz = vz[ii] - g[VWZ];
  const T vn = ux * mx + uy * my + uz * mz;
  const int32_t mi = in.mat[ii];
  const T* k = in.tab + (int64_t(mi) * M + in.mw[a]) * NCOL;
  const T k43 = vg ? in.tab[(int64_t(mi) * M + mi) * NCOL + K4_3] : k[K4_3];
  const T R_eff = vg ? T(0.5) * R : R;
  const T m_eff = vg ? T(0.5) * m : m;
  T wt;
  const T fn = normal_force(k, k43, std::sqrt(R_eff), m_eff, xi, vn, dt, L.normal, L.damping, touch, L.clamp, wt);
  T fx = fn * mx, fy = fn * my, fz = fn * mz;
  if (L.tangential != 0) {
    // the lever x - contact point (wall_pass._tangential)
    const T arm = L.lever_radius ? R : (vg ? T(0.5) * (d + R) : d);
    const T lx = arm * mx, ly = arm * my, lz = arm * mz;
    const T tx = ux - vn * mx - (wy[ii] * lz - wz[ii] * ly);
    const T ty = uy - vn * my - (wz[ii] * lx - wx[ii] * lz);
    const T tz = uz - vn * mz - (wx[ii] * ly - wy[ii] * lx);
    T ft[3];
    if (L.tangential == 1) {
      viscous(tx, ty, tz, std::abs(fn) * k[MU], touch ? wt * k[GAMMA_T] : k[GAMMA_T], ft[0], ft[1], ft[2]);
    } else {  // the spring (contact_laws.h), its increment at the half step with onset "touch"
      T gx = tx, gy = ty, gz = tz;
      if (touch) {
        const T hx = in.hv[ii] - g[HWX], hy = in.hv[N + ii] - g[HWY], hz = in.hv[2 * N + ii] - g[HWZ];
        const T hn = hx * mx + hy * my + hz * mz;
        const T ax = in.hwo[ii], ay = in.hwo[N + ii], az = in.hwo[2 * N + ii];
        gx = hx - hn * mx - (ay * lz - az * ly);
        gy = hy - hn * my - (az * lx - ax * lz);
        gz = hz - hn * mz - (ax * ly - ay * lx);
      }
      history_spring(in.H + (ii * in.WH + in.hw[a]) * 3, mx, my, mz, tx, ty, tz, gx, gy, gz, std::abs(fn) * k[MU], k[K_T],
                     k[GAMMA_T], xi, vn, dt, wt, touch, in.Z + (a * N + ii) * 3, ft);
    }
    fx += ft[0]; fy += ft[1]; fz += ft[2];
    o.tx = -(ly * ft[2] - lz * ft[1]); o.ty = -(lz * ft[0] - lx * ft[2]); o.tz = -(lx * ft[1] - ly * ft[0]);
  }
  o.fx = fx; o.fy = fy; o.fz = fz;
  o.rel = xi / (vg ? sigma : T(2) * sigma);
  o.hit = true;
  return o;
}

}  // namespace jaxdem
