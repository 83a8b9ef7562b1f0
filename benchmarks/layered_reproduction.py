"""Layered scene against the paper: rest angle, creep profiles, arrest.

Usage: python benchmarks/layered_reproduction.py [--out-dir layered_runs] [--cycles 20]

1. Rest angle at the paper's size (N = 2000, l_x = 125, g_y = 0.01): paper ~0.09.
2. Profiles at Delta0 = 0.1, y0 = 45 for g_x = 0.0008, 0.0006, 0.0004 (the
   paper's) and 0.0003, 0.0002 on a narrower strip that keeps the paper's
   depth (N = 500, l_x = 31.25), and y0 = 90 at g_x = 0.0002. A run whose
   slope flows when g_x is applied is reported as such. Paper: surface-maximal
   profiles decaying with depth; arrest at g_x = 0.0004 and for y0 above ~90.
Writes one HDF5 file per run and profiles.png in --out-dir.
"""

import argparse
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jaxcreep import io, plots, runner  # noqa: E402
from jaxcreep.scenes import layered as lay  # noqa: E402
from jaxcreep.scenes import layered_measurements as lay_m  # noqa: E402
from jaxcreep.status import SimulationError  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--out-dir", default="layered_runs")
    p.add_argument("--cycles", type=int, default=20)
    p.add_argument("--transient", type=int, default=5)
    p.add_argument("--skip-rest-angle", action="store_true")
    a = p.parse_args()
    out = Path(a.out_dir)
    out.mkdir(exist_ok=True)
    if not a.skip_rest_angle:
        t0 = time.perf_counter()
        scene = lay.Layered(n=2000)
        packing, state, nb, _ = scene.prepare(0, setup=lay.Setup(lx=125.0, yb=10.0))
        ra = lay_m.rest_angle(scene, packing, state, nb, 0.01, 0.005)
        print(
            f"rest angle N=2000 lx=125: gx_over_gy = {ra.gx_over_gy:.4f} "
            f"(theta = {np.degrees(np.arctan(ra.gx_over_gy)):.2f} deg; paper ~0.09, 5 deg) "
            f"in {time.perf_counter() - t0:.0f} s",
            flush=True,
        )
    runs = [
        (0.0008, 45.0),
        (0.0006, 45.0),
        (0.0004, 45.0),
        (0.0003, 45.0),
        (0.0002, 45.0),
        (0.0002, 90.0),
    ]
    files = []
    print(
        f"{'gx':>8} {'y0':>5} {'surface du/cycle':>18} {'s.e.':>8} {'deep du (y<y0)':>15} {'s':>6}"
    )
    for gx, y0 in runs:
        path = out / f"layered_gx{gx:g}_y0{y0:g}.h5"
        t0 = time.perf_counter()
        try:
            res = runner.run(
                lay.Layered(n=500),
                path,
                gx=gx,
                delta0=0.1,
                y0=y0,
                cycles=a.cycles,
                transient=a.transient,
                setup=lay.Setup(lx=31.25, yb=10.0),
                progress=False,
            )
        except SimulationError as e:
            print(f"{gx:>8g} {y0:>5g}  failed: {e} ({time.perf_counter() - t0:.0f} s)", flush=True)
            continue
        y, du, err = (res["summary"][k] for k in ("y", "du", "du_err"))
        top = np.argmax(y)
        deep = du[y < y0].mean()
        print(
            f"{gx:>8g} {y0:>5g} {du[top]:>18.5f} {err[top]:>8.5f} {deep:>15.5f} "
            f"{time.perf_counter() - t0:>6.0f}",
            flush=True,
        )
        files.append(path)
    fig = plots.layered_figure([io.read(f) for f in files])
    fig.savefig(out / "profiles.png", dpi=110)
    print(f"wrote {out / 'profiles.png'}")


if __name__ == "__main__":
    main()
