// Pair energy and gradients of V = V0 (d - R_i - R_j)^2 on a jax-md OrderedSparse list,
// as an XLA FFI custom call on the CPU: the same arithmetic as the XLA version in
// jaxcreep/disks.py (energy_and_gradients), one pass over the slots.
//
// Inputs: s (N, 2) fractional positions, idx (2, M) pair list (empty slots hold N),
// box (2, 2) upper-triangular, radii (N,), v0 (). Outputs: U (), dU/ds (N, 2), dU/dB (2, 2).
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "xla/ffi/api/ffi.h"

#include "list_shapes.h"
#include "pair_terms.h"

namespace ffi = xla::ffi;

template <typename T, typename I>
static void pairs(const T* s, const I* idx, const T* box, const T* radii, T v0, int64_t n,
                  int64_t m, T* u_out, T* g_s, T* g_box) {
  const T b00 = box[0], b01 = box[1], b11 = box[3];
  // The real-space gradient accumulates in g_s, which the last loop turns into dU/ds.
  *u_out = pair_terms(s, idx, b00, b01, b11, radii, v0, n, m, g_s, g_box);
  for (int64_t a = 0; a < n; ++a) {
    const T gx = g_s[2 * a], gy = g_s[2 * a + 1];
    g_s[2 * a] = b00 * gx;
    g_s[2 * a + 1] = b01 * gx + b11 * gy;
  }
}

// A batch of B replicas (vmap_method="broadcast_all": every input has the batch axes) runs
// one after another in the same call; a replica whose `live` is 0 (its result is discarded:
// a finished replica of a vmapped loop) is skipped and gets zeros.
template <ffi::DataType F, ffi::DataType I>
static ffi::Error PairsImpl(ffi::Buffer<F> s, ffi::Buffer<I> idx, ffi::Buffer<F> box,
                            ffi::Buffer<F> radii, ffi::Buffer<F> v0, ffi::Buffer<ffi::S32> live,
                            ffi::ResultBuffer<F> u,
                            ffi::ResultBuffer<F> g_s, ffi::ResultBuffer<F> g_box) {
  int64_t n, m;
  if (!list_shapes(s, idx, n, m)) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "pairs: s must be (..., N, 2), idx (..., 2, M)");
  }
  const int64_t batch = v0.element_count();
  if (s.element_count() != batch * n * 2 || idx.element_count() != batch * 2 * m ||
      radii.element_count() != batch * n || box.element_count() != batch * 4 ||
      live.element_count() != batch) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "pairs: inconsistent batch axes");
  }
  for (int64_t r = 0; r < batch; ++r) {
    if (!live.typed_data()[r]) {
      u->typed_data()[r] = 0;
      std::fill_n(g_s->typed_data() + r * 2 * n, 2 * n, 0);
      std::fill_n(g_box->typed_data() + r * 4, 4, 0);
      continue;
    }
    pairs(s.typed_data() + r * 2 * n, idx.typed_data() + r * 2 * m, box.typed_data() + r * 4,
          radii.typed_data() + r * n, v0.typed_data()[r], n, m, u->typed_data() + r,
          g_s->typed_data() + r * 2 * n, g_box->typed_data() + r * 4);
  }
  return ffi::Error::Success();
}

#define JAXCREEP_PAIRS(NAME, F, I)                                                        \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(NAME, (PairsImpl<F, I>),                                  \
                                ffi::Ffi::Bind()                                          \
                                    .Arg<ffi::Buffer<F>>()                                \
                                    .Arg<ffi::Buffer<I>>()                                \
                                    .Arg<ffi::Buffer<F>>()                                \
                                    .Arg<ffi::Buffer<F>>()                                \
                                    .Arg<ffi::Buffer<F>>()                                \
                                    .Arg<ffi::Buffer<ffi::S32>>()                         \
                                    .Ret<ffi::Buffer<F>>()                                \
                                    .Ret<ffi::Buffer<F>>()                                \
                                    .Ret<ffi::Buffer<F>>());

JAXCREEP_PAIRS(PairsF64I32, ffi::F64, ffi::S32)
JAXCREEP_PAIRS(PairsF64I64, ffi::F64, ffi::S64)
JAXCREEP_PAIRS(PairsF32I32, ffi::F32, ffi::S32)
JAXCREEP_PAIRS(PairsF32I64, ffi::F32, ffi::S64)
