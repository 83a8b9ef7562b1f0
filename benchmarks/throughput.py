"""Solver throughput: FIRE steps per second by scene and N, and vmapped batches against
sequential runs.

Usage:
  python benchmarks/throughput.py steps [--scenes homogeneous layered] [--sizes 500 2000 8000]
                                        [--steps 1000]
  python benchmarks/throughput.py batch [--n 500] [--batches 1 4 16 64] [--increments 20]
  python benchmarks/throughput.py profile [--profile-n 2000] [--scene homogeneous]
  python benchmarks/throughput.py solvers [--sizes 500 2000 8000] [--overdamped-sizes 500]
  python benchmarks/throughput.py            # steps and batch, with the defaults

steps: each N runs in its own process, every scene in it (so that the peak resident
memory is that N's): a relaxed packing (homogeneous: for N > 2000, k x k
copies of the relaxed N = 2000 packing, itself an equilibrium of the larger
periodic box; layered: a deposit of N disks on l_x = N / 16 (the paper's
depth), for N > 2000 k copies side by side of the N = 2000 deposit), then one
relaxation forced to take exactly ``--steps`` FIRE steps (tolerance 0) on a
breathing stage (homogeneous: sigma = 0.004, scale 1.03; layered: g_x =
0.0001, Delta_0 = 0.1, y_0 = 45, phase 0.5). Compile time is reported apart;
the step time is the best of five rounds in which every scene and dtype
runs once (interleaved: the scenes are compared on the same machine state).
float32 rows show speed only (float32 cannot reach the default tolerances).
For N <= 2000 also the wall time of one quasistatic cycle at the defaults
(homogeneous sigma = 0.005,
Delta = 0.06; layered the stage's g_x, Delta_0, y_0).

profile: where a FIRE step of the steps table spends its time: the pair
sums and one neighbor-list build (each run many times inside one compiled
loop), the parts of the XLA loop (the scene's forces, the rebuild test,
FIRE's update and displacement), and the whole step with its number of
builds in 1000 steps, for the XLA loop and for the compiled engine.

solvers: the homogeneous scene's solvers side by side at each N (one process per N): a FIRE
step of the compiled engine against an Euler step of the overdamped solver's XLA loop (each
forced to ``--steps`` steps from the same packing), and for N <= 2000 one cycle at sigma =
0.004, Delta = 0.1 by FIRE, by the slow-shift solver and (at ``--overdamped-sizes``) by the
paper's overdamped dynamics with its ramps' and holds' steps apart.

batch: one seed's relaxed packing of N disks (homogeneous), B replicas at B
stresses in [0.002, 0.006], Delta = 0.06, one quasistatic cycle. Sequential:
the B replicas through one compiled single-replica program, on as many
threads as cores (each thread runs its share of the replicas one after
another: the baseline uses the cores the batch uses). Batched: the sweep's
program (vmap inside shard_map) on 1 device, then on as many CPU devices as
cores (``--xla_force_host_platform_device_count``, in a child process). Walls
are the median and range of five runs; the ratios are FIRE steps per second
(medians) against the sequential run's (a batch's few-ulp differences can
send a chaotic replica along another path: column "steps" says "same" when
the step counts agree). It calls ``jaxcreep.batch`` (the sweep's batched program, below
the public ``run_sweep``) directly: what it times is that program on a given mesh and
batch, without the sweep's files and checkpoints around it.
"""

import argparse
import concurrent.futures
import dataclasses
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

import jaxcreep  # noqa: E402
from jaxcreep import batch, disks, relax  # noqa: E402
from jaxcreep.physics import homogeneous as hom  # noqa: E402
from jaxcreep.physics import layered as lay  # noqa: E402
from jaxcreep.scenes.homogeneous import Homogeneous  # noqa: E402
from jaxcreep.scenes.layered import Layered  # noqa: E402


def _cast(tree, dtype):
    return jax.tree.map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


def _peak_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _tiles(n):
    k = int(round((n / 2000) ** 0.5))
    if 2000 * k * k != n:
        raise SystemExit(f"N > 2000 must be 2000 k^2 (8000, 18000, 32000, ...); got {n}")
    return k


