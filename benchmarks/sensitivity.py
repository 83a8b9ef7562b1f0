"""The three gradient estimators against finite differences along the creep-rate curve, and
what each costs.

Usage:
  python benchmarks/sensitivity.py bias [--n 200] [--delta 0.1] [--sigmas 0.0008 0.0013 0.0018]
  python benchmarks/sensitivity.py cost [--n 500] [--cycles 10]
  python benchmarks/sensitivity.py design [--n 200] [--sigma 0.0013] [--target 0.03]
  python benchmarks/sensitivity.py plot        # -> docs/sensitivity_bias.png

bias: at each sigma of the curve (Delta fixed), d(delta eps)/d(sigma) and
d(delta eps)/d(Delta) by
- fd: central finite difference of the ensemble mean, sigma +- 0.0005 and
  Delta +- 0.02, over 24 independent seeds (1000-1023, each on both sides),
  4 cycles after 2 transient ones: the reference (its s.e. from the seed
  scatter);
- smoothed: 24 antithetic pairs (seeds 0-23), widths 0.0005 in sigma and 0.015
  in Delta, the same cycles;
- pathwise: jax.grad through 2 cycles from each of seeds 0-3 (2000 FIRE steps
  per increment), mean and s.e. over the seeds;
- implicit: the elastic response of delta eps, (d eps_end - d eps_start) /
  cycles with both equilibria at the cycle boundary, seeds 0-3.
Rows go to benchmarks/results/sensitivity_bias.csv (a finished sigma is skipped).
The stresses stay low because at Delta = 0.1 breathing lowers the stress a
packing can hold: at N = 200 one of seeds 0-23 flowed at sigma = 0.0035.

cost: wall time and peak resident memory of each estimator at N disks over C
cycles, each in its own process, against the forward quasistatic run.

design: find_delta with optax.adam toward a target creep rate at fixed sigma,
then the sweep curve delta eps(Delta) at that sigma over the same seeds, to
check where the target really lies.
"""

import argparse
import csv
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
from _results import append_row  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import sensitivity  # noqa: E402
from jaxcreep.scenes import homogeneous as hom  # noqa: E402

RESULTS = Path(__file__).parent / "results"
BIAS = RESULTS / "sensitivity_bias.csv"
FIELDS = "sigma delta estimator d_sigma se_sigma d_delta se_delta seconds".split()
CYCLES, TRANSIENT, SEEDS = 6, 2, 24
WIDTH = (0.0005, 0.015)  # smoothing widths in sigma and Delta


def _rates(scene, directory, seed_offset=0):
    return sensitivity.homogeneous_rates(
        directory, scene, CYCLES, TRANSIENT, {}, seed_offset=seed_offset, progress=False
    )


def _finite_difference(scene, sigma, delta, h=(0.0005, 0.02)):
    """Central difference of the ensemble mean over independent seeds (each seed on both
    sides), with its s.e. over seeds; seeds where a side flowed are left out (counted)."""
    seeds = np.arange(SEEDS) + 1000
    sides = [
        (sigma + h[0], delta),
        (sigma - h[0], delta),
        (sigma, delta + h[1]),
        (sigma, delta - h[1]),
    ]
    points = np.repeat(np.array(sides), SEEDS, axis=0)
    v = _rates(scene, RESULTS / "sweeps")(points, np.tile(seeds, 4)).reshape(4, SEEDS)
    d, e, flowed = [], [], 0
    for k, step in enumerate(h):
        per_seed = (v[2 * k] - v[2 * k + 1]) / (2 * step)
        ok = np.isfinite(per_seed)
        flowed += int(np.count_nonzero(~ok))
        d.append(per_seed[ok].mean())
        e.append(per_seed[ok].std(ddof=1) / np.sqrt(ok.sum()))
    if flowed:
        print(f"fd at sigma={sigma}: {flowed} seed-sides flowed and were left out", flush=True)
    return d, e


