"""Solver throughput: FIRE steps per second by N, and vmapped batches against sequential runs.

Usage:
  python benchmarks/throughput.py steps [--sizes 500 2000 8000 32000] [--steps 1000]
  python benchmarks/throughput.py batch [--n 500] [--batches 1 4 16 64] [--increments 5]
  python benchmarks/throughput.py profile [--profile-n 2000]
  python benchmarks/throughput.py            # steps and batch, with the defaults

steps: each N runs in its own process (so that the peak resident memory is
that N's): a relaxed packing (for N > 2000, k x k copies of the relaxed
N = 2000 packing, itself an equilibrium of the larger periodic box), then
one relaxation forced to take exactly ``--steps`` FIRE steps (tolerance 0) at
sigma = 0.004 on a breathing stage 1.03. Compile time is reported apart; the
step time is the best of three runs. float32 rows show speed only (float32
cannot reach the default tolerances). For N <= 2000 also the wall time of one
quasistatic cycle at the defaults.

profile: where a FIRE step of the steps table spends its time: the pair
sums and one neighbor-list build (each run many times inside one compiled
loop), the parts of the XLA loop (the scene's forces, the rebuild test,
FIRE's update and displacement), and the whole step with its number of
builds in 1000 steps, for the XLA loop and for the compiled relaxation.

batch: one seed's relaxed packing of N disks, B replicas at B stresses in
[0.002, 0.006], Delta = 0.06, one quasistatic cycle. Sequential: the B
replicas one after another through one compiled single-replica program.
Batched: the sweep's program (vmap inside shard_map) on 1 device, then on as
many CPU devices as cores (``--xla_force_host_platform_device_count``, in a
child process). Walls are the best of two runs; the ratios are FIRE steps per
second against the sequential run's (a batch's few-ulp differences can send
a chaotic replica along another path: column "steps" says "same" when the
step counts agree). The batch waits at the end of the cycle for its slowest
replica.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxcreep import disks, sweep  # noqa: E402
from jaxcreep.scenes import homogeneous as hom  # noqa: E402


def _cast(tree, dtype):
    return jax.tree.map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


def _peak_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _packing(n):
    """A relaxed packing of n disks; above 2000, k x k copies of a relaxed 2000 (n = 2000 k^2)."""
    if n <= 2000:
        packing, state, nb, _ = hom.prepare(0, n, hom.HomogeneousConfig(n=n))
        return packing, state, nb
    k = int(round((n / 2000) ** 0.5))
    if 2000 * k * k != n:
        raise SystemExit(f"N > 2000 must be 2000 k^2 (8000, 18000, 32000, ...); got {n}")
    packing, state, _, _ = hom.prepare(0, 2000, hom.HomogeneousConfig(n=2000))
    # Tiles of a periodic Lees-Edwards equilibrium are an equilibrium of the k x k box
    # with k times the shift: in fractional coordinates s -> (s + (a, b)) / k.
    offsets = jnp.array([(a, b) for b in range(k) for a in range(k)], state.s.dtype)
    s = ((state.s[None] + offsets[:, None, :]) / k).reshape(n, 2)
    packing = hom.Packing(jnp.tile(packing.radii, k * k), packing.lengths * k)
    state = hom.ShearState(s, state.shift * k, state.wraps)
    nb = hom.allocate(state, packing, hom.HomogeneousConfig(n=n))
    return packing, state, nb


def one_size(n, steps):
    """Step cost at one N, both dtypes; returns rows of dicts."""
    packing, state, nb = _packing(n)
    rows = []
    for dtype in (jnp.float64, jnp.float32):
        config = hom.HomogeneousConfig(n=n, max_steps=steps)
        pk, st = _cast(packing, dtype), _cast(state, dtype)
        nbd = _cast(nb, dtype)
        params = hom.make_params(dtype, sigma=0.004, force_tol=1e-30, stress_tol=1e-30)
        scale = jnp.asarray(1.03, dtype)
        t0 = time.perf_counter()
        fn = hom.relax_jit.lower(st, nbd, pk, params, scale, config).compile()
        t_compile = time.perf_counter() - t0
        jax.block_until_ready(fn(st, nbd, pk, params, scale))
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(st, nbd, pk, params, scale))
            best = min(best, time.perf_counter() - t0)
        us = best / int(out[3]) * 1e6
        rows.append(
            dict(
                n=n,
                dtype=jnp.dtype(dtype).name,
                slots=int(nb.nbrs.idx.shape[-1]),
                compile_s=round(t_compile, 2),
                us_per_step=round(us, 1),
                steps_per_s=round(1e6 / us),
                particle_steps_per_s=round(n * 1e6 / us),
                peak_mib=round(_peak_mib()),
            )
        )
    if n <= 2000:  # one quasistatic cycle at the defaults (20 increments per half cycle)
        config = hom.HomogeneousConfig(n=n)
        params = hom.make_params(sigma=0.005, delta=0.06)
        st, nb_s, *_ = hom.relax_state(state, packing, config, params, nb)
        fn = hom.run_cycles.lower(st, nb_s, packing, params, config, 1).compile()
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(st, nb_s, packing, params))
        wall = time.perf_counter() - t0
        rows[0]["cycle_s"] = round(wall, 2)
        rows[0]["cycle_steps"] = int(out[3].steps[0])
    return rows


def steps_table(sizes, steps):
    print(f"backend: {jax.default_backend()}, devices: {jax.devices()}")
    cols = ["n", "dtype", "slots", "compile_s", "us_per_step", "steps_per_s"]
    cols += ["particle_steps_per_s", "peak_mib"]
    print(" ".join(f"{c:>20}" for c in cols))
    cycles = []
    for n in sizes:
        cmd = [sys.executable, __file__, "_one", str(n), str(steps)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode:
            print(f"N={n} failed: {res.stderr[-1500:]}")
            continue
        for row in json.loads(res.stdout.strip().splitlines()[-1]):
            print(" ".join(f"{row[c]!s:>20}" for c in cols), flush=True)
            if "cycle_s" in row:
                cycles.append(row)
    for row in cycles:
        print(
            f"one quasistatic cycle, N={row['n']} (sigma 0.005, Delta 0.06, 2 x 20 increments): "
            f"{row['cycle_s']} s, {row['cycle_steps']} FIRE steps"
        )


def _loop_us(fn, *args, reps=1000):
    """Best of three of ``fn`` applied ``reps`` times in one fori_loop, per application (us)."""

    def loop(*args):
        def body(k, acc):
            # The carried scalar enters the arguments so that nothing is hoisted out of the loop.
            moved = jax.tree.map(lambda a: a + acc * 0 if a.dtype.kind == "f" else a, args)
            out = fn(*moved)
            return acc + sum(jnp.sum(a).astype(acc.dtype) for a in jax.tree.leaves(out))

        return jax.lax.fori_loop(0, reps, body, jnp.zeros((), jnp.float64))

    loop = jax.jit(loop)
    jax.block_until_ready(loop(*args))
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(loop(*args))
        best = min(best, time.perf_counter() - t0)
    return best / reps * 1e6


def profile(n):
    """Cost of the parts of one FIRE step at the steps table's setting; prints a table.

    Two loops: the compiled relaxation (``native/shear_fire.cc``, what
    ``relax_at`` and the cycles run) as a whole, and the XLA loop
    (``relax.fire_relax`` on the scene's System: the reference and the
    differentiable path) part by part.
    """
    from jaxcreep import boxes, relax

    packing, state, nb = _packing(n)
    config = hom.HomogeneousConfig(n=n, max_steps=1000)
    params = hom.make_params(sigma=0.004, force_tol=1e-30, stress_tol=1e-30)
    scale = jnp.asarray(1.03)
    system = hom._system(packing, params, scale, state.shift, config)
    box = boxes.box_matrix(packing.lengths, state.shift, boxes.deformation(scale))
    x = (state.s, state.shift)
    fire = relax.fire_params(params.dt_max, params.v0)

    def update(x, f):
        return relax._fire_update(f, system.velocity_like(x), fire.dt_start, 0.1, 0, fire)[0]

    def best_of_three(fn):
        jax.block_until_ready(fn())
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn())
            best = min(best, time.perf_counter() - t0)
        return best, out

    f, _ = system.forces(x, nb, True)
    parts = {
        "pair sums (energy_and_gradients)": _loop_us(
            lambda s: disks.energy_and_gradients(s, nb.nbrs, box, packing.radii), state.s
        ),
        "one neighbor-list build": _loop_us(
            lambda s: disks.rebuild(s, nb, box).nbrs.idx, state.s, reps=20
        ),
        "XLA loop: scene forces (pairs, stress, checks)": _loop_us(
            lambda x: system.forces(x, nb, True), x
        ),
        "XLA loop: rebuild test (needs_rebuild)": _loop_us(
            lambda s: disks.needs_rebuild(
                s,
                nb.nbrs.reference_position,
                box,
                nb.box_ref,
                config.interaction_range,
                config.cutoff,
            ),
            state.s,
        ),
        "XLA loop: FIRE update + displacement": _loop_us(
            lambda x, f: system.displace(x, update(x, f)), x, f
        ),
    }

    def counting(system):
        """The scene's system with a build counter riding on its neighbors."""

        def refresh(x, aux):
            old, builds = aux
            new = system.refresh(x, old)
            built = jnp.any(new.box_ref != old.box_ref) | jnp.any(
                new.nbrs.reference_position != old.nbrs.reference_position
            )
            return new, builds + built

        return system._replace(
            forces=lambda x, aux, live: system.forces(x, aux[0], live),
            refresh=refresh,
            failure=lambda x, x0, info, aux: system.failure(x, x0, info, aux[0]),
        )

    xla_loop = jax.jit(lambda: relax.fire_relax(counting(system), x, (nb, 0), fire, 1000))
    t_xla, out = best_of_three(xla_loop)
    xla_builds = int(out.aux[1])
    kernel = jax.jit(lambda: hom._relax_native(x, nb, packing, params, scale, config, 0))
    t_kernel, (out, builds) = best_of_three(kernel)
    assert int(out.steps) == 1000
    print(f"N = {n}, {int(nb.nbrs.idx.shape[-1])} pair slots, float64, {jax.default_backend()}")
    for name, us in parts.items():
        print(f"{name:>48}: {us:9.1f} us")
    print(f"{'XLA loop: builds in 1000 steps':>48}: {xla_builds:9d}")
    print(f"{'XLA loop: whole FIRE step (fire_relax)':>48}: {t_xla / 1000 * 1e6:9.1f} us")
    print(f"{'compiled relaxation: builds in 1000 steps':>48}: {int(builds):9d}")
    print(
        f"{'compiled relaxation: whole FIRE step (relax_at)':>48}: {t_kernel / 1000 * 1e6:9.1f} us"
    )