def _homogeneous(n, steps):
    """A relaxed packing; above 2000, k x k copies of a relaxed 2000 (n = 2000 k^2)."""
    if n <= 2000:
        packing, state, nb, _ = Homogeneous(n=n).prepare(0)
    else:
        k = _tiles(n)
        packing, state, _, _ = Homogeneous(n=2000).prepare(0)
        # Tiles of a periodic Lees-Edwards equilibrium are an equilibrium of the k x k box
        # with k times the shift: in fractional coordinates s -> (s + (a, b)) / k.
        offsets = jnp.array([(a, b) for b in range(k) for a in range(k)], state.s.dtype)
        s = ((state.s[None] + offsets[:, None, :]) / k).reshape(n, 2)
        packing = hom.Packing(jnp.tile(packing.radii, k * k), packing.lengths * k)
        state = hom.ShearState(s, state.shift * k, state.wraps)
    scene = Homogeneous(n=n, max_steps=steps)
    params = dict(sigma=0.004, delta=0.03)
    nb = scene.allocate(state, packing, scene.make_params(**params))
    return scene, packing, state, nb, params, 1.0, dict(sigma=0.005, delta=0.06)


def _layered(n, steps):
    """A deposit on l_x = n / 16; above 2000, k copies side by side of the 2000 deposit."""
    stage = dict(gx=0.0001, delta0=0.1, y0=45.0, flow_distance=1e9)
    base = min(n, 2000)
    packing, state, _, _ = Layered(n=base).prepare(0, setup=lay.Setup(lx=base / 16.0))
    if n > 2000:
        k = n // 2000
        if 2000 * k != n:
            raise SystemExit(f"layered N > 2000 must be 2000 k; got {n}")
        offsets = jnp.arange(k, dtype=state.s.dtype)
        sx = ((state.s[None, :, 0] + offsets[:, None]) / k).reshape(n)
        s = jnp.stack([sx, jnp.tile(state.s[:, 1], k)], axis=1)
        packing = lay.Packing(
            jnp.tile(packing.radii, k),
            packing.lengths * jnp.array([k, 1.0]),
            jnp.tile(packing.frozen, k),
        )
        state = lay.SlopeState(s, jnp.zeros(n, jnp.int32))
    scene = Layered(n=n, max_steps=steps)
    nb = scene.allocate(state, packing, scene.make_params(**stage))
    return scene, packing, state, nb, stage, 0.5, stage


CASES = dict(homogeneous=_homogeneous, layered=_layered)


def one_size(names, n, steps, repeats=5):
    """Step cost of the scenes at one N, both dtypes, timed interleaved in this process (best
    of ``repeats`` rounds, each round every scene and dtype once); returns rows of dicts."""
    jobs, rows = [], []
    for name in names:
        scene, packing, state, nb, values, phase, cycle_values = CASES[name](n, steps)
        for dtype in (jnp.float64, jnp.float32):
            pk, st, nbd = _cast(packing, dtype), _cast(state, dtype), _cast(nb, dtype)
            params = scene.make_params(dtype, **values, force_tol=1e-30)
            if name == "homogeneous":
                params = params._replace(stress_tol=jnp.asarray(1e-30, dtype))
            ph = jnp.asarray(phase, dtype)
            t0 = time.perf_counter()
            fn = jaxcreep.relax_at.lower(scene, st, nbd, pk, params, ph).compile()
            t_compile = time.perf_counter() - t0
            args = (st, nbd, pk, params, ph)
            jax.block_until_ready(fn(*args))
            row = dict(
                scene=name,
                n=n,
                dtype=jnp.dtype(dtype).name,
                slots=int(nb.nbrs.idx.shape[-1]),
                compile_s=round(t_compile, 2),
            )
            jobs.append((row, fn, args, [np.inf]))
        if n <= 2000:  # one quasistatic cycle at the defaults (20 increments per half cycle)
            scene = dataclasses.replace(scene, max_steps=100_000)
            params = scene.make_params(**cycle_values)
            loaded, _ = jaxcreep.load(scene, state, nb, packing, params)
            st, nb_s = loaded.x, loaded.aux
            fn = jaxcreep.run_cycles.lower(scene, st, nb_s, packing, params, 1).compile()
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(st, nb_s, packing, params))
            row = jobs[-2][0]
            row["cycle_s"] = round(time.perf_counter() - t0, 2)
            row["cycle_steps"] = int(out[3].steps[0])
            row["cycle_status"] = int(out[2])
    for _ in range(repeats):
        for row, fn, args, best in jobs:
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(*args))
            row["status"] = int(out.status)  # NOT_CONVERGED (1): the forced steps
            best[0] = min(best[0], (time.perf_counter() - t0) / max(int(out.steps), 1))
            row["steps"] = int(out.steps)
    for row, _, _, best in jobs:
        us = best[0] * 1e6 if row["steps"] else float("nan")
        row.update(
            us_per_step=round(us, 1),
            steps_per_s=round(1e6 / us) if row["steps"] else 0,
            particle_steps_per_s=round(n * 1e6 / us) if row["steps"] else 0,
            peak_mib=round(_peak_mib()),
        )
        rows.append(row)
    return rows