def _per_seed(scene, sigma, delta, estimator, seeds=range(4)):
    values = []
    for seed in seeds:
        params = scene.make_params(sigma=sigma, delta=delta, force_tol=1e-10, stress_tol=1e-10)
        packing, state, nb, _ = scene.prepare(seed, params)
        state, nb, *_, status = jaxcreep.relax_state(scene, state, packing, params, nb)
        if status:
            raise RuntimeError(f"seed {seed}: relaxation at sigma = {sigma} failed ({status})")
        if estimator == "pathwise":
            values.append(sensitivity.pathwise(scene, state, nb, packing, params, 2, 2000).value)
        else:
            start = sensitivity.implicit(scene, state, nb, packing, params).value
            end, nb_end, status, _ = jaxcreep.run_cycles(scene, state, nb, packing, params, CYCLES)
            if int(status):
                raise RuntimeError(f"seed {seed}: cycles failed ({int(status)})")
            end = sensitivity.implicit(scene, end, nb_end, packing, params).value
            values.append((end - start) / CYCLES)
    v = np.array(values)
    return v.mean(axis=0), v.std(axis=0, ddof=1) / np.sqrt(len(v))


def bias(a):
    RESULTS.mkdir(exist_ok=True)
    done = set()
    if BIAS.exists():
        with BIAS.open() as f:
            done = {(float(r["sigma"]), r["estimator"]) for r in csv.DictReader(f)}
    scene = hom.Homogeneous(n=a.n)
    for sigma in a.sigmas:
        for name in ("fd", "smoothed", "pathwise", "implicit"):
            if (sigma, name) in done:
                continue
            t0 = time.perf_counter()
            if name == "fd":
                d, e = _finite_difference(scene, sigma, a.delta)
            elif name == "smoothed":
                g = sensitivity.smoothed(
                    _rates(scene, RESULTS / "sweeps"), [sigma, a.delta], WIDTH, SEEDS
                )
                d, e = g.value, g.se
            else:
                d, e = _per_seed(scene, sigma, a.delta, name)
            row = dict(
                sigma=sigma,
                delta=a.delta,
                estimator=name,
                d_sigma=f"{d[0]:.6g}",
                se_sigma=f"{e[0]:.3g}",
                d_delta=f"{d[1]:.6g}",
                se_delta=f"{e[1]:.3g}",
                seconds=f"{time.perf_counter() - t0:.1f}",
            )
            append_row(BIAS, FIELDS, row)


# ----------------------------------------------------------------------------- cost


def _cost_child(kind, n, cycles):
    """One estimator (or the forward run) in this process; prints seconds and peak MiB."""
    scene = hom.Homogeneous(n=n)
    params = scene.make_params(sigma=0.004, delta=0.06, force_tol=1e-10, stress_tol=1e-10)
    packing, state, nb, _ = scene.prepare(0, params)
    state, nb, *_ = jaxcreep.relax_state(scene, state, packing, params, nb)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    if kind == "forward":
        out = jaxcreep.run_cycles(scene, state, nb, packing, params, cycles)
        out[3].strain.block_until_ready()
        extra = dict(steps=int(np.sum(np.asarray(out[3].steps))))
    elif kind == "implicit":
        g = sensitivity.implicit(scene, state, nb, packing, params)
        extra = dict(iterations=g.info["iterations"])
    elif kind.startswith("pathwise"):
        g = sensitivity.pathwise(scene, state, nb, packing, params, cycles, 2000)
        extra = dict(steps=g.info["steps"])
    else:
        pairs = 8
        evaluate = sensitivity.homogeneous_rates(
            RESULTS / f"cost_{n}_{cycles}", scene, cycles, 1, {}, progress=False
        )
        g = sensitivity.smoothed(evaluate, [0.004, 0.06], [0.0005, 0.01], pairs)
        extra = dict(runs=2 * pairs)
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(dict(kind=kind, seconds=seconds, peak_mib=peak, before_mib=base, **extra)))


def cost(a):
    rows = []
    for kind in ("forward", "implicit", "pathwise", "smoothed"):
        cmd = [sys.executable, __file__, "cost-child", kind, str(a.n), str(a.cycles)]
        out = subprocess.run(cmd, capture_output=True, text=True)
        if out.returncode:
            print(f"{kind}: failed\n{out.stderr[-2000:]}")
            continue
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
        print(rows[-1], flush=True)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"sensitivity_cost_n{a.n}_c{a.cycles}.json").write_text(json.dumps(rows, indent=1))


# ----------------------------------------------------------------------------- design


