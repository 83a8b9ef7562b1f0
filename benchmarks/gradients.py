"""Variance times cost of the finite-difference estimators of the creep rate's gradient, on
the same seeds and point: central differences with common packings (CRN, fresh packings,
``jaxcreep.sensitivity.central``) against the two-level factorial stencil on the same
packings (``jaxcreep.sensitivity.factorial``) and coupled restarts (pairs started from
states along one run per seed, ``jaxcreep.sensitivity.restarts``).

Usage:
  python benchmarks/gradients.py compare --n 500 --seeds 16 --dir RUNS/grad500 \\
      --out benchmarks/results/gradients_n500.txt

compare: at (sigma, Delta) the three estimators on seeds 0 .. S-1 for d/dsigma and
d/dDelta (half steps --h-sigma, --h-delta). The central one runs transient + cycles cycles
per side (--central T:C), the factorial one the same at the four corners (sigma +- h,
Delta +- k). The restart one (--restarts T:K:s:M) runs T + (K - 1) s cycles per seed at
theta and K pairs of M cycles per name and seed; its estimate over the first m <= M cycles
after the restart is the same pairs' first m cycles, so one run gives m = 1 .. M, each with
the cost it would have alone (the base plus 2 K m cycles per name and seed); --restarts none
leaves them out. Efficiency of
an estimator: 1 / (se^2 x cycles run); the table gives each one's over the central one's
(the runs' wall seconds beside, for the whole call), with a 90 % bootstrap interval over
the seeds (paired: the same seeds in all), and its estimate minus the central one (with the
paired s.e.; for the restarts, the bias of a short restart). The decorrelation of a pair:
the variance of its difference in cycle c after the restart over twice the variance of one
cycle's advance at theta (1: two independent runs).
"""

import argparse
import os
import re
import sys
import time
from pathlib import Path

# One CPU device per core for the sweeps (before the XLA backend starts).
os.environ.setdefault("XLA_FLAGS", f"--xla_force_host_platform_device_count={os.cpu_count()}")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _results import append_block  # noqa: E402

from jaxcreep import Homogeneous  # noqa: E402
from jaxcreep.sensitivity import central, factorial, gradient, restarts  # noqa: E402


def _ints(text, count):
    values = [int(v) for v in text.split(":")]
    if len(values) != count:
        raise SystemExit(f"expected {count} integers separated by ':'; got {text!r}")
    return values


def _efficiency(per_seed, cost, rng, draws=4000):
    """1 / (variance of the mean x cost) per name, and its bootstrap draws over the seeds
    (the same resampled seeds for every estimator: ``rng`` reseeded by the caller)."""
    s = per_seed.shape[0]
    idx = rng.integers(0, s, size=(draws, s))
    var = per_seed.var(axis=0, ddof=1) / s
    boot = per_seed[idx].var(axis=1, ddof=1) / s
    return 1.0 / (var * cost), 1.0 / (boot * cost)


def _row(name, label, value, se, cost, eff, boot, eff_c, boot_c, diff, diff_se):
    lo, hi = np.quantile(boot / boot_c, [0.05, 0.95])
    return (
        f"| {name} | {label} | {value:.3f} +- {se:.3f} | {cost:.0f} | {eff / eff_c:.2f} "
        f"({lo:.2f}-{hi:.2f}) | {diff:+.3f} ({diff_se:.3f}) |"
    )


