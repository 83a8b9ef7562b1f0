"""The stability side of local rheology: the bulk friction mu = sigma_y / P against pressure,
and the slope's rest angle against g_y at the pressure where it gives way.

Usage:
  python benchmarks/local_rheology.py bulk [--n 2000] [--seeds 0 1 2] [--phis 0.88 ... 1.5]
  python benchmarks/local_rheology.py slope [--n 2000] [--lx 125] [--seeds 0 1 2]
                                            [--gys 0.0005 0.001 0.003 0.01]
  python benchmarks/local_rheology.py plot     # -> docs/local_rheology.png

bulk: for each packing fraction and seed, the homogeneous box's dynamic yield stress
(sigma_c from above: flowing at 0.08, lowered in steps of 0.0005 until it arrests) and its
static yield stress (the sigma = 0 packing loaded in steps of 0.0005 until it flows), each
with the pair virial pressure P of the state that held. Rows go to
benchmarks/results/local_rheology_bulk.csv (resumable: rows already there are skipped).

slope: for each g_y and seed, a deposit of N disks on l_x, g_x/g_y raised in steps of
0.005 until the slope flows (the rest angle, the last ratio that held), the height where
it gave way (jaxcreep.failure_height on the flowing relaxation's displacements) and the
pressure there (the last stable state's pressure profile in 5-wide bins). Rows go to
benchmarks/results/local_rheology_slope.csv.

plot: mu = sigma_y / P against P for both yields (mean and s.e. over seeds at each packing
fraction) with tan(theta_0) = g_x/g_y at rest against the pressure at the failure height.
"""

import argparse
import csv
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _results import append_row  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import disks  # noqa: E402
from jaxcreep.physics import homogeneous as hom  # noqa: E402
from jaxcreep.physics import layered as lay  # noqa: E402
from jaxcreep.scenes import homogeneous_measurements as hom_m  # noqa: E402
from jaxcreep.scenes import layered_measurements as lay_m  # noqa: E402
from jaxcreep.scenes.homogeneous import Homogeneous  # noqa: E402
from jaxcreep.scenes.layered import Layered  # noqa: E402

RESULTS = Path(__file__).parent / "results"
BULK = RESULTS / "local_rheology_bulk.csv"
SLOPE = RESULTS / "local_rheology_slope.csv"
BULK_FIELDS = "n phi seed protocol sigma_y pressure p0 levels seconds".split()
SLOPE_FIELDS = "n lx gy seed ratio failure_height pressure surface seconds".split()


def _rows(path):
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


def bulk(a):
    done = {(r["n"], r["phi"], r["seed"], r["protocol"]) for r in _rows(BULK)}
    scene = Homogeneous(n=a.n)
    for phi in a.phis:
        for seed in a.seeds:
            keys = [(str(a.n), str(phi), str(seed), k) for k in ("dynamic", "static")]
            if all(k in done for k in keys):
                continue
            prep = scene.prepare(seed, setup=hom.Setup(packing_fraction=phi))
            free = scene.make_params()
            p0 = jaxcreep.relax_at(scene, prep.state, prep.nb, prep.packing, free).info.pressure
            for key, measure in zip(keys, ("dynamic", "static"), strict=True):
                if key in done:
                    continue
                t0 = time.perf_counter()
                if measure == "dynamic":
                    res = hom_m.critical_stress(scene, prep.packing, prep.state, prep.nb, 0.08)
                else:
                    res = hom_m.static_yield(scene, prep.packing, prep.state, prep.nb)
                append_row(
                    BULK,
                    BULK_FIELDS,
                    dict(
                        n=a.n,
                        phi=phi,
                        seed=seed,
                        protocol=measure,
                        sigma_y=f"{res.sigma_c:.6g}",
                        pressure=f"{res.pressure:.6g}",
                        p0=f"{float(p0):.6g}",
                        levels=len(res.sigmas),
                        seconds=f"{time.perf_counter() - t0:.1f}",
                    ),
                )


