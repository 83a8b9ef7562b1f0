// Pair energy and gradients of V = V0 (d - R_i - R_j)^2 on a jax-md OrderedSparse list,
// as an XLA FFI custom call on the CPU: the same arithmetic as the XLA version in
// jaxcreep/disks.py (energy_and_gradients), one pass over the slots.
//
// Inputs: s (N, 2) fractional positions, idx (2, M) pair list (empty slots hold N),
// box (2, 2) upper-triangular, radii (N,), v0 (). Outputs: U (), dU/ds (N, 2), dU/dB (2, 2).
// A contact is "not apart" (!(d2 >= c^2)), so a NaN reaches the energy as in the XLA code.
// Sums run over the slots in order: a list with more empty slots gives identical results.
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "xla/ffi/api/ffi.h"

#include "round_even.h"

namespace ffi = xla::ffi;

template <typename T, typename I>
static void pairs(const T* s, const I* idx, const T* box, const T* radii, T v0, int64_t n,
                  int64_t m, T* u_out, T* g_s, T* g_box) {
  const T b00 = box[0], b01 = box[1], b11 = box[3];
  // The real-space gradient accumulates in g_s, which the last loop turns into dU/ds.
  T* gr = g_s;
  std::fill_n(gr, 2 * n, T(0));
  T u = 0, g00 = 0, g01 = 0, g10 = 0, g11 = 0;
  const I* ii = idx;
  const I* jj = idx + m;
  for (int64_t k = 0; k < m; ++k) {
    const int64_t i = ii[k], j = jj[k];
    if (i >= n) continue;
    T dsx = s[2 * i] - s[2 * j];
    dsx -= round_even(dsx);
    T dsy = s[2 * i + 1] - s[2 * j + 1];
    dsy -= round_even(dsy);
    const T drx = b00 * dsx + b01 * dsy;
    const T dry = b11 * dsy;
    const T d2 = drx * drx + dry * dry;
    const T contact = radii[i] + radii[j];
    if (d2 >= contact * contact) continue;
    const T d = std::sqrt(d2);
    const T overlap = d - contact;
    const T coef = T(2) * v0 * overlap / d;
    const T gx = coef * drx, gy = coef * dry;
    gr[2 * i] += gx;
    gr[2 * i + 1] += gy;
    gr[2 * j] -= gx;
    gr[2 * j + 1] -= gy;
    g00 += gx * dsx;
    g01 += gx * dsy;
    g10 += gy * dsx;
    g11 += gy * dsy;
    u += overlap * overlap;
  }
  for (int64_t a = 0; a < n; ++a) {
    const T gx = gr[2 * a], gy = gr[2 * a + 1];
    g_s[2 * a] = b00 * gx;
    g_s[2 * a + 1] = b01 * gx + b11 * gy;
  }
  *u_out = v0 * u;
  g_box[0] = g00;
  g_box[1] = g01;
  g_box[2] = g10;
  g_box[3] = g11;
}

// A batch of B replicas (vmap_method="broadcast_all": every input has the batch axes) runs
// one after another in the same call; a replica whose `live` is 0 (its result is discarded:
// a finished replica of a vmapped loop) is skipped and gets zeros.
template <ffi::DataType F, ffi::DataType I>
static ffi::Error PairsImpl(ffi::Buffer<F> s, ffi::Buffer<I> idx, ffi::Buffer<F> box,
                            ffi::Buffer<F> radii, ffi::Buffer<F> v0, ffi::Buffer<ffi::S32> live,
                            ffi::ResultBuffer<F> u,
                            ffi::ResultBuffer<F> g_s, ffi::ResultBuffer<F> g_box) {
  const auto sd = s.dimensions();
  const auto id = idx.dimensions();
  if (sd.size() < 2 || sd[sd.size() - 1] != 2 || id.size() < 2 || id[id.size() - 2] != 2) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "pairs: s must be (..., N, 2), idx (..., 2, M)");
  }
  const int64_t n = sd[sd.size() - 2], m = id[id.size() - 1];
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