def _restart_lines(gr, gc, spec, steps, eff_c, boot_c):
    """The restart rows for m = 1 .. M cycles after the restart, and the pairs'
    decorrelation."""
    rt, rk, rs, rm = spec
    names, S = list(steps), gc.info["per_seed"].shape[0]
    pairs = gr.info["pairs"]  # (names, S, K, M)
    rows = []
    for m in range(1, rm + 1):
        per_seed = pairs[..., :m].mean(axis=(2, 3)).T  # (S, names)
        cost = rt + (rk - 1) * rs + 2 * len(names) * rk * m
        eff, boot = _efficiency(per_seed, cost, np.random.default_rng(1))
        value, se = per_seed.mean(axis=0), per_seed.std(axis=0, ddof=1) / np.sqrt(S)
        diff_se = (per_seed - gc.info["per_seed"]).std(axis=0, ddof=1) / np.sqrt(S)
        for k, name in enumerate(names):
            label = f"restarts T={rt} K={rk} s={rs} m={m}"
            rows.append(_row(name, label, value[k], se[k], cost, eff[k], boot[:, k], eff_c[k],
                             boot_c[:, k], value[k] - gc.value[k], diff_se[k]))  # fmt: skip
    adv = gr.info["base_advances"]
    one = adv.var(ddof=1)
    rows += ["", "decorrelation of a pair: var(difference in cycle c) / (2 var(one cycle))"]
    for k, name in enumerate(names):
        d = pairs[k] * 2 * steps[name]  # the difference of the two sides' advances
        ratios = [d[..., c].var(ddof=1) / (2 * one) for c in range(rm)]
        rows.append(f"{name}: " + ", ".join(f"c={c + 1}: {r:.3f}" for c, r in enumerate(ratios)))
    rows.append(f"one cycle's advance at theta: variance {one:.3g} over {adv.size} cycles")
    head = (
        f"restarts: base {rt} + ({rk} - 1) x {rs} cycles per seed, {rk} pairs of up to {rm} "
        f"cycles per name and seed, {gr.info['runs']} runs, {gr.info['cycles_run']} cycles, "
        f"{sum(gr.info['seconds'].values()):.0f} s (base {gr.info['seconds']['base']:.0f} s, "
        f"pairs {gr.info['seconds']['pairs']:.0f} s); its base rate at theta "
        f"{gr.info['mean']:.4f} +- {gr.info['mean_se']:.4f}"
    )
    return head, rows


def compare(a):
    scene = Homogeneous(n=a.n, increments=a.increments)
    at = dict(sigma=a.sigma, delta=a.delta)
    steps = dict(sigma=a.h_sigma, delta=a.h_delta)
    names = list(steps)
    kw = dict(progress=False, solver=a.solver, preparations=a.preparations)
    ct, cc = _ints(a.central, 2)
    seeds = list(range(a.seeds))
    t0 = time.perf_counter()
    gc = central(scene, a.dir, at, steps, seeds, cycles=cc, transient=ct, **kw)
    t_central = time.perf_counter() - t0
    t0 = time.perf_counter()
    gf = factorial(scene, a.dir, at, steps, seeds, cycles=cc, transient=ct, **kw)
    t_factorial = time.perf_counter() - t0
    S = len(seeds)
    cost_c, cost_f = gc.info["cycles_run"] / S, gf.info["cycles_run"] / S  # per seed
    eff_c, boot_c = _efficiency(gc.info["per_seed"], cost_c, np.random.default_rng(1))
    eff_f, boot_f = _efficiency(gf.info["per_seed"], cost_f, np.random.default_rng(1))
    diff_f = (gf.info["per_seed"] - gc.info["per_seed"]).std(axis=0, ddof=1) / np.sqrt(S)
    table = []
    for k, name in enumerate(names):
        table.append(
            f"| {name} | central T={ct} C={cc} | {gc.value[k]:.3f} +- {gc.se[k]:.3f} | "
            f"{cost_c:.0f} | 1 | 0 |"
        )
    for k, name in enumerate(names):
        table.append(_row(name, f"factorial T={ct} C={cc}", gf.value[k], gf.se[k], cost_f,
                          eff_f[k], boot_f[:, k], eff_c[k], boot_c[:, k],
                          gf.value[k] - gc.value[k], diff_f[k]))  # fmt: skip
    heads, tail = [], []
    if a.restarts != "none":
        spec = _ints(a.restarts, 4)
        gr = restarts(scene, a.dir, at, steps, seeds, cycles=spec[3], states=spec[:3], **kw)
        head, rows = _restart_lines(gr, gc, spec, steps, eff_c, boot_c)
        heads.append(head)
        table += [r for r in rows if r.startswith("| ")]
        tail = [r for r in rows if not r.startswith("| ")]
    ((pair, m),) = gf.info["mixed"].items()
    lines = [
        f"N={a.n} increments={a.increments} solver={a.solver} sigma={a.sigma} Delta={a.delta} "
        f"h_sigma={a.h_sigma} h_Delta={a.h_delta} seeds=0-{S - 1}",
        f"central: {ct} transient + {cc} counted cycles per side, {gc.info['runs']} runs, "
        f"{gc.info['cycles_run']} cycles, {t_central:.0f} s",
        f"factorial: the {2 ** len(names)} corners, the same cycles, {gf.info['runs']} runs, "
        f"{gf.info['cycles_run']} cycles, {t_factorial:.0f} s",
        *heads,
        f"rate at theta: central sides {gc.info['mean']:.4f} +- {gc.info['mean_se']:.4f}; "
        f"factorial corners {gf.info['mean']:.4f} +- {gf.info['mean_se']:.4f}",
        "",
        "| name | estimator | value +- s.e. | cycles per seed | efficiency / central's "
        "(90 % bootstrap) | minus central (s.e.) |",
        "|---|---|---|---|---|---|",
        *table,
        *tail,
        f"factorial's mixed derivative d2/d{pair[0]} d{pair[1]}: {m:.3g} +- "
        f"{gf.info['mixed_se'][pair]:.2g}",
    ]
    append_block(a.out, "gradients.py", sys.argv[1:], lines, ", " + a.machine)


