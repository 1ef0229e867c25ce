// The neighbour-list rebuild as one XLA FFI kernel (CPU): the list jaxdem/engine/neighbors.py
// makes from jax-md's Dense cell list, built by binning the grains into cells and scanning
// each grain's 27 neighbouring cells, where jax-md's update runs as some tens of XLA
// kernels over (N, 27 x cell capacity) candidates.
//
// In: the grains' box positions (N, 3) (shifted into the cell box, inactive grains parked:
// neighbors.box_positions), the box (3,), the squared cutoff (1,) (cutoff = r_c + skin),
// each sphere's clump (N,) (with has_body).  Out, as neighbors.rebuild then
// pairs_from_dense give them:
//   * the Dense list (N, M): row i holds every j != i with |x_i - x_j|^2 < cutoff^2 in
//     ascending order (jax-md's criterion; jax-md's own row order is that of its cell
//     buffers, which pairs_from_dense sorts away), padded with N, its first M entries;
//   * the largest row count (1,) (a count above M is jax-md's neighbour-list overflow);
//   * the half list i < j (C,) (two spheres of one clump left out), sorted by (i, j), padded
//     with N, and its pair count (1,) (above C: the half list overflowed).
// Cells are at least the cutoff wide, so every neighbour lies in the 27 cells around a
// grain's; there is no cell capacity to overflow.  Under vmap every argument carries a
// leading batch axis (vmap_method "broadcast_all"): each copy is built on its own slice.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

namespace {

template <typename T, ffi::DataType DT>
ffi::Error Rebuild(ffi::Buffer<DT> pos, ffi::Buffer<DT> box, ffi::Buffer<DT> cutoff_sq, ffi::Buffer<ffi::S32> body,
                   ffi::ResultBuffer<ffi::S32> dense, ffi::ResultBuffer<ffi::S32> occupancy,
                   ffi::ResultBuffer<ffi::S32> half_i, ffi::ResultBuffer<ffi::S32> half_j,
                   ffi::ResultBuffer<ffi::S32> n_pairs, int64_t has_body) {
  const auto pd = pos.dimensions();
  if (pd.size() < 2 || pd[pd.size() - 1] != 3) return ffi::Error::InvalidArgument("jaxdem rebuild kernel: positions are not (..., N, 3)");
  const int64_t N = pd[pd.size() - 2];
  const int64_t B = N > 0 ? pos.element_count() / (3 * N) : 1;
  const auto dd = dense->dimensions();
  const int64_t M = dd[dd.size() - 1];
  const int64_t C = half_i->element_count() / B;
  if (box.element_count() != 3 * B || cutoff_sq.element_count() != B || (has_body && body.element_count() != B * N))
    return ffi::Error::InvalidArgument("jaxdem rebuild kernel: inconsistent shapes");
  std::vector<int32_t> head, next(N), cell(N), row;
  for (int64_t b = 0; b < B; ++b) {
    const T* p = pos.typed_data() + b * 3 * N;
    const T* bx = box.typed_data() + 3 * b;
    const T rc2 = cutoff_sq.typed_data()[b];
    const T rc = std::sqrt(rc2);
    const int32_t* bod = has_body ? body.typed_data() + b * N : nullptr;
    int32_t* D = dense->typed_data() + b * N * M;
    int32_t* Hi = half_i->typed_data() + b * C;
    int32_t* Hj = half_j->typed_data() + b * C;
    int64_t nc[3];
    T inv[3];
    for (int d = 0; d < 3; ++d) {  // cells at least the cutoff wide
      nc[d] = std::max<int64_t>(1, int64_t(std::floor(bx[d] / rc)));
      inv[d] = T(nc[d]) / bx[d];
    }
    head.assign(nc[0] * nc[1] * nc[2], -1);
    auto coord = [&](int64_t i, int d) {
      const int64_t c = int64_t(std::floor(p[3 * i + d] * inv[d]));
      return std::min<int64_t>(std::max<int64_t>(c, 0), nc[d] - 1);
    };
    for (int64_t i = N - 1; i >= 0; --i) {  // each cell's grains linked in ascending order
      const int64_t c = (coord(i, 0) * nc[1] + coord(i, 1)) * nc[2] + coord(i, 2);
      cell[i] = int32_t(c);
      next[i] = head[c];
      head[c] = int32_t(i);
    }
    int32_t occ = 0;
    int64_t np_ = 0;
    for (int64_t i = 0; i < N; ++i) {
      row.clear();
      const int64_t c = cell[i];
      const int64_t cx = c / (nc[1] * nc[2]), cy = (c / nc[2]) % nc[1], cz = c % nc[2];
      const T xi = p[3 * i], yi = p[3 * i + 1], zi = p[3 * i + 2];
      for (int64_t ax = std::max<int64_t>(cx - 1, 0); ax <= std::min(cx + 1, nc[0] - 1); ++ax)
        for (int64_t ay = std::max<int64_t>(cy - 1, 0); ay <= std::min(cy + 1, nc[1] - 1); ++ay)
          for (int64_t az = std::max<int64_t>(cz - 1, 0); az <= std::min(cz + 1, nc[2] - 1); ++az)
            for (int32_t j = head[(ax * nc[1] + ay) * nc[2] + az]; j >= 0; j = next[j]) {
              if (j == i) continue;
              const T dx = xi - p[3 * j], dy = yi - p[3 * j + 1], dz = zi - p[3 * j + 2];
              if (dx * dx + dy * dy + dz * dz < rc2) row.push_back(j);
            }
      std::sort(row.begin(), row.end());
      const int64_t n = int64_t(row.size());
      occ = std::max(occ, int32_t(n));
      int32_t* Di = D + i * M;
      for (int64_t k = 0; k < M; ++k) Di[k] = k < n ? row[k] : int32_t(N);
      for (int64_t k = 0; k < n; ++k) {
        const int32_t j = row[k];
        if (j <= i || (bod && bod[i] == bod[j])) continue;
        if (np_ < C) { Hi[np_] = int32_t(i); Hj[np_] = j; }
        ++np_;
      }
    }
    for (int64_t k = np_; k < C; ++k) { Hi[k] = int32_t(N); Hj[k] = int32_t(N); }
    occupancy->typed_data()[b] = occ;
    n_pairs->typed_data()[b] = int32_t(std::min<int64_t>(np_, INT32_MAX));
  }
  return ffi::Error::Success();
}

}  // namespace

#define JAXDEM_REBUILD_BIND(DT)                                                                        \
  ffi::Ffi::Bind()                                                                                     \
      .Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<DT>>().Arg<ffi::Buffer<ffi::S32>>() \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>()            \
      .Ret<ffi::Buffer<ffi::S32>>().Ret<ffi::Buffer<ffi::S32>>()                                       \
      .Attr<int64_t>("has_body")

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemRebuildF64, (Rebuild<double, ffi::F64>), JAXDEM_REBUILD_BIND(ffi::F64));
XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxdemRebuildF32, (Rebuild<float, ffi::F32>), JAXDEM_REBUILD_BIND(ffi::F32));
