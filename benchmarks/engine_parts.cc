// The compiled engine's parts timed outside JAX, on inputs captured by engine_parts.py.
//
// Usage: engine_parts DIR step|pairs|build|build-run
//   step:  one jaxcreep::relax of the homogeneous engine from the captured start, forced to
//          its captured max_steps at tolerance 0; best of 7, microseconds per FIRE step.
//   pairs: pair_terms<double, int32, false> (the sums of a FIRE step) on the captured start;
//          best of 20 rounds of 200, nanoseconds per listed pair.
//   build: the neighbor-list build (cell_list.h) on the captured start; best of 20 rounds of
//          20, microseconds per build.
//   build-run: the same builds on 20 states of the relaxation in turn (the start and the
//          ends of 19 chunks of max_steps / 20 steps), as the engine's loop meets them: a
//          build repeated on one state runs faster than on a new one.
// DIR holds the raw float64 / int32 arrays written by engine_parts.py. Prints one line:
// the time, and a digest of the result (the same for variants that change no number).
#include <array>
#include <chrono>
#include <cstdio>
#include <string>
#include <vector>

#include "homogeneous.cc"

template <typename X>
static std::vector<X> read(const std::string& path) {
  std::vector<X> out;
  FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) {
    std::fprintf(stderr, "cannot read %s\n", path.c_str());
    std::exit(2);
  }
  X x;
  while (std::fread(&x, sizeof(x), 1, f) == 1) out.push_back(x);
  std::fclose(f);
  return out;
}

template <typename X>
static double digest(const std::vector<X>& v) {
  double h = 0;
  for (X x : v) h = h * 1.0000001 + x;
  return h;
}

static double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: engine_parts DIR step|pairs|build|build-run\n");
    return 2;
  }
  const std::string dir = std::string(argv[1]) + "/", mode = argv[2];
  const auto s0 = read<double>(dir + "s"), q0 = read<double>(dir + "q");
  const auto ref0 = read<double>(dir + "ref"), box_ref0 = read<double>(dir + "box_ref");
  const auto reach = read<double>(dir + "reach"), radii = read<double>(dir + "radii");
  const auto p = read<double>(dir + "p"), k_in = read<double>(dir + "constants");
  const auto idx0 = read<int32_t>(dir + "idx");
  const int64_t n = radii.size(), m = idx0.size() / 2;
  using Terms = HomogeneousTerms<double>;
  // The box of a state, as the engine makes it.
  const auto box_of = [&](const std::vector<double>& s, const std::vector<double>& q) {
    return Terms(*reinterpret_cast<const Terms::Params*>(p.data()), nullptr, n, s.data(),
                 q.data(), nullptr, radii.data())
        .box(q.data());
  };
  const jaxcreep::Box<double> box = box_of(s0, q0);
  const jaxcreep::FireConstants k{static_cast<int64_t>(k_in[0]), static_cast<int64_t>(k_in[1]),
                                  k_in[2], k_in[3], k_in[4], k_in[5], k_in[6], k_in[7],
                                  static_cast<int64_t>(k_in[8]), static_cast<int64_t>(k_in[9]),
                                  static_cast<int64_t>(k_in[10]), static_cast<int64_t>(k_in[11])};
  // The engine's relaxation, advancing the state in place.
  int32_t steps = 0, status = 0, builds = 0;
  auto relax = [&](std::vector<double>& s, std::vector<double>& q, std::vector<double>& ref,
                   std::vector<double>& box_ref, std::vector<int32_t>& idx,
                   const jaxcreep::FireConstants& constants) {
    std::vector<double> info(Terms::kInfo);
    const jaxcreep::Replica<double, int32_t> r{
        s.data(),     q.data(),     nullptr, idx.data(), ref.data(), box_ref.data(),
        reach.data(), radii.data(), nullptr, p.data(),   0,          info.data(),
        &steps,       &status,      &builds};
    jaxcreep::relax<HomogeneousTerms, double, int32_t>(r, n, m, constants);
  };
  if (mode == "pairs") {
    int64_t used = m;
    while (used > 0 && idx0[used - 1] >= n) --used;
    std::vector<double> g(2 * n);
    double g_box[4], best = 1e30;
    for (int round = 0; round < 20; ++round) {
      const auto t0 = std::chrono::steady_clock::now();
      for (int k = 0; k < 200; ++k) {
        pair_terms<double, int32_t, false>(s0.data(), idx0.data(), box.a, box.b, box.c,
                                           radii.data(), p[1], n, m, g.data(), g_box, used);
      }
      best = std::min(best, seconds_since(t0) / 200);
    }
    std::printf("%.3f ns/pair (%lld pairs), digest %.17g %.17g\n", best * 1e9 / used,
                static_cast<long long>(used), digest(g), g_box[1]);
    return 0;
  }
  if (mode == "build" || mode == "build-run") {  // each state in its own box
    std::vector<std::vector<double>> states{s0};
    std::vector<std::array<double, 4>> matrices{{box.a, box.b, 0.0, box.c}};
    if (mode == "build-run") {
      constexpr size_t kStates = 20;  // the start and the ends of kStates - 1 chunks
      auto s = s0, q = q0, ref = ref0, box_ref = box_ref0;
      auto idx = idx0;
      auto chunk = k;
      chunk.max_steps = k.max_steps / kStates;
      while (states.size() < kStates) {
        relax(s, q, ref, box_ref, idx, chunk);
        if (status) {
          std::fprintf(stderr, "build-run: the relaxation stopped with status %d\n", status);
          return 2;
        }
        const auto b = box_of(s, q);
        states.push_back(s);
        matrices.push_back({b.a, b.b, 0.0, b.c});
      }
    }
    auto idx = idx0;
    double best = 1e30;
    int64_t count = 0;
    for (int round = 0; round < 20; ++round) {
      const auto t0 = std::chrono::steady_clock::now();
      for (size_t c = 0; c < 20; ++c) {
        const size_t at = c % states.size();
        count = build(states[at].data(), matrices[at].data(), reach.data(), n, m, idx.data());
      }
      best = std::min(best, seconds_since(t0) / 20);
    }
    std::printf("%.3f us/build (%lld pairs listed), digest %.17g\n", best * 1e6,
                static_cast<long long>(count), digest(idx));
    return 0;
  }
  if (mode != "step") return 2;
  double best = 1e30;
  std::vector<double> s;
  for (int round = 0; round < 7; ++round) {
    s = s0;
    auto q = q0, ref = ref0, box_ref = box_ref0;
    auto idx = idx0;
    const auto t0 = std::chrono::steady_clock::now();
    relax(s, q, ref, box_ref, idx, k);
    best = std::min(best, seconds_since(t0) / std::max(steps, 1));
  }
  std::printf("%.3f us/step (%d steps, %d builds, status %d), digest %.17g\n", best * 1e6, steps,
              builds, status, digest(s));
  return 0;
}
