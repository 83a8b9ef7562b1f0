// One quasistatic relaxation of the homogeneous scene (jaxcreep/scenes/homogeneous.py) as an
// XLA FFI custom call on the CPU: FIRE 2.0 on the fractional positions and the Lees-Edwards
// shift, the rebuild test and the neighbor-list build, all in one loop. The same steps as
// relax.fire_relax on the scene's relax.System (tested against it): the XLA version stays
// the reference and the differentiable path; this one is the fast forward path.
//
// Per replica (vmap_method="broadcast_all": every input has the batch axes):
//   inputs  s (N, 2), shift (), idx (2, M), ref (N, 2), box_ref (2, 2) [aliased to the
//           outputs of the same name], reach (N,), radii (N,), lengths (2,), stretch (2,),
//           p (8,) = sigma, V0, force_tol, stress_tol, flow_strain, dt_start, dt_max, shift0,
//           status0 () (nonzero: forces at the start only, no step);
//   outputs s, shift, idx, ref, box_ref, info (4,) = U, sigma_m, max|F|, finite,
//           steps (), status () (NOT_CONVERGED is the caller's), builds ().
// Attributes: max_steps, r_int, cutoff, FIRE's constants, and the status bits to set.
// The replicas of a batch are spread over XLA's intra-op thread pool (each one's result
// does not depend on the thread that ran it).
#include <algorithm>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <vector>

#include "xla/ffi/api/ffi.h"

#include "list_shapes.h"
#include "cell_list.h"
#include "pair_terms.h"

namespace ffi = xla::ffi;

struct Constants {
  int64_t max_steps, n_delay;
  double r_int, cutoff, f_inc, f_dec, alpha_start, f_alpha;
  int64_t nan_bit, flowing_bit, overflow_bit;
};

template <typename T, typename I>
struct Replica {
  T* s;
  T* shift;
  I* idx;
  T* ref;
  T* box_ref;
  const T *reach, *radii, *lengths, *stretch, *p;
  int32_t status0;
  T* info;
  int32_t *steps, *status, *builds;
};

// x - floor(x), the same number (+0 for -0 too), without floor's library call for the usual
// -1 <= x < 2.
template <typename T>
static inline T wrap_unit(T x) {
  if (x >= T(0) && x < T(1)) return x + T(0);
  if (x < T(0) && x >= T(-1)) return x + T(1);
  if (x >= T(1) && x < T(2)) return x - T(1);
  return x - std::floor(x);
}

