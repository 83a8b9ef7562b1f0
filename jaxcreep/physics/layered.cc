// The layered scene's terms for the compiled relaxation engine (jaxcreep/native/fire.h): FIRE
// on the fractional positions of a slope in the fixed box diag(l_x, l_y), periodic in x (image
// counts kept), free in y, with a harmonic wall at y = 0, gravity pi R_i^2 (g_x, -g_y) on the
// base radii and a frozen buffer: the same terms as layered.py's System (tested against it
// step for step). No Lees-Edwards shift, no stress feedback.
#include "fire.h"

template <typename T>
struct LayeredTerms : jaxcreep::TermsBase<T> {
  static constexpr int64_t kExtra = 0, kDisk = 2, kCounts = 1;
  // layered.py's Info, field by field.
  static constexpr const char* kInfoNames = "energy,max_force,finite";
  static constexpr int64_t kInfo = jaxcreep::count_names(kInfoNames);
  // layered.py's _Engine, field by field (wall_k = k_w V0).
  struct Params {
    T v0, force_tol, dt_start, dt_max, flow_distance, gx, gy, wall_k, lx, ly;
  };
  static constexpr const char* kParamNames =
      "v0,force_tol,dt_start,dt_max,flow_distance,gx,gy,wall_k,lx,ly";

  const Params& p;
  const T* mass;    // disk row 0: pi R_i^2 with the base radii
  const T* mobile;  // disk row 1: 1 for a mobile disk, 0 for the frozen buffer
  const T* radii;   // contact radii (breathing)
  std::vector<T> x0;  // x fractional coordinates at the start (the flow test)
  std::vector<int32_t> images0;
  T mobile_count = 0, moved = 0;
  bool escaped = false;

  LayeredTerms(const Params& p, const T* disk, int64_t n, const T* s0, const T*,
               const int32_t* counts0, const T* radii)
      : p(p), mass(disk), mobile(disk + n), radii(radii), x0(n), images0(counts0, counts0 + n) {
    for (int64_t i = 0; i < n; ++i) {
      x0[i] = s0[2 * i];
      mobile_count += mobile[i];
    }
  }

  T v0() const { return p.v0; }
  T dt_start() const { return p.dt_start; }
  T dt_max() const { return p.dt_max; }
  jaxcreep::Box<T> box(const T*) const { return {p.lx, T(0), p.ly}; }

  void begin_pass() {
    moved = 0;
    escaped = false;
  }
  // Pairs, the wall k (R_i - y_i)^2 for y_i < R_i (contact radius) and gravity; frozen: 0.
  // The pass also sums the flow test's |x - x0| over the mobile disks and checks y in the box.
  inline void disk_force(int64_t i, const T* s, const int32_t* counts, T dux, T duy, T& fx,
                         T& fy) {
    const T sy = s[2 * i + 1];
    escaped |= (sy < T(0)) | (sy >= T(1));
    if (mobile[i] == T(0)) {
      fx = fy = T(0);
      return;
    }
    const T y = sy * p.ly, r = radii[i];
    const T wall = y < r ? T(2) * p.wall_k * (r - y) : T(0);
    fx = -dux + mass[i] * p.gx;
    fy = -duy - mass[i] * p.gy + wall;
    moved += std::abs((s[2 * i] - x0[i] + T(counts[i] - images0[i])) * p.lx);
  }
  int32_t failure(const T*, bool finite, const jaxcreep::FireConstants& k) const {
    // Macroscopic flow: the mean, not the largest, displacement of the mobile disks.
    const bool flowing = moved / mobile_count > p.flow_distance;
    int64_t bits = finite ? (flowing ? k.flowing_bit : 0) : k.nan_bit;
    bits |= escaped ? k.escaped_bit : 0;
    return static_cast<int32_t>(bits);
  }
  bool converged(T max_force) const { return max_force < p.force_tol; }
  // s += dx / l; x wrapped into [0, 1) with its image count, y free.
  inline void displace_disk(int64_t i, T* s, int32_t* counts, T ex, T ey) const {
    const T x = s[2 * i] + ex / p.lx;
    const T k = std::floor(x);
    s[2 * i] = x - k;
    counts[i] += static_cast<int32_t>(k);
    s[2 * i + 1] += ey / p.ly;
  }
  T energy(T u_pairs, const T* s, const int32_t* counts) const {
    T u = 0;
    for (size_t i = 0; i < x0.size(); ++i) {
      const T x = (s[2 * i] + T(counts[i])) * p.lx, y = s[2 * i + 1] * p.ly, r = radii[i];
      const T wall = y < r ? p.wall_k * (r - y) * (r - y) : T(0);
      u += wall + mass[i] * (p.gy * y - p.gx * x);
    }
    return u_pairs + u;
  }
  void write_info(T energy, T max_force, bool finite, const T*, const jaxcreep::Box<T>&,
                  T* info) const {
    info[0] = energy;
    info[1] = max_force;
    info[2] = finite ? T(1) : T(0);
  }
};

JAXCREEP_FIRE_ENGINE(layered, LayeredTerms)
