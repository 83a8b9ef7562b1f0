// The homogeneous scene's terms for the compiled relaxation engine (jaxcreep/native/fire.h):
// FIRE on the fractional positions and the Lees-Edwards shift of a breathing box at fixed
// shear stress, minimising H = U - w sigma shift (w = l_x a_x / a_y), the same terms as
// homogeneous.py's System (tested against it step for step). No wall, no gravity. With
// shift_free = 0 the shift stays where it is (its force is zero) and only the disks relax:
// the inner relaxation of the slow-shift solver (jaxcreep/slow_shift.py).
#include "fire.h"

template <typename T>
struct HomogeneousTerms : jaxcreep::TermsBase<T> {
  static constexpr int64_t kExtra = 1, kDisk = 0, kCounts = 0;
  // homogeneous.py's Info, field by field.
  static constexpr const char* kInfoNames = "energy,sigma_m,max_force,finite,pressure";
  static constexpr int64_t kInfo = jaxcreep::count_names(kInfoNames);
  // homogeneous.py's _Engine, field by field.
  struct Params {
    T sigma, v0, force_tol, stress_tol, flow_strain, dt_start, dt_max, lx, ly, ax, ay,
        shift_free;
  };
  static constexpr const char* kParamNames =
      "sigma,v0,force_tol,stress_tol,flow_strain,dt_start,dt_max,lx,ly,ax,ay,shift_free";

  const Params& p;
  const T a, c, work, shift0;  // box [[a, ax shift], [0, c]]; dH/dshift = -work (sigma - sigma_m)
  T sigma_m = 0, f_shift = 0, i00 = 0, i01 = 0, i11 = 0;

  HomogeneousTerms(const Params& p, const T*, int64_t, const T*, const T* q0, const int32_t*,
                   const T*)
      : p(p), a(p.ax * p.lx), c(p.ay * p.ly), work(p.lx * p.ax / p.ay), shift0(q0[0]) {}

  T v0() const { return p.v0; }
  T dt_start() const { return p.dt_start; }
  T dt_max() const { return p.dt_max; }
  jaxcreep::Box<T> box(const T* q) const { return {a, p.ax * q[0], c}; }

  void pairs_done(const T* g_box, const jaxcreep::Box<T>&) {
    sigma_m = g_box[1] / a;
    f_shift = p.shift_free * (work * (p.sigma - sigma_m));
  }
  bool finite_extra(const T* q) const { return std::isfinite(q[0]); }
  inline void disk_force(int64_t, const T*, const int32_t*, T dux, T duy, T& fx, T& fy) const {
    fx = -dux;
    fy = -duy;
  }
  void extra_forces(const T*, T* fq) const { fq[0] = f_shift; }
  int32_t failure(const T* q, bool finite, const jaxcreep::FireConstants& k) const {
    const bool flowing = std::abs(q[0] - shift0) > p.flow_strain * p.ly;
    return static_cast<int32_t>(finite ? (flowing ? k.flowing_bit : 0) : k.nan_bit);
  }
  bool converged(T max_force) const {
    return max_force < p.force_tol &&
           (p.shift_free == T(0) || std::abs(sigma_m - p.sigma) < p.stress_tol);
  }
  // s += B^-1 dx in the box before the step, wrapped into [0, 1).
  void displace_begin(const jaxcreep::Box<T>& bx) {
    i00 = T(1) / bx.a;
    i01 = -bx.b / (bx.a * bx.c);
    i11 = T(1) / bx.c;
  }
  void displace_extra(T* q, const T* dq) const { q[0] += dq[0]; }
  inline void displace_disk(int64_t i, T* s, int32_t*, T ex, T ey) const {
    s[2 * i] = jaxcreep::wrap_unit(s[2 * i] + (i00 * ex + i01 * ey));
    s[2 * i + 1] = jaxcreep::wrap_unit(s[2 * i + 1] + i11 * ey);
  }
  // boxes.pressure: P = -(g00 a + g01 b + g11 c) / (2 a c).
  void write_info(T energy, T max_force, bool finite, const T* g_box,
                  const jaxcreep::Box<T>& bx, T* info) const {
    info[0] = energy;
    info[1] = sigma_m;
    info[2] = max_force;
    info[3] = finite ? T(1) : T(0);
    info[4] = -(g_box[0] * bx.a + g_box[1] * bx.b + g_box[3] * bx.c) / (T(2) * bx.a * bx.c);
  }
};

JAXCREEP_FIRE_ENGINE(homogeneous, HomogeneousTerms)