template <typename T, typename I>
static void relax(const Replica<T, I>& r, int64_t n, int64_t m, const Constants& k) {
  const T lx = r.lengths[0], ly = r.lengths[1], ax = r.stretch[0], ay = r.stretch[1];
  const T sigma = r.p[0], v0 = r.p[1], force_tol = r.p[2], stress_tol = r.p[3];
  const T flow_strain = r.p[4], dt_max = r.p[6], shift0 = r.p[7];
  const T a = ax * lx, c = ay * ly, work = lx * ax / ay;  // box [[a, ax shift], [0, c]]
  T* s = r.s;
  T shift = *r.shift;
  std::vector<T> v(2 * n, T(0)), f(2 * n), back(2 * n);
  T v_shift = 0, f_shift = 0, sigma_m = 0, max_force = 0;
  T fv = 0, ff = 0, vv = 0;  // F.v, F.F and |v + dt' F|^2 (dt' the next step if P > 0)
  bool finite = true, overflow = false;
  int32_t status = r.status0, builds = 0;
  int64_t used = m;  // slots up to the last pair (the native build fills a prefix)
  while (used > 0 && r.idx[used - 1] >= n) --used;

  // disks.needs_rebuild: rebuild once a disk has moved by u since the build with
  // r_int + 2 |u| >= (1 - e) cutoff, e = |(B - B_ref) B_ref^-1| the box's change; `room`
  // is the |u| that asks for it in the box [[a, b], [0, c]] (<= 0: any displacement).
  auto room = [&](T b) {
    const T ra = r.box_ref[0], rb = r.box_ref[1], rc = r.box_ref[3];
    const T p00 = (a - ra) / ra, p11 = (c - rc) / rc;
    const T p01 = (a - ra) * (-rb / (ra * rc)) + (b - rb) / rc;
    const T e = std::sqrt(p00 * p00 + p01 * p01 + p11 * p11);
    return ((T(1) - e) * T(k.cutoff) - T(k.r_int)) / T(2);
  };
  // The test itself is a pass over the disks, run only when `u_bound`, a bound on the largest
  // |u| kept up step by step, says that a disk may be that far: so the decisions are the
  // test's at every step. After the test `u_bound` is the exact largest |u| (0 after a build).
  T u_bound = 0;
  // An ulp of a fractional coordinate in real units: a + |b| + c <= 3 (a + c) in any box here.
  const T eps = std::numeric_limits<T>::epsilon(), slack = T(32) * eps * (a + c);
  auto refresh = [&](T b) {
    const T limit = room(b);
    T u2 = 0;
    bool far = limit <= 0;
    for (int64_t q = 0; q < 2 * n; q += 2) {
      T dsx = s[q] - r.ref[q];
      dsx -= round_even(dsx);
      T dsy = s[q + 1] - r.ref[q + 1];
      dsy -= round_even(dsy);
      const T ux = a * dsx + b * dsy, uy = c * dsy;
      u2 = std::max(u2, ux * ux + uy * uy);
    }
    far |= std::sqrt(u2) >= limit;
    u_bound = std::sqrt(u2);
    if (!far) return;
    const T box[4] = {a, b, T(0), c};
    const int64_t count = build(s, box, r.reach, n, m, r.idx);
    overflow |= count > m;
    used = std::min(count, m);
    std::memcpy(r.ref, s, sizeof(T) * 2 * n);
    std::memcpy(r.box_ref, box, sizeof(box));
    u_bound = 0;
    ++builds;
  };
  // The steps need the forces and the stress, not the energy: that is summed once, at the end.
  // Sums run over x and y apart (two chains of additions, not one).
  auto forces = [&](T dt_up) {  // the scene's forces and Info, then its failure bits
    T g_box[4];
    pair_terms<T, I, false>(s, r.idx, a, ax * shift, c, r.radii, v0, n, m, f.data(), g_box, used);
    sigma_m = g_box[1] / a;
    f_shift = work * (sigma - sigma_m);
    T f2 = 0, fvx = 0, fvy = 0, ffx = 0, ffy = 0, vvx = 0, vvy = 0;
    finite = std::isfinite(shift);  // a NaN in U is one in the forces too
    for (int64_t q = 0; q < 2 * n; q += 2) {
      const T fx = -f[q], fy = -f[q + 1];
      f[q] = fx;
      f[q + 1] = fy;
      finite &= std::isfinite(fx) & std::isfinite(fy);
      f2 = std::max(f2, fx * fx + fy * fy);
      fvx += fx * v[q];
      fvy += fy * v[q + 1];
      ffx += fx * fx;
      ffy += fy * fy;
      const T wx = v[q] + dt_up * fx, wy = v[q + 1] + dt_up * fy;
      vvx += wx * wx;
      vvy += wy * wy;
    }
    max_force = std::sqrt(f2);
    fv = fvx + fvy;
    ff = ffx + ffy;
    vv = vvx + vvy;
    const bool flowing = std::abs(shift - shift0) > flow_strain * ly;
    status |= static_cast<int32_t>(finite ? (flowing ? k.flowing_bit : 0) : k.nan_bit);
    status |= static_cast<int32_t>(overflow ? k.overflow_bit : 0);
  };
  auto converged = [&]() {
    return max_force < force_tol && std::abs(sigma_m - sigma) < stress_tol;
  };
  T dt = r.p[5], alpha = T(k.alpha_start);
  int64_t n_pos = 0, steps = 0;
  // FIRE's next step if P > 0 (what the forces' pass sums |v + dt F|^2 for).
  auto dt_if_up = [&]() {
    return n_pos + 1 > k.n_delay ? std::min(dt * T(k.f_inc), dt_max) : dt;
  };

  refresh(ax * shift);
  forces(dt_if_up());
  while (steps < k.max_steps && status == 0 && !converged()) {
    // relax._fire_update: on P <= 0 half a step back and stop, then the mixed velocity.
    const T power = fv + f_shift * v_shift;
    const bool up = power > 0;
    const T dt_up = dt_if_up();
    n_pos = up ? n_pos + 1 : 0;
    const bool grow = up && n_pos > k.n_delay;
    const T dt_new = up ? dt_up : dt * T(k.f_dec);
    alpha = grow ? alpha * T(k.f_alpha) : (up ? alpha : T(k.alpha_start));
    const T half_back = up ? T(0) : T(-0.5) * dt;
    dt = dt_new;
    T v2 = vv;  // |v|^2 after v = v + dt F, summed by the forces' pass when P > 0
    if (!up) {  // v = 0 + dt F, and the half step back
      T v2x = 0, v2y = 0;
      for (int64_t q = 0; q < 2 * n; q += 2) {
        back[q] = half_back * v[q];
        back[q + 1] = half_back * v[q + 1];
        v[q] = T(0) + dt * f[q];
        v[q + 1] = T(0) + dt * f[q + 1];
        v2x += v[q] * v[q];
        v2y += v[q + 1] * v[q + 1];
      }
      v2 = v2x + v2y;
    }
    const T back_shift = half_back * v_shift;
    v_shift = (up ? v_shift : T(0)) + dt * f_shift;
    const T f_norm = std::sqrt(ff + f_shift * f_shift);
    const T mix = alpha * std::sqrt(v2 + v_shift * v_shift) / (f_norm > 0 ? f_norm : T(1));
    v_shift = (T(1) - alpha) * v_shift + mix * f_shift;
    // The scene's displace: s += B^-1 dx in the box before the step (dx = back + dt v),
    // wrapped into [0, 1); the largest |dx| keeps up the bound on the displacements.
    const T b = ax * shift;
    const T i00 = T(1) / a, i01 = -b / (a * c), i11 = T(1) / c;
    const T d_shift = back_shift + dt * v_shift;
    shift += d_shift;
    T dx2 = 0;
    for (int64_t q = 0; q < 2 * n; q += 2) {
      const T wx = up ? v[q] + dt * f[q] : v[q];
      const T wy = up ? v[q + 1] + dt * f[q + 1] : v[q + 1];
      const T vx = (T(1) - alpha) * wx + mix * f[q];
      const T vy = (T(1) - alpha) * wy + mix * f[q + 1];
      v[q] = vx;
      v[q + 1] = vy;
      const T ex = (up ? T(0) : back[q]) + dt * vx, ey = (up ? T(0) : back[q + 1]) + dt * vy;
      dx2 = std::max(dx2, ex * ex + ey * ey);
      s[q] = wrap_unit(s[q] + (i00 * ex + i01 * ey));
      s[q + 1] = wrap_unit(s[q + 1] + i11 * ey);
    }
    // |u| after the step <= (1 + d)(|u| before + |dx|): B' B^-1 = 1 + [[0, ax d_shift / c],
    // [0, 0]] maps the old displacements and the step into the new box; the margin covers
    // the rounding of the positions (an ulp of a fractional coordinate, times the box).
    const T d = std::abs(ax * d_shift) / c;
    u_bound = (T(1) + d) * (u_bound + std::sqrt(dx2)) * (T(1) + T(8) * eps) + slack;
    if (u_bound >= room(ax * shift)) refresh(ax * shift);
    forces(dt_if_up());
    ++steps;
  }
  T g_box[4];
  const T u = pair_terms(s, r.idx, a, ax * shift, c, r.radii, v0, n, m, f.data(), g_box, used);
  *r.shift = shift;
  r.info[0] = u;
  r.info[1] = sigma_m;
  r.info[2] = max_force;
  r.info[3] = finite && std::isfinite(u) ? T(1) : T(0);
  *r.steps = static_cast<int32_t>(steps);
  *r.status = status;
  *r.builds = builds;
}