def steps_table(scenes, sizes, steps):
    """The steps table: one process per N in which the scenes are timed interleaved, so that
    their rows are measured back to back (the machine's speed drifts)."""
    print(f"backend: {jax.default_backend()}, devices: {jax.devices()}")
    cols = ["scene", "n", "dtype", "slots", "compile_s", "us_per_step", "steps_per_s"]
    cols += ["particle_steps_per_s", "peak_mib", "steps", "status"]
    print(" ".join(f"{c:>14}" for c in cols))
    cycles = []
    for n in sizes:
        cmd = [sys.executable, __file__, "_one", ",".join(scenes), str(n), str(steps)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode:
            print(f"N={n} failed: {res.stderr[-1500:]}")
            continue
        for row in json.loads(res.stdout.strip().splitlines()[-1]):
            print(" ".join(f"{row[c]!s:>14}" for c in cols), flush=True)
            if "cycle_s" in row:
                cycles.append(row)
    for row in cycles:
        print(
            f"one quasistatic cycle, {row['scene']} N={row['n']} (2 x 20 increments): "
            f"{row['cycle_s']} s, {row['cycle_steps']} FIRE steps, status {row['cycle_status']}"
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


def profile(name, n):
    """Cost of the parts of one FIRE step at the steps table's setting; prints a table.

    Two loops: the compiled engine (``native/fire.h`` with the scene's terms, what
    ``relax_at`` and the cycles run) as a whole, and the XLA loop (``relax.relax`` on
    the scene's System: the reference and the differentiable path) part by part.
    """
    scene, packing, state, nb, values, phase, _ = CASES[name](n, 1000)
    params = scene.make_params(**values, force_tol=1e-30)
    if name == "homogeneous":
        params = params._replace(stress_tol=jnp.asarray(1e-30))
    phase = jnp.asarray(phase)
    context = scene.context(state, packing, params)
    system = scene.system(packing, params, context, phase, state, False)
    engine = scene.system(packing, params, context, phase, state, True)
    x = state
    fire = relax.fire_params(params.dt_max, params.v0)
    f, _ = system.forces(x, nb, True)
    box = scene.box(state, packing)  # the undeformed box: the same pairs, the same cost
    c = relax.fire_init(system, x, nb, fire)

    def best_of_three(fn):
        jax.block_until_ready(fn())
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn())
            best = min(best, time.perf_counter() - t0)
        return best, out

    radii = packing.radii
    parts = {
        "pair sums (energy_and_gradients)": _loop_us(
            lambda s: disks.energy_and_gradients(s, nb.nbrs, box, radii), state.s
        ),
        "one neighbor-list build": _loop_us(
            lambda s: disks.rebuild(s, nb, box).nbrs.idx, state.s, reps=20
        ),
        "XLA loop: scene forces (pairs, terms, checks)": _loop_us(
            lambda x: system.forces(x, nb, True), x
        ),
        "XLA loop: rebuild test (refresh)": _loop_us(
            lambda s: system.refresh(x._replace(s=s), nb).box_ref, state.s
        ),
        "XLA loop: FIRE update + displacement": _loop_us(
            lambda s: (
                relax.fire_step(
                    system._replace(
                        refresh=lambda x, aux: aux, forces=lambda x, aux, live: (f, c.info)
                    ),
                    fire,
                    c._replace(x=x._replace(s=s)),
                ).x.s
            ),
            state.s,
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
            failure=lambda x, info, aux: system.failure(x, info, aux[0]),
            engine=None,
        )

    xla_loop = jax.jit(lambda: relax.relax(counting(system), x, (nb, 0), fire, 1000))
    t_xla, out = best_of_three(xla_loop)
    xla_builds = int(out.aux[1])
    kernel = jax.jit(lambda: engine.engine(x, nb, fire, 1000, 0))
    t_kernel, out = best_of_three(kernel)
    assert int(out.steps) == 1000
    builds = int(jnp.any(out.aux.nbrs.reference_position != nb.nbrs.reference_position))
    print(
        f"{name}, N = {n}, {int(nb.nbrs.idx.shape[-1])} pair slots, float64, "
        f"{jax.default_backend()}"
    )
    for label, us in parts.items():
        print(f"{label:>50}: {us:9.1f} us")
    print(f"{'XLA loop: builds in 1000 steps':>50}: {xla_builds:9d}")
    print(f"{'XLA loop: whole FIRE step (relax.relax)':>50}: {t_xla / 1000 * 1e6:9.1f} us")
    print(f"{'compiled engine: rebuilt at least once':>50}: {builds:9d}")
    print(f"{'compiled engine: whole FIRE step (relax_at)':>50}: {t_kernel / 1000 * 1e6:9.1f} us")


def _replicas(n, b, increments):
    scene = Homogeneous(n=n, increments=increments)
    packing, state, nb, _ = scene.prepare(0)
    sigmas = np.linspace(0.002, 0.006, b)
    params = [scene.make_params(sigma=s, delta=0.06) for s in sigmas]
    states = [jaxcreep.relax_state(scene, state, packing, p, nb)[0] for p in params]
    return scene, packing, states, nb, params


def _stack(trees):
    return jax.tree.map(lambda *a: jnp.stack(a), *trees)


def _spread(walls):
    """Median and (min, max) of repeated walls, seconds."""
    walls = np.sort(np.asarray(walls))
    return float(np.median(walls)), float(walls[0]), float(walls[-1])


def batch_run(n, b, increments, repeats=5):
    """Batched cycle of b replicas on all local devices; walls of ``repeats`` runs."""
    scene, packing, states, nb, params = _replicas(n, b, increments)
    devices = jax.device_count()
    mesh = batch.make_mesh(b)
    args = [_stack(states), _stack([nb] * b), _stack([packing] * b), _stack(params)]
    args = [batch.shard(a, mesh) for a in args]
    status = batch.shard(np.zeros(b, np.int32), mesh)
    active = batch.shard(np.ones(b, np.int32), mesh)
    t0 = time.perf_counter()
    fn = batch.run.lower(scene, *args, None, status, active, 1, mesh).compile()
    t_compile = time.perf_counter() - t0
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args, None, status, active))
        walls.append(time.perf_counter() - t0)
    steps = np.asarray(out[3].steps)[:, 0]
    return dict(
        devices=devices,
        b=b,
        compile_s=t_compile,
        walls=walls,
        steps_sum=int(steps.sum()),
        statuses=int(np.bitwise_or.reduce(np.asarray(out[2]))),
        peak_mib=round(_peak_mib()),
    )


