// Pair sums of V = V0 (d - R_i - R_j)^2 on a jax-md OrderedSparse list: the loop shared by
// the pair kernel (pairs.cc) and the relaxation engine (fire.h).
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>

#include "round_even.h"

namespace pair_lanes {

// Two lanes of T: two pairs side by side, or the (x, y) of one (GCC/Clang vector extensions,
// no intrinsics: SSE2 on x86-64; compilers lower them to scalar code where no vector unit).
template <typename T>
struct LanesOf;
template <>
struct LanesOf<double> {
  typedef double type __attribute__((vector_size(16)));
};
template <>
struct LanesOf<float> {
  typedef float type __attribute__((vector_size(8)));
};
template <typename T>
using Lanes = typename LanesOf<T>::type;

template <typename T>
static inline Lanes<T> sqrt2(Lanes<T> x) {  // one packed square root (compilers fuse the two)
  return Lanes<T>{std::sqrt(x[0]), std::sqrt(x[1])};
}

// The two T at p (any alignment) as lanes, and back.
template <typename T>
static inline Lanes<T> load(const T* p) {
  Lanes<T> out;
  std::memcpy(&out, p, sizeof(out));
  return out;
}

template <typename T>
static inline void store(T* p, Lanes<T> v) {
  std::memcpy(p, &v, sizeof(v));
}

// g[2k, 2k + 1] += xy: one packed read-modify-write of a disk's (x, y).
template <typename T>
static inline void add_xy(T* g, int64_t k, Lanes<T> xy) {
  store(g + 2 * k, load(g + 2 * k) + xy);
}

}  // namespace pair_lanes

// U, the real-space gradient dU/dr (N, 2) into g_r and dU/dB (2, 2) into g_box for the box
// [[a, b], [0, c]]. idx is (2, M), empty slots hold N. A contact is "not apart"
// (!(d2 >= c^2)), so a NaN reaches the energy as in the XLA code. Only the first `used`
// slots are visited (the rest must be empty; -1: all M). With `full` false only g_r and
// dU/dB01 (the shear stress) are summed, and U and the rest of g_box are left out (0).
//
// The slots are taken two at a time in two lanes (the square root and the division of the
// two pairs in one packed instruction each: they share the divider, which bounds the loop),
// the gradients added to g_r in slot order, the same numbers as one slot at a time; the box
// sums and U run in two lanes (two chains of additions) joined at the end. From the first
// empty slot in a second lane on, the slots are taken one at a time.
template <typename T, typename I, bool full = true>
static T pair_terms(const T* s, const I* idx, T a, T b, T c, const T* radii, T v0, int64_t n,
                    int64_t m, T* g_r, T* g_box, int64_t used = -1) {
  using L = pair_lanes::Lanes<T>;
  std::fill_n(g_r, 2 * n, T(0));
  const I* ii = idx;
  const I* jj = idx + m;
  const int64_t end = used < 0 ? m : std::min(used, m);
  const T magic = round_even_magic<T>();
  const L zero = {T(0), T(0)};
  L u2 = zero, g00 = zero, g01 = zero, g10 = zero, g11 = zero;
  int64_t k = 0;
  for (; k + 1 < end; k += 2) {
    const int64_t i0 = ii[k], j0 = jj[k], i1 = ii[k + 1], j1 = jj[k + 1];
    if (i0 >= n || i1 >= n) break;
    L dsx = L{s[2 * i0], s[2 * i1]} - L{s[2 * j0], s[2 * j1]};
    dsx -= (dsx + magic) - magic;
    L dsy = L{s[2 * i0 + 1], s[2 * i1 + 1]} - L{s[2 * j0 + 1], s[2 * j1 + 1]};
    dsy -= (dsy + magic) - magic;
    const L drx = a * dsx + b * dsy;
    const L dry = c * dsy;
    const L d2 = drx * drx + dry * dry;
    const L contact = L{radii[i0], radii[i1]} + L{radii[j0], radii[j1]};
    const auto touch = !(d2 >= contact * contact);
    if (!(touch[0] | touch[1])) continue;
    const L d = pair_lanes::sqrt2<T>(d2);
    const L overlap = d - contact;
    const L coef = touch ? T(2) * v0 * overlap / d : zero;
    const L gx = coef * drx, gy = coef * dry;
    pair_lanes::add_xy<T>(g_r, i0, L{gx[0], gy[0]});
    pair_lanes::add_xy<T>(g_r, j0, -L{gx[0], gy[0]});
    pair_lanes::add_xy<T>(g_r, i1, L{gx[1], gy[1]});
    pair_lanes::add_xy<T>(g_r, j1, -L{gx[1], gy[1]});
    g01 += gx * dsy;
    if (full) {
      g00 += gx * dsx;
      g10 += gy * dsx;
      g11 += gy * dsy;
      u2 += touch ? overlap * overlap : zero;
    }
  }
  T u = u2[0] + u2[1];
  g_box[0] = g00[0] + g00[1];
  g_box[1] = g01[0] + g01[1];
  g_box[2] = g10[0] + g10[1];
  g_box[3] = g11[0] + g11[1];
  for (; k < end; ++k) {
    const int64_t i = ii[k], j = jj[k];
    if (i >= n) continue;
    T dsx = s[2 * i] - s[2 * j];
    dsx -= round_even(dsx);
    T dsy = s[2 * i + 1] - s[2 * j + 1];
    dsy -= round_even(dsy);
    const T drx = a * dsx + b * dsy;
    const T dry = c * dsy;
    const T d2 = drx * drx + dry * dry;
    const T contact = radii[i] + radii[j];
    if (d2 >= contact * contact) continue;
    const T d = std::sqrt(d2);
    const T overlap = d - contact;
    const T coef = T(2) * v0 * overlap / d;
    const T gx = coef * drx, gy = coef * dry;
    g_r[2 * i] += gx;
    g_r[2 * i + 1] += gy;
    g_r[2 * j] -= gx;
    g_r[2 * j + 1] -= gy;
    g_box[1] += gx * dsy;
    if (full) {
      g_box[0] += gx * dsx;
      g_box[2] += gy * dsx;
      g_box[3] += gy * dsy;
      u += overlap * overlap;
    }
  }
  return v0 * u;
}