// fn(0), ..., fn(batch - 1) on the calling thread and up to num_threads - 1 helpers of the
// pool, each index claimed once. A helper that starts late finds nothing left and touches
// nothing but the shared counters, so the caller only waits for the claimed work.
template <typename F>
static void for_each_replica(ffi::ThreadPool& pool, int64_t batch, const F& fn) {
  struct Shared {
    std::atomic<int64_t> next{0}, done{0};
    std::mutex mu;
    std::condition_variable cv;
  };
  auto shared = std::make_shared<Shared>();
  auto work = [shared, batch, &fn]() {
    for (int64_t q; (q = shared->next++) < batch;) {
      fn(q);
      if (++shared->done == batch) {
        std::lock_guard<std::mutex> lock(shared->mu);
        shared->cv.notify_all();
      }
    }
  };
  const int64_t helpers = std::min<int64_t>(batch, std::max<int64_t>(pool.num_threads(), 1)) - 1;
  for (int64_t h = 0; h < helpers; ++h) pool.Schedule([work]() { work(); });
  work();
  std::unique_lock<std::mutex> lock(shared->mu);
  shared->cv.wait(lock, [&]() { return shared->done.load() == batch; });
}

template <typename T>
static void copy_if_apart(const T* from, T* to, int64_t count) {
  if (from != to) std::memcpy(to, from, sizeof(T) * count);
}