def sequential_run(n, b, increments, workers, repeats=5):
    """The b replicas through one compiled single-replica program, ``workers`` threads each
    taking every workers-th replica in turn (the same cores as the batch); walls of
    ``repeats`` runs."""
    scene, packing, states, nb, params = _replicas(n, b, increments)
    fn = jaxcreep.run_cycles.lower(scene, states[0], nb, packing, params[0], 1).compile()

    def share(k):
        return [
            int(jax.block_until_ready(fn(states[i], nb, packing, params[i]))[3].steps[0])
            for i in range(k, b, workers)
        ]

    walls = []
    with concurrent.futures.ThreadPoolExecutor(workers) as pool:
        for _ in range(repeats):
            t0 = time.perf_counter()
            shares = list(pool.map(share, range(workers)))
            walls.append(time.perf_counter() - t0)
    return dict(walls=walls, steps_sum=sum(sum(x) for x in shares))


def batch_table(n, batches, increments):
    """Walls (median and range of five runs) and throughput ratios in FIRE steps per second.

    A batch computes its reductions in other orders than a replica alone (a
    few ulp), which chaotic trajectories can amplify into other step counts;
    the ratio of steps per second compares the same work either way (it is
    the wall ratio when the step counts agree, column "steps").
    """
    cores = os.cpu_count() or 1
    print(
        f"N = {n}, one cycle of 2 x {increments} increments, Delta = 0.06, {cores} cores; "
        f"walls: median [min, max] of 5 runs; ratio: steps per second against the "
        f"sequential baseline on {cores} threads (medians)"
    )
    head = f"{'B':>4} {'sequential s':>22} {'steps':>12} {'1-device s':>22} {'x':>5}"
    head += f" {f'{cores}-device s':>22} {'x':>5} {'compile s':>10} {'peak MiB':>9}"
    print(head)

    def walls(w):
        med, lo, hi = _spread(w)
        return f"{med:.3f} [{lo:.3f}, {hi:.3f}]"

    for b in batches:
        seq = sequential_run(n, b, increments, min(cores, b))
        one = batch_run(n, b, increments)
        many = None
        if b % cores == 0:  # the batch must split evenly over the devices
            env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={cores}")
            cmd = [sys.executable, __file__, "_batch", str(n), str(b), str(increments)]
            res = subprocess.run(cmd, capture_output=True, text=True, env=env)
            if res.returncode:
                raise RuntimeError(res.stderr[-2000:])
            many = json.loads(res.stdout.strip().splitlines()[-1])
        rate = seq["steps_sum"] / _spread(seq["walls"])[0]

        def ratio(r, rate=rate):
            return r["steps_sum"] / _spread(r["walls"])[0] / rate

        same = "same" if one["steps_sum"] == seq["steps_sum"] else f"{one['steps_sum']}"
        line = f"{b:>4} {walls(seq['walls']):>22} {seq['steps_sum']:>6} {same:>5}"
        line += f" {walls(one['walls']):>22} {ratio(one):>5.2f}"
        if many:
            line += f" {walls(many['walls']):>22} {ratio(many):>5.2f}"
        else:
            line += f" {'-':>22} {'-':>5}"
        line += f" {one['compile_s']:>10.2f} {one['peak_mib']:>9}"
        print(line, flush=True)