def _replicas(n, b, increments):
    config = hom.HomogeneousConfig(n=n, increments=increments)
    packing, state, nb, _ = hom.prepare(0, n, config)
    sigmas = np.linspace(0.002, 0.006, b)
    params = [hom.make_params(sigma=s, delta=0.06) for s in sigmas]
    states, nbs = [], []
    for p in params:
        st, nb_p, *_ = hom.relax_state(state, packing, config, p, nb)
        states.append(st)
        nbs.append(disks.with_layout(nb_p, nb.nbrs.max_occupancy, nb.nbrs.cell_list_capacity))
    return config, packing, states, nbs, params


def batch_run(n, b, increments, repeats=2):
    """Batched cycle of b replicas on all local devices (best of ``repeats``); returns a dict."""
    config, packing, states, nbs, params = _replicas(n, b, increments)
    devices = jax.device_count()
    mesh = sweep._mesh()
    stack = sweep._stack
    args = [stack(states), stack(nbs), stack([packing] * b), stack(params)]
    args = [sweep._shard(a, mesh) for a in args]
    status = sweep._shard(np.zeros(b, np.int32), mesh)
    active = sweep._shard(np.ones(b, np.int32), mesh)
    t0 = time.perf_counter()
    fn = sweep.run_batch.lower(*args, status, active, config, 1, mesh).compile()
    t_compile = time.perf_counter() - t0
    wall = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args, status, active))
        wall = min(wall, time.perf_counter() - t0)
    steps = np.asarray(out[3].steps)[:, 0]
    return dict(
        devices=devices,
        b=b,
        compile_s=round(t_compile, 2),
        wall_s=round(wall, 2),
        replica_cycles_per_s=round(b / wall, 3),
        steps_sum=int(steps.sum()),
        statuses=int(np.bitwise_or.reduce(np.asarray(out[2]))),
        peak_mib=round(_peak_mib()),
    )