template <ffi::DataType F, ffi::DataType I>
static ffi::Error ShearFireImpl(
    ffi::ThreadPool pool, ffi::Buffer<F> s_in, ffi::Buffer<F> shift_in, ffi::Buffer<I> idx_in,
    ffi::Buffer<F> ref_in, ffi::Buffer<F> box_ref_in, ffi::Buffer<F> reach, ffi::Buffer<F> radii,
    ffi::Buffer<F> lengths, ffi::Buffer<F> stretch, ffi::Buffer<F> p,
    ffi::Buffer<ffi::S32> status0, ffi::ResultBuffer<F> s, ffi::ResultBuffer<F> shift,
    ffi::ResultBuffer<I> idx, ffi::ResultBuffer<F> ref, ffi::ResultBuffer<F> box_ref,
    ffi::ResultBuffer<F> info, ffi::ResultBuffer<ffi::S32> steps,
    ffi::ResultBuffer<ffi::S32> status, ffi::ResultBuffer<ffi::S32> builds, int64_t max_steps,
    double r_int, double cutoff, int64_t n_delay, double f_inc, double f_dec, double alpha_start,
    double f_alpha, int64_t nan_bit, int64_t flowing_bit, int64_t overflow_bit) {
  using T = ffi::NativeType<F>;
  using J = ffi::NativeType<I>;
  int64_t n, m;
  if (!list_shapes(s_in, idx_in, n, m)) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "shear_fire: s must be (..., N, 2), idx (..., 2, M)");
  }
  const int64_t batch = status0.element_count();
  if (s_in.element_count() != batch * 2 * n || idx_in.element_count() != batch * 2 * m ||
      ref_in.element_count() != batch * 2 * n || box_ref_in.element_count() != batch * 4 ||
      reach.element_count() != batch * n || radii.element_count() != batch * n ||
      lengths.element_count() != batch * 2 || stretch.element_count() != batch * 2 ||
      p.element_count() != batch * 8 || shift_in.element_count() != batch) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "shear_fire: inconsistent batch axes");
  }
  // The aliased outputs start as their inputs (XLA normally hands over the same buffers).
  copy_if_apart(s_in.typed_data(), s->typed_data(), batch * 2 * n);
  copy_if_apart(shift_in.typed_data(), shift->typed_data(), batch);
  copy_if_apart(idx_in.typed_data(), idx->typed_data(), batch * 2 * m);
  copy_if_apart(ref_in.typed_data(), ref->typed_data(), batch * 2 * n);
  copy_if_apart(box_ref_in.typed_data(), box_ref->typed_data(), batch * 4);
  const Constants k{max_steps, n_delay,     r_int,   cutoff,      f_inc,       f_dec,
                    alpha_start, f_alpha, nan_bit, flowing_bit, overflow_bit};
  for_each_replica(pool, batch, [&](int64_t q) {
    const Replica<T, J> r{s->typed_data() + q * 2 * n,   shift->typed_data() + q,
                          idx->typed_data() + q * 2 * m, ref->typed_data() + q * 2 * n,
                          box_ref->typed_data() + q * 4, reach.typed_data() + q * n,
                          radii.typed_data() + q * n,    lengths.typed_data() + q * 2,
                          stretch.typed_data() + q * 2,  p.typed_data() + q * 8,
                          status0.typed_data()[q],       info->typed_data() + q * 4,
                          steps->typed_data() + q,       status->typed_data() + q,
                          builds->typed_data() + q};
    relax(r, n, m, k);
  });
  return ffi::Error::Success();
}

#define JAXCREEP_SHEAR_FIRE(NAME, F, I)                   \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(NAME, (ShearFireImpl<F, I>), \
                                ffi::Ffi::Bind()          \
                                    .Ctx<ffi::ThreadPool>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<I>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<F>>() \
                                    .Arg<ffi::Buffer<ffi::S32>>() \
                                    .Ret<ffi::Buffer<F>>() \
                                    .Ret<ffi::Buffer<F>>() \
                                    .Ret<ffi::Buffer<I>>() \
                                    .Ret<ffi::Buffer<F>>() \
                                    .Ret<ffi::Buffer<F>>() \
                                    .Ret<ffi::Buffer<F>>() \
                                    .Ret<ffi::Buffer<ffi::S32>>() \
                                    .Ret<ffi::Buffer<ffi::S32>>() \
                                    .Ret<ffi::Buffer<ffi::S32>>() \
                                    .Attr<int64_t>("max_steps") \
                                    .Attr<double>("r_int") \
                                    .Attr<double>("cutoff") \
                                    .Attr<int64_t>("n_delay") \
                                    .Attr<double>("f_inc") \
                                    .Attr<double>("f_dec") \
                                    .Attr<double>("alpha_start") \
                                    .Attr<double>("f_alpha") \
                                    .Attr<int64_t>("nan_bit") \
                                    .Attr<int64_t>("flowing_bit") \
                                    .Attr<int64_t>("overflow_bit"));

JAXCREEP_SHEAR_FIRE(ShearFireF64I32, ffi::F64, ffi::S32)
JAXCREEP_SHEAR_FIRE(ShearFireF64I64, ffi::F64, ffi::S64)
JAXCREEP_SHEAR_FIRE(ShearFireF32I32, ffi::F32, ffi::S32)
JAXCREEP_SHEAR_FIRE(ShearFireF32I64, ffi::F32, ffi::S64)