def _per_step_us(fn, args, repeats=3):
    """Best of ``repeats`` calls of a compiled relaxation: microseconds per step, steps."""
    best, steps = np.inf, 0
    jax.block_until_ready(fn(*args))
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        steps = int(out.steps)
        best = min(best, (time.perf_counter() - t0) / max(steps, 1))
    return best * 1e6, steps


def _one_cycle(fn, args):
    """Wall seconds and steps of one compiled cycle (the second call: compiled, warm)."""
    jax.block_until_ready(fn(*args))
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - t0, int(out[3].steps[0]), int(out[2])


def solver_costs(n, steps, overdamped_cycle):
    """The homogeneous scene at one N: a FIRE step of the compiled engine and an Euler step
    of the overdamped solver's XLA loop (each forced to ``steps`` steps), then one cycle
    (sigma = 0.004, Delta = 0.1, the defaults otherwise) by FIRE, by the slow-shift solver
    and (where ``overdamped_cycle``) by the paper's dynamics, its ramps' and holds' steps
    apart. Returns a dict."""
    from jaxcreep import overdamped, solvers

    scene, packing, state, nb, values, phase, _ = _homogeneous(n, steps)
    forced = scene.make_params(**values, force_tol=1e-30)._replace(stress_tol=jnp.asarray(1e-30))
    ph = jnp.asarray(phase)
    fire = jaxcreep.relax_at.lower(scene, state, nb, packing, forced, ph).compile()
    row = dict(n=n)
    row["fire_us"], _ = _per_step_us(fire, (state, nb, packing, forced, ph))
    dyn = solvers.Overdamped.make(hold=steps * solvers.Overdamped.DEFAULTS["dt"])
    euler = jaxcreep.equilibrate_at.lower(scene, state, nb, packing, forced, dyn, ph).compile()
    row["euler_us"], row["euler_steps"] = _per_step_us(euler, (state, nb, packing, forced, dyn, ph))
    if n > 2000:
        return row
    scene = dataclasses.replace(scene, max_steps=100_000)
    params = scene.make_params(sigma=0.004, delta=0.1)
    loaded, _ = jaxcreep.load(scene, state, nb, packing, params)
    st, nb_s = loaded.x, loaded.aux
    args = (st, nb_s, packing, params, 1)
    fn = jaxcreep.run_cycles.lower(scene, *args).compile()
    row["fire_cycle"] = _one_cycle(fn, args[:-1])
    slow = solvers.SlowShift.make()
    fn = jaxcreep.run_cycles.lower(scene, *args, None, 0, slow).compile()
    row["slow_cycle"] = _one_cycle(lambda *a: fn(*a, None, 0, slow), args[:-1])
    if overdamped_cycle:
        dyn = solvers.Overdamped.make()
        fn = jaxcreep.run_cycles.lower(scene, *args, None, 0, dyn).compile()
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(st, nb_s, packing, params, None, 0, dyn))
        ramps = int(overdamped.cycle_steps(dyn))
        row["overdamped_cycle"] = (time.perf_counter() - t0, int(out[3].steps[0]), int(out[2]))
        row["overdamped_ramps"] = ramps
    return row


