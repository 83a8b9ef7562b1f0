// Round to nearest, ties to even, as jnp.round: adding and removing 1.5 * 2^(digits - 1)
// rounds in the FPU's default mode with no libm call (|x| < 1 here; without -ffast-math
// the compiler may not fold the pair away).
#pragma once
#include <limits>

template <typename T>
static constexpr T round_even_magic() {
  return T(1.5) * T(1ull << (std::numeric_limits<T>::digits - 1));
}

template <typename T>
static inline T round_even(T x) {
  const T magic = round_even_magic<T>();
  return (x + magic) - magic;
}