def _table_slope(rows, at, name, delta_name="delta"):
    """The sweep table's central difference in ``name`` between the grid neighbours of ``at``
    (same seeds on both sides: the per-seed differences' mean and s.e.), the neighbours, and
    the table's rate at ``at`` (mean, s.e.); None where the table lacks them."""
    other = delta_name if name == "sigma" else "sigma"
    line = [r for r in rows if abs(float(r[other]) - at[other]) < 1e-12 and r["status"] == "0"]
    values = sorted({float(r[name]) for r in line})
    below = [v for v in values if v < at[name] - 1e-12]
    above = [v for v in values if v > at[name] + 1e-12]
    if not below or not above:
        return None
    lo, hi = below[-1], above[0]
    by = {(float(r[name]), r["seed"]): float(r["deps"]) for r in line}
    seeds = sorted({r["seed"] for r in line if (lo, r["seed"]) in by and (hi, r["seed"]) in by})
    d = np.array([(by[(hi, k)] - by[(lo, k)]) / (hi - lo) for k in seeds])
    centre = np.array([by[(at[name], k)] for k in seeds if (at[name], k) in by])
    rate = (centre.mean(), centre.std(ddof=1) / np.sqrt(centre.size)) if centre.size > 1 else None
    return d.mean(), d.std(ddof=1) / np.sqrt(d.size), (lo, hi), len(seeds), rate


def _elasticity(theta, g, g_se, f, f_se):
    """d ln f / d ln theta = theta g / f and its s.e. (relative errors in quadrature: the
    gradient and the rate treated as independent)."""
    e = theta * g / f
    return e, abs(e) * np.hypot(g_se / g, f_se / f)