def slope(a):
    done = {(r["n"], r["lx"], r["gy"], r["seed"]) for r in _rows(SLOPE)}
    scene = Layered(n=a.n, max_steps=a.max_steps)
    setup = lay.Setup(lx=a.lx, yb=10.0, bin_width=5.0)
    for gy in a.gys:
        for seed in a.seeds:
            if (str(a.n), str(a.lx), str(gy), str(seed)) in done:
                continue
            t0 = time.perf_counter()
            params = scene.make_params(gy=gy, force_tol=a.force_tol * gy / 0.01)
            prep = scene.prepare(seed, params, setup)
            res = lay_m.rest_angle(scene, prep.packing, prep.state, prep.nb, gy, 0.005, 0.5, params)
            mobile = ~np.asarray(prep.packing.frozen)
            r0 = np.asarray(lay.unwrapped(res.state, prep.packing))
            height, pressure = float("nan"), float("nan")
            if res.failed is not None:
                r1 = np.asarray(lay.unwrapped(res.failed, prep.packing))
                height = lay_m.failure_height(r0[mobile, 1], (r1 - r0)[mobile, 0], 5.0)
                out = jaxcreep.relax_at(scene, res.state, res.nb, prep.packing, params)
                w = np.asarray(
                    disks.pair_virials(
                        res.state.s,
                        out.aux.nbrs,
                        scene.box(res.state, prep.packing),
                        prep.packing.radii,
                        params.v0,
                    )
                )
                centers = np.arange(2.5, r0[:, 1].max() + 5.0, 5.0)
                profile = lay_m.pressure_profile(
                    r0[None, None, :, 1].repeat(2, 1),
                    w[None, None].repeat(2, 1),
                    np.array([a.lx]),
                    0,
                    centers,
                    5.0,
                )[0]
                pressure = float(np.interp(height, centers, profile))
            surface = float(lay.surface_height(res.state, prep.packing, scene.surface_bins))
            append_row(
                SLOPE,
                SLOPE_FIELDS,
                dict(
                    n=a.n,
                    lx=a.lx,
                    gy=gy,
                    seed=seed,
                    ratio=f"{res.gx_over_gy:.6g}" if res.flowed else f">={res.gx_over_gy:.6g}",
                    failure_height=f"{height:.4g}",
                    pressure=f"{pressure:.4g}",
                    surface=f"{surface:.4g}",
                    seconds=f"{time.perf_counter() - t0:.1f}",
                ),
            )


def _stats(values):
    v = np.asarray(values, np.float64)
    return v.mean(), (v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else np.nan)


def plot(a):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    rows = _rows(BULK)
    for measure, style in (("dynamic", "ko-"), ("static", "C0s-")):
        table = {}
        for r in rows:
            if r["protocol"] == measure:
                table.setdefault(float(r["phi"]), []).append(r)
        p, mu = [], []
        for phi in sorted(table):
            rs = table[phi]
            p.append(_stats([float(r["pressure"]) for r in rs]))
            mu.append(_stats([float(r["sigma_y"]) / float(r["pressure"]) for r in rs]))
        if p:
            p, mu = np.array(p), np.array(mu)
            label = f"box, {measure} yield sigma_y / P"
            ax.errorbar(p[:, 0], mu[:, 0], xerr=p[:, 1], yerr=mu[:, 1], fmt=style, label=label)
    table = {}
    for r in _rows(SLOPE):
        if not r["ratio"].startswith(">") and r["pressure"] != "nan":
            table.setdefault(float(r["gy"]), []).append(r)
    pts = []
    for gy in sorted(table):
        rs = table[gy]
        pts.append(
            (*_stats([float(r["pressure"]) for r in rs]), *_stats([float(r["ratio"]) for r in rs]))
        )
    if pts:
        pts = np.array(pts)
        ax.errorbar(
            pts[:, 0],
            pts[:, 2],
            xerr=pts[:, 1],
            yerr=pts[:, 3],
            fmt="C3^",
            label="slope, tan(theta_0) at the failure pressure",
        )
        for (gy, _), (x, _, y, _) in zip(sorted(table.items()), pts, strict=True):
            ax.annotate(
                f"g_y={gy:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7
            )
    ax.axhline(0.09, color="0.5", ls=":", lw=1, label="paper's rest angle 0.09")
    ax.set_xlabel("pressure P")
    ax.set_ylabel(r"friction $\mu$")
    ax.set_xscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(__file__).parent.parent / "docs" / "local_rheology.png"
    fig.savefig(out, dpi=120)
    print(f"wrote {out}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=("bulk", "slope", "plot"))
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--phis", type=float, nargs="+", default=[0.88, 0.94, 1.05, 1.2, 1.35, 1.5])
    p.add_argument("--lx", type=float, default=125.0)
    p.add_argument("--gys", type=float, nargs="+", default=[0.0005, 0.001, 0.003, 0.01])
    p.add_argument("--max-steps", type=int, default=2_000_000)
    p.add_argument("--force-tol", type=float, default=1e-8, help="at g_y = 0.01 (scaled by g_y)")
    a = p.parse_args()
    dict(bulk=bulk, slope=slope, plot=plot)[a.what](a)


if __name__ == "__main__":
    main()
