"""What each gradient estimator costs, and the inverse design against the sweep curve.

Usage:
  python benchmarks/sensitivity.py cost [--n 500] [--cycles 6] \\
      --out benchmarks/results/sensitivity_cost.txt
  python benchmarks/sensitivity.py design [--n 500] [--sigma 0.004] [--target 0.1] \\
      --dir RUNS/design --out benchmarks/results/sensitivity_design.txt

cost: wall time and peak resident memory of each estimator at N disks, each in its own
process, against the forward run of the same cycles: the forward quasistatic run of one
packing; implicit (one equilibrium); pathwise (one cycle, 2000 FIRE steps per increment); the
factorial stencil of the one call (sensitivity.gradient: 8 seeds, 4 corners, the steps
halved as the check; C cycles after 2 transient). sigma = 0.004, Delta = 0.1.

design: find_delta with optax.sgd toward a target creep rate at fixed sigma, the gradient
from sensitivity.gradient (central differences in Delta on common packings, 6 seeds, the
same seeds every iteration), then the sweep curve delta eps(Delta) on the same seeds, to
check where the target lies (the defaults are notebooks/sensitivity.ipynb's design: the
same sweeps, so a --dir holding its nb_design folder reads them back).
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

# One CPU device per core for the sweeps (before the XLA backend starts).
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _results import append_block  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import sensitivity  # noqa: E402

SIGMA, DELTA = 0.004, 0.1


def _cost_child(kind, n, cycles, folder):
    """One estimator (or the forward run) in this process; prints seconds and peak MiB."""
    scene = jaxcreep.Homogeneous(n=n)
    extra = {}
    if kind in ("forward", "implicit", "pathwise"):
        params = scene.make_params(sigma=SIGMA, delta=DELTA, force_tol=1e-10, stress_tol=1e-10)
        packing, state, nb, _ = scene.prepare(0, params)
        state, nb, *_ = jaxcreep.relax_state(scene, state, packing, params, nb)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    if kind == "forward":
        solver = jaxcreep.solvers.SOLVERS[scene.default_solver].make()
        out = jaxcreep.run_cycles(scene, state, nb, packing, params, cycles, solver=solver)
        out[3].strain.block_until_ready()
        extra = dict(steps=int(np.sum(np.asarray(out[3].steps))), solver=scene.default_solver)
    elif kind == "implicit":
        g = sensitivity.implicit(scene, state, nb, packing, params)
        extra = dict(iterations=g.info["iterations"])
    elif kind == "pathwise":
        g = sensitivity.pathwise(scene, state, nb, packing, params, 1, 2000)
        extra = dict(steps=g.info["steps"], cycles=1)
    else:
        g = sensitivity.gradient(
            scene, folder, {"sigma": SIGMA, "delta": DELTA}, seeds=8, cycles=cycles,
            transient=2, progress=False,
        )  # fmt: skip
        cost = g.info["cost"]
        extra = dict(runs=cost["runs"], cycles_run=cost["cycles_run"], value=g.value.tolist())
        extra.update(se=g.se.tolist())
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(dict(kind=kind, seconds=seconds, peak_mib=peak, before_mib=base, **extra)))


def cost(a):
    lines = [
        f"N={a.n} sigma={SIGMA} Delta={DELTA} cycles={a.cycles}; each kind in its own process "
        "(peak resident MiB; before_mib: before the estimator started)"
    ]
    for kind in ("forward", "implicit", "pathwise", "gradient"):
        cmd = [sys.executable, __file__, "cost-child", kind, str(a.n), str(a.cycles), a.dir]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode:
            lines.append(f"{kind}: failed: {out.stderr[-500:]}")
            continue
        lines.append(out.stdout.strip().splitlines()[-1])
        print(lines[-1], flush=True)
    append_block(a.out, "sensitivity.py", sys.argv[1:], lines, ", " + a.machine)


def design(a):
    scene = jaxcreep.Homogeneous(n=a.n)
    seeds = list(range(a.seeds))
    t0 = time.perf_counter()

    def gradient(delta):
        return sensitivity.gradient(
            scene, a.dir, {"sigma": a.sigma, "delta": float(delta[0])}, {"delta": a.h},
            seeds=seeds, cycles=a.cycles, transient=2, check=False, progress=False,
        )  # fmt: skip

    d = sensitivity.find_delta(
        gradient, a.target, a.delta0, iterations=a.iterations,
        optimizer=__import__("optax").sgd(a.rate),
    )  # fmt: skip
    lines = [
        f"N={a.n} sigma={a.sigma} target={a.target} delta0={a.delta0} seeds=0-{a.seeds - 1} "
        f"cycles={a.cycles} (after 2 transient) h_Delta={a.h} sgd({a.rate}), "
        f"{a.iterations} iterations in {time.perf_counter() - t0:.0f} s",
        "| iteration | Delta | rate +- s.e. | d rate / d Delta +- s.e. |",
        "|---|---|---|---|",
    ]
    for i, row in enumerate(zip(*d, strict=True)):
        lines.append("| {} | {:.4f} | {:.4g} +- {:.2g} | {:.3g} +- {:.2g} |".format(i, *row))
    deltas = np.linspace(a.curve[0], a.curve[1], int(a.curve[2]))
    grid = jaxcreep.sweep.points_grid(
        scene, np.tile(seeds, len(deltas)), sigma=np.full(len(seeds) * len(deltas), a.sigma),
        delta=np.repeat(deltas, len(seeds)),
    )  # fmt: skip
    res = jaxcreep.run_sweep(
        scene, Path(a.dir) / "curve.h5", points=grid, cycles=2 + a.cycles, transient=2,
        progress=False,
    )  # fmt: skip
    curve = np.where(res["status"] == 0, res["summary"]["deps"], np.nan)
    curve = curve.reshape(len(deltas), len(seeds))
    mean = np.nanmean(curve, axis=1)
    se = np.nanstd(curve, axis=1, ddof=1) / np.sqrt(np.sum(np.isfinite(curve), axis=1))
    lines += ["", f"the sweep curve at sigma = {a.sigma} on the same seeds:"]
    for x, m, e in zip(deltas, mean, se, strict=True):
        lines.append(f"  Delta={x:.4f} rate={m:.4g} +- {e:.2g}")
    up = np.flatnonzero((mean[:-1] - a.target) * (mean[1:] - a.target) <= 0)
    cross = float("nan")
    if up.size:
        k = up[0]
        cross = deltas[k] + (deltas[k + 1] - deltas[k]) * (a.target - mean[k]) / (
            mean[k + 1] - mean[k]
        )
    lines.append(f"target {a.target}: design Delta = {d.delta[-1]:.4f}, curve crosses at "
                 f"{cross:.4f}")  # fmt: skip
    append_block(a.out, "sensitivity.py", sys.argv[1:], lines, ", " + a.machine)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("cost")
    c.add_argument("--n", type=int, default=500)
    c.add_argument("--cycles", type=int, default=6)
    c.add_argument("--dir", default="RUNS/cost")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--machine", default="2-core x86-64 VM, CPU only")
    k = sub.add_parser("cost-child")
    k.add_argument("kind")
    k.add_argument("n", type=int)
    k.add_argument("cycles", type=int)
    k.add_argument("dir")
    d = sub.add_parser("design")
    d.add_argument("--n", type=int, default=500)
    d.add_argument("--sigma", type=float, default=SIGMA)
    d.add_argument("--target", type=float, default=0.1)
    d.add_argument("--delta0", type=float, default=0.06)
    d.add_argument("--h", type=float, default=0.01, help="half step in Delta")
    d.add_argument("--seeds", type=int, default=6)
    d.add_argument("--cycles", type=int, default=6)
    d.add_argument("--rate", type=float, default=0.05, help="gradient descent's learning rate")
    d.add_argument("--iterations", type=int, default=5)
    d.add_argument("--curve", type=float, nargs=3, default=[0.04, 0.12, 5])
    d.add_argument("--dir", default="RUNS/design")
    d.add_argument("--out", type=Path, required=True)
    d.add_argument("--machine", default="2-core x86-64 VM, CPU only")
    a = p.parse_args()
    if a.cmd == "cost-child":
        _cost_child(a.kind, a.n, a.cycles, a.dir)
    else:
        dict(cost=cost, design=design)[a.cmd](a)


if __name__ == "__main__":
    main()
