// Pair sums of V = V0 (d - R_i - R_j)^2 on a jax-md OrderedSparse list: the loop shared by
// the pair kernel (pairs.cc) and the relaxation kernel (shear_fire.cc).
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>

#include "round_even.h"

// U, the real-space gradient dU/dr (N, 2) into g_r and dU/dB (2, 2) into g_box for the box
// [[a, b], [0, c]]. idx is (2, M), empty slots hold N. A contact is "not apart"
// (!(d2 >= c^2)), so a NaN reaches the energy as in the XLA code. Sums run over the slots in
// order: a list with more empty slots at its end gives identical results, and only the first
// `used` slots are visited (the rest must be empty; -1: all M). With `full` false only g_r and
// dU/dB01 (the shear stress) are summed, and U and the rest of g_box are left out (0): the
// numbers that are summed are the same either way.
template <typename T, typename I, bool full = true>
static T pair_terms(const T* s, const I* idx, T a, T b, T c, const T* radii, T v0, int64_t n,
                    int64_t m, T* g_r, T* g_box, int64_t used = -1) {
  std::fill_n(g_r, 2 * n, T(0));
  T u = 0, g00 = 0, g01 = 0, g10 = 0, g11 = 0;
  const I* ii = idx;
  const I* jj = idx + m;
  for (int64_t k = 0, end = used < 0 ? m : std::min(used, m); k < end; ++k) {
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
    g01 += gx * dsy;
    if (full) {
      g00 += gx * dsx;
      g10 += gy * dsx;
      g11 += gy * dsy;
      u += overlap * overlap;
    }
  }
  g_box[0] = g00;
  g_box[1] = g01;
  g_box[2] = g10;
  g_box[3] = g11;
  return v0 * u;
}
