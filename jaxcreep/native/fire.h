// The compiled relaxation engine: one FIRE 2.0 relaxation of a scene as an XLA FFI custom call
// on the CPU, the rebuild test and the neighbor-list build included, in one loop. The same
// steps as jaxcreep.relax.relax on the scene's relax.System (tested per scene): the XLA loop
// stays the reference and the differentiable path; this is the fast forward path.
//
// The engine is written once, generic over a scene's terms: a class template Terms<T> beside
// the scene (jaxcreep/physics/<scene>.cc) that says what the scene adds to the pair sums:
//   kExtra       extra coordinates q moved by FIRE beside the disks (the Lees-Edwards shift);
//   kDisk        rows of per-disk data (masses, the frozen mask);
//   kCounts      1 if the disks carry integer counts (periodic image counts), else 0;
//   kInfoNames   the info vector's fields, comma-separated; kInfo = count_names(kInfoNames)
//                its length;
//   Params       the traced parameters, a struct of T read from the p buffer, whose field
//                names kParamNames must equal the Python side's (checked at every call;
//                the struct, kParamNames and kInfoNames are checked against the scene's
//                Python classes when it is imported, jaxcreep/native/terms.py);
//   Terms(p, disk, n, s0, q0, counts0, radii)  the relaxation's start;
//   box(q)                                  the box [[a, b], [0, c]] (a and c fixed);
//   dt_start(), dt_max(), v0()              FIRE's steps, the pair energy scale;
//   pairs_done(g_box, box)                  after the pair sums (dU/dB01: the shear stress);
//   finite_extra(q), begin_pass()           before the pass over the disks;
//   disk_force(i, s, counts, dux, duy, fx, fy)  the force on disk i from its pair gradient
//                                           dU/dr_i = (dux, duy);
//   extra_forces(q, fq)                     the generalized forces on q;
//   failure(q, finite, k)                   status bits after an evaluation (not overflow);
//   converged(max_force)                    the end of the relaxation;
//   displace_begin(box), displace_disk(i, s, counts, ex, ey), displace_extra(q, dq);
//   energy(u_pairs, s, counts), write_info(energy, max_force, finite, g_box, box, info)
//                                           (g_box: the full dU/dB of the end state).
// Terms<T> derives from TermsBase<T>, which gives the terms a scene without extra coordinates
// or per-pass bookkeeping does not write (pairs_done, finite_extra, begin_pass,
// extra_forces, displace_begin, displace_extra, energy = the pair energy).
// A scene instantiates its handlers with JAXCREEP_FIRE_ENGINE(name, Terms): symbols
// Fire_<name>_F64I32 etc., registered by jaxcreep.native.
//
// Per replica (vmap_method="broadcast_all": every input has the batch axes):
//   inputs  s (N, 2), q (E,), counts (N or 0,), idx (2, M), ref (N, 2), box_ref (2, 2)
//           [aliased to the outputs of the same name], reach (N,), radii (N,) contact radii,
//           disk (D, N), p (P,), status0 () (nonzero: forces at the start only, no step);
//   outputs s, q, counts, idx, ref, box_ref, info (kInfo,), steps (), status ()
//           (NOT_CONVERGED is the caller's), builds ().
// Attributes: max_steps, r_int, cutoff, FIRE's constants, the status bits to set, and
// param_names. The replicas of a batch are spread over XLA's intra-op thread pool (each
// one's result does not depend on the thread that ran it).
#pragma once
#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <condition_variable>
#include <cstdint>
#include <cstring>
#include <limits>
#include <memory>
#include <mutex>
#include <string_view>
#include <vector>

#include "xla/ffi/api/ffi.h"

#include "cell_list.h"
#include "list_shapes.h"
#include "pair_terms.h"

