// The wall kernel's FFI signature after its context (kernels/wall_kernel.py's ffi_call),
// which the CPU (walls.cc) and CUDA (walls.cu) handlers bind alike, and the one place that
// checks the buffers' shapes and lays them out as copy 0's WallCopy (wall_slot.h).
// Include after xla/ffi/api/ffi.h.

#pragma once

#include "wall_slot.h"

namespace ffi = xla::ffi;

#define JAXDEM_WALL_SIGNATURE(DT)                                                              \
  .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>()                         \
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

namespace jaxdem {

// Copy 0's inputs and the number of copies B (under vmap every argument carries a leading
// batch axis, vmap_method "broadcast_all"); B = 0 where the shapes disagree.
template <typename T, ffi::DataType DT>
WallCopy<T> wall_inputs(ffi::Buffer<DT>& pos, ffi::Buffer<DT>& vel, ffi::Buffer<DT>& omega, ffi::Buffer<DT>& radius,
                        ffi::Buffer<DT>& mass, ffi::Buffer<ffi::PRED>& active, ffi::Buffer<ffi::S32>& material,
                        ffi::Buffer<ffi::U32>& slot_grain, ffi::Buffer<ffi::S32>& start, ffi::Buffer<DT>& geo,
                        ffi::Buffer<ffi::S32>& wall_material, ffi::Buffer<DT>& table, ffi::Buffer<DT>& dt_,
                        ffi::Buffer<DT>& hist, ffi::Buffer<ffi::S32>& hist_wall, ffi::Buffer<DT>& vel_half,
                        ffi::Buffer<DT>& omega_half, ffi::Result<ffi::Buffer<DT>>& on_wall,
                        ffi::Result<ffi::Buffer<DT>>& hist_out, const WallLaws& L, int64_t M, int64_t& B) {
  WallCopy<T> c{};
  B = 0;
  const auto pd = pos.dimensions();
  const int64_t N = pd[pd.size() - 1];
  if (N < 1 || pos.element_count() % (3 * N) != 0) return c;
  const int64_t nb = pos.element_count() / (3 * N);
  const int64_t S = slot_grain.element_count() / nb;
  const int64_t W = wall_material.element_count() / nb;
  const bool spring = L.tangential == 2;
  const int64_t WH = spring ? hist.element_count() / (nb * N * 3) : 0;  // the scene's walls
  const int64_t G = W > 0 ? geo.element_count() / (nb * W) : GEO;  // a row: GEO columns, then polygon vertices
  if (L.tangential > 2 || G < GEO || (G - GEO) % 3 != 0 || radius.element_count() != nb * N ||
      start.element_count() != nb * (W + 1) || geo.element_count() != nb * W * G ||
      table.element_count() != nb * M * M * NCOL || dt_.element_count() != nb ||
      on_wall->element_count() != nb * W * 3 ||
      (spring && (hist.element_count() != nb * N * WH * 3 || hist_wall.element_count() != nb * W ||
                  hist_out->element_count() != nb * W * N * 3 || S != W * N)) ||
      (spring && L.touch && (vel_half.element_count() != nb * 3 * N || omega_half.element_count() != nb * 3 * N)))
    return c;
  c = WallCopy<T>{pos.typed_data(), vel.typed_data(), omega.typed_data(), radius.typed_data(), mass.typed_data(),
                  active.typed_data(), material.typed_data(), slot_grain.typed_data(), start.typed_data(),
                  geo.typed_data(), wall_material.typed_data(), table.typed_data(), dt_.typed_data(),
                  hist.typed_data(), hist_wall.typed_data(), vel_half.typed_data(), omega_half.typed_data(),
                  hist_out->typed_data(), N, M, W, S, WH, G, T(0)};
  B = nb;
  return c;
}

}  // namespace jaxdem