def _check_point(a, scene, at, steps, tables, kw):
    """One point of ``check``: the lines of its block."""
    ct, cc = _ints(a.central, 2)
    S = a.seeds
    g = gradient(scene, a.dir, at, steps, "factorial", list(range(S)), check=True,
                 cycles=cc, transient=ct, **kw)  # fmt: skip
    r = gradient(scene, a.dir, at, steps, "central", list(range(S, 2 * S)), check=False,
                 cycles=cc, transient=ct, **kw)  # fmt: skip
    value = {**at, **{k: getattr(scene.Setup(), k) for k in scene.materials}}
    c, cost = g.info["check"], g.info["cost"]
    f, f_se = g.info["mean"], g.info["mean_se"]
    lines = [
        f"N={a.n} increments={a.increments} solver={a.solver} sigma={at['sigma']} "
        f"Delta={at['delta']} "
        + " ".join(f"h_{k}={h}" for k, h in steps.items())
        + "".join(f" {k}={value[k]}" for k in steps if k in scene.materials),
        f"estimator: gradient(factorial, check=True), seeds 0-{S - 1}, {ct} transient + {cc} "
        f"counted cycles, {cost['runs']} runs, {cost['cycles_run']} cycles, "
        f"{cost['seconds']:.0f} s; rate at the corners {f:.4f} +- {f_se:.4f}",
        f"reference: central differences on seeds {S}-{2 * S - 1} (not used by the "
        f"estimator), the same steps and cycles, {r.info['runs']} runs, "
        f"{r.info['cycles_run']} cycles, {r.info['seconds']:.0f} s; rate at the grid sides "
        f"{r.info['mean']:.4f} +- {r.info['mean_se']:.4f}",
        "",
        "| name | factorial | halved steps | full - halved | central, other seeds | "
        "factorial - central (s.e.) | sweep table slope [neighbours, seeds] | elasticity "
        "(factorial) | elasticity (both pooled) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    rate, rate_se = _pooled([(f, f_se), (r.info["mean"], r.info["mean_se"])])
    for k, name in enumerate(g.names):
        diff = g.value[k] - r.value[k]
        diff_se = np.hypot(g.se[k], r.se[k])
        slope = "none in the tables"
        for label, rows in tables if name in at else ():
            t = _table_slope(rows, at, name)
            if t is not None:
                slope = f"{t[0]:.3f} +- {t[1]:.3f} [{t[2][0]:g}, {t[2][1]:g}; {t[3]}] ({label})"
        pooled, pooled_se = _pooled([(g.value[k], g.se[k]), (r.value[k], r.se[k])])
        e, e_se = _elasticity(value[name], g.value[k], g.se[k], f, f_se)
        ep, ep_se = _elasticity(value[name], pooled, pooled_se, rate, rate_se)
        lines.append(
            f"| {name} | {g.value[k]:.3f} +- {g.se[k]:.3f} | {c['value'][k]:.3f} +- "
            f"{c['se'][k]:.3f} | {c['difference'][k]:+.3f} +- {c['difference_se'][k]:.3f} | "
            f"{r.value[k]:.3f} +- {r.se[k]:.3f} | {diff:+.3f} ({diff_se:.3f}) | {slope} | "
            f"{e:.3f} +- {e_se:.3f} ({100 * e_se / abs(e):.0f} %) | {ep:.3f} +- {ep_se:.3f} "
            f"({100 * ep_se / abs(ep):.0f} %) |"
        )
    for label, rows in tables:
        for name in at:
            t = _table_slope(rows, at, name)
            if t is not None and t[4] is not None:
                lines.append(f"sweep table ({label}) rate at the point: {t[4][0]:.4f} +- "
                             f"{t[4][1]:.4f} over {t[3]} seeds")  # fmt: skip
                break
    return lines


def check(a):
    import csv

    scene = Homogeneous(n=a.n, increments=a.increments)
    steps = dict(sigma=a.h_sigma, delta=a.h_delta)
    if a.h_packing_fraction:
        steps["packing_fraction"] = a.h_packing_fraction
    kw = dict(progress=False, solver=a.solver, preparations=a.preparations)
    tables = []
    for path in a.table:
        with open(path) as f:
            tables.append((Path(path).name, list(csv.DictReader(f))))
    for sigma in a.sigmas:
        at = dict(sigma=sigma, delta=a.delta)
        try:
            lines = _check_point(a, scene, at, steps, tables, kw)
        except ValueError as err:
            lines = [f"N={a.n} sigma={sigma} Delta={a.delta}: not estimated: {err}"]
            grid = {k: h for k, h in steps.items() if k in scene.grid_names}
            if grid != steps:  # the grid derivatives alone (their runs are kept)
                lines += _check_point(a, scene, at, grid, tables, kw)
        append_block(a.out, "gradients.py", sys.argv[1:], lines, ", " + a.machine)


def _value_se(text):
    """``(value, se)`` from ``"v +- s"`` (the first such pair in ``text``)."""
    m = re.search(r"(-?[\d.]+(?:e-?\d+)?) \+- ([\d.]+(?:e-?\d+)?)", text)
    return float(m.group(1)), float(m.group(2))


def _checked(path, n, sigma, delta, name):
    """From a ``check`` file's block at (n, sigma, delta): the derivative in ``name`` by the
    factorial and by the central reference, and the rate at each one's runs, ``[(value, se),
    ...]`` in that order (derivatives first)."""
    for block in Path(path).read_text().split("\n# python"):
        lines = block.splitlines()
        head = [x for x in lines if x.startswith(f"N={n} ")]
        if not head or f" sigma={sigma} Delta={delta} " not in head[0] + " ":
            continue
        row = next(x for x in lines if x.startswith(f"| {name} |")).split("|")
        est = next(x for x in lines if x.startswith("estimator:"))
        ref = next(x for x in lines if x.startswith("reference:"))
        return [_value_se(row[2]), _value_se(row[5]),
                _value_se(est.split("rate at the corners")[1]),
                _value_se(ref.split("rate at the grid sides")[1])]  # fmt: skip
    raise SystemExit(f"{path}: no check block at N={n} sigma={sigma} Delta={delta}")


def _pooled(pairs):
    """The inverse-variance mean of ``[(value, se), ...]`` and its s.e."""
    v, se = np.array(pairs).T
    w = 1 / se**2
    return (w @ v) / w.sum(), 1 / np.sqrt(w.sum())


def extend(a):
    """More seeds for one derivative of ``check``: central differences in ``--name`` on seeds
    the check did not use, pooled with the check file's factorial and central estimates."""
    ct, cc = _ints(a.central, 2)
    scene = Homogeneous(n=a.n, increments=a.increments)
    seeds = list(range(a.seed_from, a.seed_from + a.seeds))
    kw = dict(progress=False, solver=a.solver, preparations=a.preparations)
    for sigma in a.sigmas:
        at = dict(sigma=sigma, delta=a.delta)
        g = gradient(scene, a.dir, at, {a.name: a.h}, "central", seeds, check=False,
                     cycles=cc, transient=ct, **kw)  # fmt: skip
        fac, cen, f_rate, c_rate = _checked(a.pool, a.n, sigma, a.delta, a.name)
        new, new_rate = (g.value[0], g.se[0]), (g.info["mean"], g.info["mean_se"])
        old, old_se = _pooled([fac, cen])
        d, d_se = _pooled([fac, cen, new])
        rate, rate_se = _pooled([f_rate, c_rate, new_rate])
        theta = getattr(scene.Setup(), a.name) if a.name in scene.materials else at[a.name]
        e, e_se = _elasticity(theta, d, d_se, rate, rate_se)
        lines = [
            f"N={a.n} increments={a.increments} solver={a.solver} sigma={sigma} "
            f"Delta={a.delta} h_{a.name}={a.h} {a.name}={theta}",
            f"new: central differences in {a.name} on seeds {seeds[0]}-{seeds[-1]}, {ct} "
            f"transient + {cc} counted cycles, {g.info['runs']} runs, "
            f"{g.info['cycles_run']} cycles, {g.info['seconds']:.0f} s",
            f"d/d{a.name}: new {new[0]:.3f} +- {new[1]:.3f}; {a.pool}: factorial "
            f"{fac[0]:.3f} +- {fac[1]:.3f}, central {cen[0]:.3f} +- {cen[1]:.3f} (pooled "
            f"{old:.3f} +- {old_se:.3f}); new - pooled {new[0] - old:+.3f} "
            f"({np.hypot(new[1], old_se):.3f})",
            f"rate: new {new_rate[0]:.4f} +- {new_rate[1]:.4f}; all pooled {rate:.4f} +- "
            f"{rate_se:.4f}",
            f"all pooled: d/d{a.name} {d:.3f} +- {d_se:.3f}; elasticity d ln rate / d ln "
            f"{a.name} {e:.3f} +- {e_se:.3f} ({100 * e_se / abs(e):.0f} %)",
        ]
        append_block(a.out, "gradients.py", sys.argv[1:], lines, ", " + a.machine)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("compare")
    c.add_argument("--n", type=int, default=500)
    c.add_argument("--increments", type=int, default=20)
    c.add_argument("--solver", default="quasistatic")
    c.add_argument("--sigma", type=float, default=0.004)
    c.add_argument("--delta", type=float, default=0.1)
    c.add_argument("--h-sigma", type=float, default=0.0005)
    c.add_argument("--h-delta", type=float, default=0.01)
    c.add_argument("--seeds", type=int, default=16)
    c.add_argument("--central", default="2:6", help="T:C, transient and counted cycles")
    c.add_argument("--restarts", default="4:4:2:4", help="T:K:s:M, or none")
    c.add_argument("--dir", required=True)
    c.add_argument("--preparations")
    c.add_argument("--out", type=Path, required=True)
    c.add_argument("--machine", default="2-core x86-64 VM, CPU only")
    k = sub.add_parser("check")
    k.add_argument("--n", type=int, default=2000)
    k.add_argument("--increments", type=int, default=20)
    k.add_argument("--solver", default="quasistatic")
    k.add_argument("--sigmas", type=float, nargs="+", default=[0.004, 0.002, 0.006])
    k.add_argument("--delta", type=float, default=0.098)
    k.add_argument("--h-sigma", type=float, default=0.0005)
    k.add_argument("--h-delta", type=float, default=0.01)
    k.add_argument("--h-packing-fraction", type=float, default=0.01, help="0: not taken")
    k.add_argument("--seeds", type=int, default=8, help="S: the estimator on 0..S-1, the "
                   "reference on S..2S-1")  # fmt: skip
    k.add_argument("--central", default="2:6", help="T:C, transient and counted cycles")
    k.add_argument("--table", nargs="*", default=[
        "benchmarks/results/creep_rate_n2000_qs_row.csv",
        "benchmarks/results/creep_rate_n2000_qs_col.csv"])  # fmt: skip
    k.add_argument("--dir", required=True)
    k.add_argument("--preparations")
    k.add_argument("--out", type=Path, required=True)
    k.add_argument("--machine", default="2-core x86-64 VM, CPU only")
    e = sub.add_parser("extend")
    e.add_argument("--n", type=int, default=2000)
    e.add_argument("--increments", type=int, default=20)
    e.add_argument("--solver", default="quasistatic")
    e.add_argument("--sigmas", type=float, nargs="+", default=[0.006, 0.002])
    e.add_argument("--delta", type=float, default=0.098)
    e.add_argument("--name", default="packing_fraction")
    e.add_argument("--h", type=float, default=0.01, help="half step in --name")
    e.add_argument("--seed-from", type=int, default=16)
    e.add_argument("--seeds", type=int, default=20)
    e.add_argument("--central", default="2:6", help="T:C, transient and counted cycles")
    e.add_argument("--pool", default="benchmarks/results/gradients_check_n2000.txt")
    e.add_argument("--dir", required=True)
    e.add_argument("--preparations")
    e.add_argument("--out", type=Path, required=True)
    e.add_argument("--machine", default="2-core x86-64 VM, CPU only")
    a = p.parse_args()
    {"compare": compare, "check": check, "extend": extend}[a.cmd](a)


if __name__ == "__main__":
    main()