def sequential_run(n, b, increments, repeats=2):
    config, packing, states, nbs, params = _replicas(n, b, increments)
    fn = hom.run_cycles.lower(states[0], nbs[0], packing, params[0], config, 1).compile()
    wall = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        steps = []
        for st, nb, p in zip(states, nbs, params, strict=True):
            out = jax.block_until_ready(fn(st, nb, packing, p))
            steps.append(int(out[3].steps[0]))
        wall = min(wall, time.perf_counter() - t0)
    return dict(
        wall_s=round(wall, 2), replica_cycles_per_s=round(b / wall, 3), steps_sum=sum(steps)
    )


def batch_table(n, batches, increments):
    """Walls (best of two) and throughput ratios in FIRE steps per second.

    A batch computes its reductions in other orders than a replica alone (a
    few ulp), which chaotic trajectories can amplify into other step counts;
    the ratio of steps per second compares the same work either way (it is
    the wall ratio when the step counts agree, column "steps").
    """
    cores = os.cpu_count() or 1
    print(f"N = {n}, one cycle of 2 x {increments} increments, Delta = 0.06, {cores} cores")
    head = f"{'B':>4} {'sequential s':>13} {'steps':>12} {'1-device s':>11} {'x':>6}"
    head += f" {f'{cores}-device s':>11} {'x':>6} {'compile s':>10} {'peak MiB':>9}"
    print(head)
    for b in batches:
        seq = sequential_run(n, b, increments)
        one = batch_run(n, b, increments)
        many = None
        if b % cores == 0:  # the batch must split evenly over the devices
            env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={cores}")
            cmd = [sys.executable, __file__, "_batch", str(n), str(b), str(increments)]
            res = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if res.returncode:
                raise RuntimeError(res.stderr[-2000:])
            many = json.loads(res.stdout.strip().splitlines()[-1])
        rate = seq["steps_sum"] / seq["wall_s"]
        same = "same" if one["steps_sum"] == seq["steps_sum"] else f"{one['steps_sum']}"
        line = f"{b:>4} {seq['wall_s']:>13.2f} {seq['steps_sum']:>6} {same:>5}"
        line += f" {one['wall_s']:>11.2f} {one['steps_sum'] / one['wall_s'] / rate:>6.2f}"
        if many:
            line += f" {many['wall_s']:>11.2f} {many['steps_sum'] / many['wall_s'] / rate:>6.2f}"
        else:
            line += f" {'-':>11} {'-':>6}"
        line += f" {one['compile_s']:>10.2f} {one['peak_mib']:>9}"
        print(line, flush=True)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "_one":
        print(json.dumps(one_size(int(sys.argv[2]), int(sys.argv[3]))))
        return
    if len(sys.argv) > 1 and sys.argv[1] == "_batch":
        print(json.dumps(batch_run(*(int(v) for v in sys.argv[2:5]))))
        return
    p = argparse.ArgumentParser()
    p.add_argument("what", nargs="?", choices=("steps", "batch", "profile", "both"), default="both")
    p.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000, 32000])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--n", type=int, default=500)
    p.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16, 64])
    p.add_argument("--increments", type=int, default=5)
    p.add_argument("--profile-n", type=int, default=2000)
    a = p.parse_args()
    if a.what in ("steps", "both"):
        steps_table(a.sizes, a.steps)
    if a.what in ("batch", "both"):
        batch_table(a.n, a.batches, a.increments)
    if a.what == "profile":
        profile(a.profile_n)


if __name__ == "__main__":
    main()