def solvers_table(sizes, steps, overdamped_sizes):
    """The solvers' costs, one process per N (:func:`solver_costs`)."""
    print(f"backend: {jax.default_backend()}, devices: {jax.devices()}")
    rows = []
    for n in sizes:
        cmd = [
            sys.executable,
            __file__,
            "_solvers",
            str(n),
            str(steps),
            str(int(n in overdamped_sizes)),
        ]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode:
            print(f"N={n} failed: {res.stderr[-1500:]}")
            continue
        rows.append(json.loads(res.stdout.strip().splitlines()[-1]))
    print("| N | FIRE step (engine) us | Euler step (XLA) us | Euler / FIRE |")
    print("|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['n']} | {r['fire_us']:.1f} | {r['euler_us']:.1f} "
            f"| {r['euler_us'] / r['fire_us']:.2f} |"
        )
    print()
    print(
        "one cycle, sigma = 0.004, Delta = 0.1 (2 x 20 increments; overdamped: eta = 0.03, "
        "period 1e4, dt 0.1, holds to 1e-8)"
    )
    print("| N | solver | wall s | steps | status | s / FIRE's |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        if "fire_cycle" not in r:
            continue
        base = r["fire_cycle"][0]
        for name in ("fire", "slow", "overdamped"):
            if f"{name}_cycle" in r:
                s, k, code = r[f"{name}_cycle"]
                label = {"fire": "FIRE", "slow": "slow-shift", "overdamped": "overdamped"}[name]
                if name == "overdamped":
                    label += (
                        f" (ramps {r['overdamped_ramps']} steps, holds {k - r['overdamped_ramps']})"
                    )
                print(f"| {r['n']} | {label} | {s:.2f} | {k} | {code} | {s / base:.2f} |")


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "_solvers":
        n, steps, od = (int(v) for v in sys.argv[2:5])
        print(json.dumps(solver_costs(n, steps, bool(od))))
        return
    if len(sys.argv) > 1 and sys.argv[1] == "_one":
        print(json.dumps(one_size(sys.argv[2].split(","), int(sys.argv[3]), int(sys.argv[4]))))
        return
    if len(sys.argv) > 1 and sys.argv[1] == "_batch":
        print(json.dumps(batch_run(*(int(v) for v in sys.argv[2:5]))))
        return
    p = argparse.ArgumentParser()
    p.add_argument(
        "what", nargs="?", choices=("steps", "batch", "profile", "solvers", "both"), default="both"
    )
    p.add_argument(
        "--overdamped-sizes",
        type=int,
        nargs="*",
        default=[500],
        help="solvers: the sizes at which a whole overdamped cycle is timed",
    )
    p.add_argument("--scenes", nargs="+", default=["homogeneous", "layered"], choices=list(CASES))
    p.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000])
    p.add_argument("--scene", default="homogeneous", choices=list(CASES), help="profile's scene")
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--n", type=int, default=500)
    p.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16, 64])
    p.add_argument("--increments", type=int, default=20)
    p.add_argument("--profile-n", type=int, default=2000)
    a = p.parse_args()
    if a.what in ("steps", "both"):
        steps_table(a.scenes, a.sizes, a.steps)
    if a.what in ("batch", "both"):
        batch_table(a.n, a.batches, a.increments)
    if a.what == "profile":
        profile(a.scene, a.profile_n)
    if a.what == "solvers":
        solvers_table(a.sizes, a.steps, a.overdamped_sizes)


if __name__ == "__main__":
    main()