namespace jaxcreep {

namespace ffi = xla::ffi;

struct FireConstants {
  int64_t max_steps, n_delay;
  double r_int, cutoff, f_inc, f_dec, alpha_start, f_alpha;
  int64_t nan_bit, flowing_bit, overflow_bit, escaped_bit;
};

// The number of comma-separated names in a string ("a,b,c": 3), for kInfo.
constexpr int64_t count_names(const char* names) {
  int64_t count = *names ? 1 : 0;
  for (; *names; ++names) count += *names == ',';
  return count;
}

template <typename T>
struct Box;

// The defaults of the optional terms (see the top of this file).
template <typename T>
struct TermsBase {
  void pairs_done(const T*, const Box<T>&) {}
  bool finite_extra(const T*) const { return true; }
  void begin_pass() {}
  void extra_forces(const T*, T*) const {}
  void displace_begin(const Box<T>&) {}
  void displace_extra(T*, const T*) const {}
  T energy(T u_pairs, const T*, const int32_t*) const { return u_pairs; }
};

template <typename T>
struct Box {
  T a, b, c;  // [[a, b], [0, c]]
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
struct Replica {
  T* s;
  T* q;
  int32_t* counts;
  I* idx;
  T* ref;
  T* box_ref;
  const T *reach, *radii, *disk, *p;
  int32_t status0;
  T* info;
  int32_t *steps, *status, *builds;
};

template <template <typename> class Terms, typename T, typename I>
static void relax(const Replica<T, I>& r, int64_t n, int64_t m, const FireConstants& k) {
  using S = Terms<T>;
  using L = pair_lanes::Lanes<T>;  // a disk's (x, y): the x and y sums as two chains
  constexpr int64_t E = S::kExtra;
  const L zero = {T(0), T(0)};
  const auto& p = *reinterpret_cast<const typename S::Params*>(r.p);
  S terms(p, r.disk, n, r.s, r.q, r.counts, r.radii);
  const T v0 = terms.v0(), dt_max = terms.dt_max();
  T* s = r.s;
  T* q = r.q;
  int32_t* counts = r.counts;
  std::vector<T> v(2 * n, T(0)), f(2 * n), back(2 * n);
  std::array<T, E> vq{}, fq{}, back_q{}, dq{};
  T max_force = 0;
  T fv = 0, ff = 0, vv = 0;  // F.v, F.F and |v + dt' F|^2 (dt' the next step if P > 0)
  bool finite = true, overflow = false;
  int32_t status = r.status0, builds = 0;
  int64_t used = m;  // slots up to the last pair (the native build fills a prefix)
  while (used > 0 && r.idx[used - 1] >= n) --used;
  Box<T> box = terms.box(q);

  // relax.py's refresh (disks.needs_rebuild): rebuild once a disk has moved by u since the
  // build with r_int + 2 |u| >= (1 - e) cutoff, e = |(B - B_ref) B_ref^-1| the box's change;
  // `room` is the |u| that asks for it in the box bx (<= 0: any displacement).
  auto room = [&](const Box<T>& bx) {
    const T ra = r.box_ref[0], rb = r.box_ref[1], rc = r.box_ref[3];
    const T p00 = (bx.a - ra) / ra, p11 = (bx.c - rc) / rc;
    const T p01 = (bx.a - ra) * (-rb / (ra * rc)) + (bx.b - rb) / rc;
    const T e = std::sqrt(p00 * p00 + p01 * p01 + p11 * p11);
    return ((T(1) - e) * T(k.cutoff) - T(k.r_int)) / T(2);
  };
  // The test itself is a pass over the disks, run only when `u_bound`, a bound on the largest
  // |u| kept up step by step, says that a disk may be that far: so the decisions are the
  // test's at every step. After the test `u_bound` is the exact largest |u| (0 after a build).
  T u_bound = 0;
  // An ulp of a fractional coordinate in real units: a + |b| + c <= 3 (a + c) in any box here.
  const T eps = std::numeric_limits<T>::epsilon(), slack = T(32) * eps * (box.a + box.c);
  auto refresh = [&](const Box<T>& bx) {
    const T limit = room(bx);
    T u2 = 0;
    bool far = limit <= 0;
    for (int64_t j = 0; j < 2 * n; j += 2) {
      T dsx = s[j] - r.ref[j];
      dsx -= round_even(dsx);
      T dsy = s[j + 1] - r.ref[j + 1];
      dsy -= round_even(dsy);
      const T ux = bx.a * dsx + bx.b * dsy, uy = bx.c * dsy;
      u2 = std::max(u2, ux * ux + uy * uy);
    }
    far |= std::sqrt(u2) >= limit;
    u_bound = std::sqrt(u2);
    if (!far) return;
    const T matrix[4] = {bx.a, bx.b, T(0), bx.c};
    const int64_t count = build(s, matrix, r.reach, n, m, r.idx);
    overflow |= count > m;
    used = std::min(count, m);
    std::memcpy(r.ref, s, sizeof(T) * 2 * n);
    std::memcpy(r.box_ref, matrix, sizeof(matrix));
    u_bound = 0;
    ++builds;
  };
  // The steps need the forces, not the energy: that is summed once, at the end. Sums run over
  // x and y apart (two chains of additions, not one).
  auto forces = [&](T dt_up) {  // the scene's forces, then its failure bits
    T g_box[4];
    pair_terms<T, I, false>(s, r.idx, box.a, box.b, box.c, r.radii, v0, n, m, f.data(), g_box,
                            used);
    terms.pairs_done(g_box, box);
    T f2 = 0;
    L fv2 = zero, ff2 = zero, vv2 = zero;  // (x, y) lanes
    finite = terms.finite_extra(q);  // a NaN in U is one in the forces too
    terms.begin_pass();
    for (int64_t j = 0; j < 2 * n; j += 2) {
      T fx, fy;
      terms.disk_force(j / 2, s, counts, f[j], f[j + 1], fx, fy);
      f[j] = fx;
      f[j + 1] = fy;
      finite &= std::isfinite(fx) & std::isfinite(fy);
      const L fj = {fx, fy}, vj = pair_lanes::load(v.data() + j);
      const L f_sq = fj * fj;
      f2 = std::max(f2, f_sq[0] + f_sq[1]);
      fv2 += fj * vj;
      ff2 += f_sq;
      const L w = vj + dt_up * fj;
      vv2 += w * w;
    }
    terms.extra_forces(q, fq.data());
    max_force = std::sqrt(f2);
    fv = fv2[0] + fv2[1];
    ff = ff2[0] + ff2[1];
    vv = vv2[0] + vv2[1];
    status |= terms.failure(q, finite, k);
    status |= static_cast<int32_t>(overflow ? k.overflow_bit : 0);
  };
  T dt = terms.dt_start(), alpha = T(k.alpha_start);
  int64_t n_pos = 0, steps = 0;
  // FIRE's next step if P > 0 (what the forces' pass sums |v + dt F|^2 for).
  auto dt_if_up = [&]() {
    return n_pos + 1 > k.n_delay ? std::min(dt * T(k.f_inc), dt_max) : dt;
  };

  refresh(box);
  forces(dt_if_up());
  while (steps < k.max_steps && status == 0 && !terms.converged(max_force)) {
    // relax._fire_update: on P <= 0 half a step back and stop, then the mixed velocity.
    T power = fv;
    for (int64_t e = 0; e < E; ++e) power += fq[e] * vq[e];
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
      for (int64_t j = 0; j < 2 * n; j += 2) {
        back[j] = half_back * v[j];
        back[j + 1] = half_back * v[j + 1];
        v[j] = T(0) + dt * f[j];
        v[j + 1] = T(0) + dt * f[j + 1];
        v2x += v[j] * v[j];
        v2y += v[j + 1] * v[j + 1];
      }
      v2 = v2x + v2y;
    }
    T fq2 = 0, vq2 = 0;
    for (int64_t e = 0; e < E; ++e) {
      back_q[e] = half_back * vq[e];
      vq[e] = (up ? vq[e] : T(0)) + dt * fq[e];
      fq2 += fq[e] * fq[e];
      vq2 += vq[e] * vq[e];
    }
    const T f_norm = std::sqrt(ff + fq2);
    const T mix = alpha * std::sqrt(v2 + vq2) / (f_norm > 0 ? f_norm : T(1));
    for (int64_t e = 0; e < E; ++e) {
      vq[e] = (T(1) - alpha) * vq[e] + mix * fq[e];
      dq[e] = back_q[e] + dt * vq[e];
    }
    // The scene's displace: the disks move in the box before the step (dx = back + dt v);
    // the largest |dx| keeps up the bound on the displacements.
    const Box<T> before = box;
    terms.displace_begin(before);
    terms.displace_extra(q, dq.data());
    box = terms.box(q);
    T dx2 = 0;
    const T keep = T(1) - alpha;
    for (int64_t j = 0; j < 2 * n; j += 2) {
      const L fj = pair_lanes::load(f.data() + j), vj = pair_lanes::load(v.data() + j);
      const L w = up ? vj + dt * fj : vj;
      const L vn = keep * w + mix * fj;
      pair_lanes::store(v.data() + j, vn);
      const L e = (up ? zero : pair_lanes::load(back.data() + j)) + dt * vn;
      const L e_sq = e * e;
      dx2 = std::max(dx2, e_sq[0] + e_sq[1]);
      terms.displace_disk(j / 2, s, counts, e[0], e[1]);
    }
    // |u| after the step <= (1 + d)(|u| before + |dx|): B' B^-1 = 1 + [[0, (b' - b) / c],
    // [0, 0]] (a and c fixed) maps the old displacements and the step into the new box; the
    // margin covers the rounding of the positions (an ulp of a fractional coordinate, times
    // the box) and of b' - b.
    const T d = std::abs(box.b - before.b) / box.c;
    u_bound = (T(1) + d) * (u_bound + std::sqrt(dx2)) * (T(1) + T(8) * eps) + slack;
    if (u_bound >= room(box)) refresh(box);
    forces(dt_if_up());
    ++steps;
  }
  T g_box[4];
  const T u = pair_terms(s, r.idx, box.a, box.b, box.c, r.radii, v0, n, m, f.data(), g_box,
                         used);
  const T energy = terms.energy(u, s, counts);
  terms.write_info(energy, max_force, finite && std::isfinite(energy), g_box, box, r.info);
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
    for (int64_t j; (j = shared->next++) < batch;) {
      fn(j);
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
  if (from != to && count > 0) std::memcpy(to, from, sizeof(T) * count);
}

template <template <typename> class Terms, ffi::DataType F, ffi::DataType I>
static ffi::Error FireImpl(
    ffi::ThreadPool pool, ffi::Buffer<F> s_in, ffi::Buffer<F> q_in, ffi::Buffer<ffi::S32> c_in,
    ffi::Buffer<I> idx_in, ffi::Buffer<F> ref_in, ffi::Buffer<F> box_ref_in,
    ffi::Buffer<F> reach, ffi::Buffer<F> radii, ffi::Buffer<F> disk, ffi::Buffer<F> p,
    ffi::Buffer<ffi::S32> status0, ffi::ResultBuffer<F> s, ffi::ResultBuffer<F> q,
    ffi::ResultBuffer<ffi::S32> counts, ffi::ResultBuffer<I> idx, ffi::ResultBuffer<F> ref,
    ffi::ResultBuffer<F> box_ref, ffi::ResultBuffer<F> info, ffi::ResultBuffer<ffi::S32> steps,
    ffi::ResultBuffer<ffi::S32> status, ffi::ResultBuffer<ffi::S32> builds, int64_t max_steps,
    double r_int, double cutoff, int64_t n_delay, double f_inc, double f_dec, double alpha_start,
    double f_alpha, int64_t nan_bit, int64_t flowing_bit, int64_t overflow_bit,
    int64_t escaped_bit, std::string_view param_names) {
  using T = ffi::NativeType<F>;
  using J = ffi::NativeType<I>;
  using S = Terms<T>;
  if (param_names != std::string_view(S::kParamNames)) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "fire: the parameters passed are not the ones this engine reads");
  }
  int64_t n, m;
  if (!list_shapes(s_in, idx_in, n, m)) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument,
                      "fire: s must be (..., N, 2), idx (..., 2, M)");
  }
  constexpr int64_t P = sizeof(typename S::Params) / sizeof(T);
  const int64_t batch = status0.element_count(), nc = S::kCounts * n;
  if (s_in.element_count() != batch * 2 * n || idx_in.element_count() != batch * 2 * m ||
      q_in.element_count() != batch * S::kExtra || c_in.element_count() != batch * nc ||
      ref_in.element_count() != batch * 2 * n || box_ref_in.element_count() != batch * 4 ||
      reach.element_count() != batch * n || radii.element_count() != batch * n ||
      disk.element_count() != batch * S::kDisk * n || p.element_count() != batch * P ||
      info->element_count() != batch * S::kInfo) {
    return ffi::Error(ffi::ErrorCode::kInvalidArgument, "fire: inconsistent shapes");
  }
  // The aliased outputs start as their inputs (XLA normally hands over the same buffers).
  copy_if_apart(s_in.typed_data(), s->typed_data(), batch * 2 * n);
  copy_if_apart(q_in.typed_data(), q->typed_data(), batch * S::kExtra);
  copy_if_apart(c_in.typed_data(), counts->typed_data(), batch * nc);
  copy_if_apart(idx_in.typed_data(), idx->typed_data(), batch * 2 * m);
  copy_if_apart(ref_in.typed_data(), ref->typed_data(), batch * 2 * n);
  copy_if_apart(box_ref_in.typed_data(), box_ref->typed_data(), batch * 4);
  const FireConstants k{max_steps, n_delay,     r_int,        cutoff,     f_inc,      f_dec,
                        alpha_start, f_alpha, nan_bit, flowing_bit, overflow_bit, escaped_bit};
  for_each_replica(pool, batch, [&](int64_t j) {
    const Replica<T, J> r{s->typed_data() + j * 2 * n,
                          q->typed_data() + j * S::kExtra,
                          counts->typed_data() + j * nc,
                          idx->typed_data() + j * 2 * m,
                          ref->typed_data() + j * 2 * n,
                          box_ref->typed_data() + j * 4,
                          reach.typed_data() + j * n,
                          radii.typed_data() + j * n,
                          disk.typed_data() + j * S::kDisk * n,
                          p.typed_data() + j * P,
                          status0.typed_data()[j],
                          info->typed_data() + j * S::kInfo,
                          steps->typed_data() + j,
                          status->typed_data() + j,
                          builds->typed_data() + j};
    relax<Terms, T, J>(r, n, m, k);
  });
  return ffi::Error::Success();
}

}  // namespace jaxcreep

