// The shapes every kernel checks: positions (..., N, 2) and a pair list (..., 2, M).
#pragma once
#include <cstdint>

// N and M of `s` and `idx` (XLA FFI buffers); false if they are not shaped so.
template <typename S, typename J>
static bool list_shapes(const S& s, const J& idx, int64_t& n, int64_t& m) {
  const auto sd = s.dimensions();
  const auto id = idx.dimensions();
  if (sd.size() < 2 || sd[sd.size() - 1] != 2 || id.size() < 2 || id[id.size() - 2] != 2) {
    return false;
  }
  n = sd[sd.size() - 2];
  m = id[id.size() - 1];
  return true;
}
