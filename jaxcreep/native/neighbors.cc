// Neighbor-list build for a Lees-Edwards box in the jax-md OrderedSparse format, as an XLA
// FFI custom call on the CPU: the work of jax-md's cell-list update in one binning pass.
//
// Inputs: s (N, 2) fractional positions, box (2, 2) upper-triangular [[a, b], [0, c]],
// reach (N,) per-disk reach. Outputs: idx (2, M) with the pairs i < j whose minimum-image
// distance |B wrap(s_i - s_j)| (wrap: round each component, as the pair kernel) is below
// reach_i + reach_j, empty slots holding N; count () the number of such pairs (> M means
// the list overflowed and holds the first M). Pairs are written as (min, max) in the order the
// disks are met (cell by cell, or by index in a box too small for a half window; see
// cell_list.h), then of the cells around each, then of the disks in a cell: the same list
// whatever M. A pair with a non-finite distance is written (a NaN position reaches the
// energy, where the solver detects it).
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "xla/ffi/api/ffi.h"

#include "list_shapes.h"
#include "cell_list.h"

namespace ffi = xla::ffi;

// A batch of B replicas (vmap_method="broadcast_all": every input has the batch axes) runs
// one after another; a replica whose `need` is 0 keeps its list (idx is aliased to the
// input list) and reports count 0.
template <ffi::DataType F, ffi::DataType I>
static ffi::Error BuildImpl(ffi::Buffer<F> s, ffi::Buffer<F> box, ffi::Buffer<F> reach,
                            ffi::Buffer<ffi::S32> need, ffi::Buffer<I> idx_in,
                            ffi::ResultBuffer<I> idx, ffi::ResultBuffer<ffi::S32> count) {
  int64_t n, m;
  if (!list_shapes(s, *idx, n, m)) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "build: s must be (..., N, 2), idx (..., 2, M)");
  }
  const int64_t batch = need.element_count();
  if (s.element_count() != batch * n * 2 || idx->element_count() != batch * 2 * m) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "build: inconsistent batch axes");
  }
  for (int64_t r = 0; r < batch; ++r) {
    int64_t total = 0;
    if (need.typed_data()[r]) {
      total = build(s.typed_data() + r * 2 * n, box.typed_data() + r * 4,
                    reach.typed_data() + r * n, n, m, idx->typed_data() + r * 2 * m);
    }
    count->typed_data()[r] = static_cast<int32_t>(std::min<int64_t>(total, INT32_MAX));
  }
  return ffi::Error::Success();
}

#define JAXCREEP_BUILD(NAME, F, I)                                                        \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(NAME, (BuildImpl<F, I>),                                  \
                                ffi::Ffi::Bind()                                          \
                                    .Arg<ffi::Buffer<F>>()                                \
                                    .Arg<ffi::Buffer<F>>()                                \
                                    .Arg<ffi::Buffer<F>>()                                \
                                    .Arg<ffi::Buffer<ffi::S32>>()                         \
                                    .Arg<ffi::Buffer<I>>()                                \
                                    .Ret<ffi::Buffer<I>>()                                \
                                    .Ret<ffi::Buffer<ffi::S32>>());

JAXCREEP_BUILD(BuildF64I32, ffi::F64, ffi::S32)
JAXCREEP_BUILD(BuildF64I64, ffi::F64, ffi::S64)
JAXCREEP_BUILD(BuildF32I32, ffi::F32, ffi::S32)
JAXCREEP_BUILD(BuildF32I64, ffi::F32, ffi::S64)