def design(a):
    scene = hom.Homogeneous(n=a.n)
    evaluate = sensitivity.homogeneous_rates(
        RESULTS / "design",
        scene,
        CYCLES,
        TRANSIENT,
        {"sigma": a.sigma},
        names=("delta",),
        progress=False,
    )
    t0 = time.perf_counter()

    def gradient(delta):
        return sensitivity.smoothed(evaluate, delta, 0.015, 16, names=("delta",))

    d = sensitivity.find_delta(gradient, a.target, a.delta0, iterations=a.iterations)
    print(f"design: {time.perf_counter() - t0:.0f} s")
    for row in zip(*d, strict=True):
        print("delta={:.4f} rate={:.4g}+-{:.2g} grad={:.3g}+-{:.2g}".format(*row))
    deltas = np.linspace(0.02, 0.14, 7)
    points = np.repeat(deltas, 16)[:, None]
    curve = evaluate(points, np.tile(np.arange(16), len(deltas))).reshape(len(deltas), 16)
    mean = np.nanmean(curve, axis=1)
    print("sweep curve at sigma =", a.sigma)
    se = np.nanstd(curve, axis=1, ddof=1) / np.sqrt(curve.shape[1])
    for x, m, e in zip(deltas, mean, se, strict=True):
        print(f"  delta={x:.3f} rate={m:.4g} +- {e:.2g}")
    # The first segment of the (noisy, not always monotonic) curve that brackets the target.
    up = np.flatnonzero((mean[:-1] - a.target) * (mean[1:] - a.target) <= 0)
    cross = float("nan")
    if up.size:
        k = up[0]
        cross = deltas[k] + (deltas[k + 1] - deltas[k]) * (a.target - mean[k]) / (
            mean[k + 1] - mean[k]
        )
    print(
        f"target {a.target}: design Delta = {d.delta[-1]:.4f}, sweep curve crosses at {cross:.4f}"
    )


# ----------------------------------------------------------------------------- figure


def plot(a):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with BIAS.open() as f:
        rows = list(csv.DictReader(f))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    style = dict(fd="ko-", smoothed="C0s-", pathwise="C3^:", implicit="C2v:")
    for ax, key in zip(axes, ("sigma", "delta"), strict=True):
        for name, fmt in style.items():
            rs = sorted(
                (r for r in rows if r["estimator"] == name), key=lambda r: float(r["sigma"])
            )
            if not rs:
                continue
            x = [float(r["sigma"]) for r in rs]
            y = [float(r[f"d_{key}"]) for r in rs]
            e = [float(r[f"se_{key}"]) for r in rs]
            ax.errorbar(x, y, yerr=e, fmt=fmt, capsize=3, label=name)
        ax.axhline(0, color="0.7", lw=0.8)
        symbol = r"\sigma" if key == "sigma" else r"\Delta"
        ax.set(xlabel=r"$\sigma$", ylabel=rf"d$\delta\epsilon$/d${symbol}$")
        ax.set_yscale("symlog", linthresh=1.0 if key == "delta" else 10.0)
        ax.legend(fontsize=8)
    fig.suptitle(
        rf"gradient estimators along the creep-rate curve (N = {rows[0].get('n', 200)}, "
        rf"$\Delta$ = {rows[0]['delta']}; error bars: 1 s.e.)"
    )
    fig.tight_layout()
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    b = sub.add_parser("bias")
    b.add_argument("--n", type=int, default=200)
    b.add_argument("--delta", type=float, default=0.1)
    b.add_argument("--sigmas", type=float, nargs="+", default=[0.0008, 0.0013, 0.0018])
    c = sub.add_parser("cost")
    c.add_argument("--n", type=int, default=500)
    c.add_argument("--cycles", type=int, default=10)
    k = sub.add_parser("cost-child")
    k.add_argument("kind")
    k.add_argument("n", type=int)
    k.add_argument("cycles", type=int)
    d = sub.add_parser("design")
    d.add_argument("--n", type=int, default=200)
    d.add_argument("--sigma", type=float, default=0.0013)
    d.add_argument("--target", type=float, default=0.03)
    d.add_argument("--delta0", type=float, default=0.08)
    d.add_argument("--iterations", type=int, default=8)
    q = sub.add_parser("plot")
    q.add_argument("--out", default=str(Path(__file__).parents[1] / "docs/sensitivity_bias.png"))
    a = p.parse_args()
    if a.cmd == "cost-child":
        _cost_child(a.kind, a.n, a.cycles)
    else:
        dict(bias=bias, cost=cost, design=design, plot=plot)[a.cmd](a)


if __name__ == "__main__":
    main()