#define JAXCREEP_FIRE_HANDLER(SYMBOL, TERMS, F, I)                              \
  XLA_FFI_DEFINE_HANDLER_SYMBOL(SYMBOL, (jaxcreep::FireImpl<TERMS, F, I>),      \
                                xla::ffi::Ffi::Bind()                           \
                                    .Ctx<xla::ffi::ThreadPool>()                \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<xla::ffi::S32>>()     \
                                    .Arg<xla::ffi::Buffer<I>>()                 \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<F>>()                 \
                                    .Arg<xla::ffi::Buffer<xla::ffi::S32>>()     \
                                    .Ret<xla::ffi::Buffer<F>>()                 \
                                    .Ret<xla::ffi::Buffer<F>>()                 \
                                    .Ret<xla::ffi::Buffer<xla::ffi::S32>>()     \
                                    .Ret<xla::ffi::Buffer<I>>()                 \
                                    .Ret<xla::ffi::Buffer<F>>()                 \
                                    .Ret<xla::ffi::Buffer<F>>()                 \
                                    .Ret<xla::ffi::Buffer<F>>()                 \
                                    .Ret<xla::ffi::Buffer<xla::ffi::S32>>()     \
                                    .Ret<xla::ffi::Buffer<xla::ffi::S32>>()     \
                                    .Ret<xla::ffi::Buffer<xla::ffi::S32>>()     \
                                    .Attr<int64_t>("max_steps")                 \
                                    .Attr<double>("r_int")                      \
                                    .Attr<double>("cutoff")                     \
                                    .Attr<int64_t>("n_delay")                   \
                                    .Attr<double>("f_inc")                      \
                                    .Attr<double>("f_dec")                      \
                                    .Attr<double>("alpha_start")                \
                                    .Attr<double>("f_alpha")                    \
                                    .Attr<int64_t>("nan_bit")                   \
                                    .Attr<int64_t>("flowing_bit")               \
                                    .Attr<int64_t>("overflow_bit")              \
                                    .Attr<int64_t>("escaped_bit")               \
                                    .Attr<std::string_view>("param_names"));

// The engine's four handlers of one scene: Fire_<NAME>_F64I32, _F64I64, _F32I32, _F32I64.
#define JAXCREEP_FIRE_ENGINE(NAME, TERMS)                                        \
  JAXCREEP_FIRE_HANDLER(Fire_##NAME##_F64I32, TERMS, xla::ffi::F64, xla::ffi::S32) \
  JAXCREEP_FIRE_HANDLER(Fire_##NAME##_F64I64, TERMS, xla::ffi::F64, xla::ffi::S64) \
  JAXCREEP_FIRE_HANDLER(Fire_##NAME##_F32I32, TERMS, xla::ffi::F32, xla::ffi::S32) \
  JAXCREEP_FIRE_HANDLER(Fire_##NAME##_F32I64, TERMS, xla::ffi::F32, xla::ffi::S64)
