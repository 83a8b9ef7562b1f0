// Neighbor-list build in a Lees-Edwards box (jax-md's OrderedSparse layout): the binning
// pass shared by the build kernel (neighbors.cc) and the relaxation kernel (shear_fire.cc).
#pragma once
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "round_even.h"

// Cells per side and the cell offsets to search on one axis: at least one reach per cell;
// `span` cells each side, or every cell once when the window covers the axis. Two points
// less than `window` apart (fractional) have cell indices at most ceil(window * cells) apart.
struct Axis {
  int64_t cells, lo, hi;
};

// Cell `c + offset` of an axis, periodic (|offset| < cells: no integer division).
static inline int64_t wrap(int64_t c, int64_t offset, const Axis& ax) {
  if (ax.lo == 0) return offset;  // every cell once
  const int64_t k = c + offset;
  return k < 0 ? k + ax.cells : (k >= ax.cells ? k - ax.cells : k);
}

static Axis axis(double side, double pair_reach, double window) {
  int64_t cells = std::max<int64_t>(1, static_cast<int64_t>(std::floor(side / pair_reach)));
  int64_t span = static_cast<int64_t>(std::ceil(window * cells));
  if (2 * span + 1 >= cells) return {cells, 0, cells - 1};
  return {cells, -span, span};
}

template <typename T>
static int64_t cell_of(T x, int64_t cells) {
  if (!std::isfinite(x)) return 0;
  int64_t k = static_cast<int64_t>(std::floor(x * cells));
  return std::min<int64_t>(std::max<int64_t>(k, 0), cells - 1);
}

template <typename T, typename I>
static int64_t build(const T* s, const T* box, const T* reach, int64_t n, int64_t m, I* idx) {
  const T a = box[0], b = box[1], c = box[3];
  T reach_max = 0;
  for (int64_t i = 0; i < n; ++i) reach_max = std::max(reach_max, reach[i]);
  const double pair_reach = 2.0 * static_cast<double>(reach_max);
  // |c dsy| < r bounds dsy; then |a dsx + b dsy| < r bounds dsx.
  const double wy = std::min(pair_reach / c, 0.5);
  const Axis ay = axis(c, pair_reach, wy);
  const Axis ax = axis(a, pair_reach, (pair_reach + std::abs(b) * wy) / a);

  std::vector<int64_t> cell(n), start(ax.cells * ay.cells + 1, 0), order(n);
  std::vector<int64_t> cx(n), cy(n);
  for (int64_t i = 0; i < n; ++i) {
    cx[i] = cell_of(s[2 * i], ax.cells);
    cy[i] = cell_of(s[2 * i + 1], ay.cells);
    cell[i] = cy[i] * ax.cells + cx[i];
    ++start[cell[i] + 1];
  }
  for (size_t k = 1; k < start.size(); ++k) start[k] += start[k - 1];
  std::vector<int64_t> fill(start.begin(), start.end() - 1);
  for (int64_t i = 0; i < n; ++i) order[fill[cell[i]]++] = i;

  // Candidates are tested without branches (a partner is stored, then kept by advancing the
  // count or not): the outcomes are unpredictable, and mispredictions cost more than the
  // arithmetic. When both axes have a window narrower than the box (any box but a small one),
  // each pair is met once, from the disk whose cell comes first in a half window (the
  // disks after it in its own cell, the cells to its right, the rows above), the disks taken
  // in cell order; otherwise every disk scans the whole window and keeps the partners j > i.
  const bool half = ax.lo != 0 && ay.lo != 0;
  I* out_i = idx;
  I* out_j = idx + m;
  std::vector<int64_t> found(n);
  int64_t count = 0;
  for (int64_t pi = 0; pi < n; ++pi) {
    const int64_t i = half ? order[pi] : pi;
    int64_t kept = 0;
    // The disks at positions p0..p1 - 1 of `order`.
    auto scan = [&](int64_t p0, int64_t p1) {
      for (int64_t p = p0; p < p1; ++p) {
        const int64_t j = order[p];
        T dsx = s[2 * i] - s[2 * j];
        dsx -= round_even(dsx);
        T dsy = s[2 * i + 1] - s[2 * j + 1];
        dsy -= round_even(dsy);
        const T drx = a * dsx + b * dsy, dry = c * dsy;
        const T r = reach[i] + reach[j];
        found[kept] = j;
        kept += (half | (j > i)) & !(drx * drx + dry * dry >= r * r);
      }
    };
    // Cells x0..x1 (fewer than a row, periodic) of a row: the disks of contiguous cells are
    // contiguous in `order`, so one loop per run of cells.
    auto cells = [&](int64_t row, int64_t x0, int64_t x1) {
      if (x1 < x0) return;
      const int64_t k = x0 < 0 ? x0 + ax.cells : (x0 >= ax.cells ? x0 - ax.cells : x0);
      const int64_t end = k + x1 - x0 + 1;
      if (end <= ax.cells) {
        scan(start[row + k], start[row + end]);
      } else {
        scan(start[row + k], start[row + ax.cells]);
        scan(start[row], start[row + end - ax.cells]);
      }
    };
    if (half) {
      const int64_t row = cy[i] * ax.cells;
      scan(pi + 1, start[cell[i] + 1]);
      cells(row, cx[i] + 1, cx[i] + ax.hi);
      for (int64_t dy = 1; dy <= ay.hi; ++dy) {
        cells(wrap(cy[i], dy, ay) * ax.cells, cx[i] + ax.lo, cx[i] + ax.hi);
      }
    } else {
      for (int64_t dy = ay.lo; dy <= ay.hi; ++dy) {
        const int64_t row = wrap(cy[i], dy, ay) * ax.cells;
        if (ax.lo == 0) {
          cells(row, 0, ax.cells - 1);
        } else {
          cells(row, cx[i] + ax.lo, cx[i] + ax.hi);
        }
      }
    }
    for (int64_t q = 0; q < kept; ++q, ++count) {
      if (count < m) {
        out_i[count] = static_cast<I>(std::min(i, found[q]));
        out_j[count] = static_cast<I>(std::max(i, found[q]));
      }
    }
  }
  for (int64_t k = std::min(count, m); k < m; ++k) out_i[k] = out_j[k] = static_cast<I>(n);
  return count;
}
