"""sigma_c at the paper's size (N = 2000, l = 125) by the descending-stress protocol, and
what each descent costs.

Usage: python benchmarks/critical_stress.py [--n 2000] [--seeds 0 1 2] [--solver fire]
    [--option NAME=VALUE ...] [--sigma-start 0.02] [--sigma-step 0.0005] [--out FILE]

Prints one line per seed (sigma_c, the stress levels tried, the FIRE steps of the descent
and its wall seconds, the preparation not counted) and the mean; the paper reports sigma_c ~
0.009. ``--solver slow-shift`` or ``quasistatic`` relaxes each stress by that solver's hold
(the shift moved to sigma_m = sigma through adiabatically relaxed disks) instead of FIRE;
``--option shift_step=1e-3 --option move_tol=0`` sets that solver's options (its defaults
otherwise).
With ``--out`` the lines are appended there as one block headed by the command, date,
commit and machine.
"""

import argparse
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _results import append_block  # noqa: E402

from jaxcreep import solvers  # noqa: E402
from jaxcreep.scenes import homogeneous as hom  # noqa: E402
from jaxcreep.scenes import homogeneous_measurements as hom_m  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--sigma-start", type=float, default=0.02)
    p.add_argument("--sigma-step", type=float, default=0.0005)
    p.add_argument("--solver", choices=hom_m.DESCENT_SOLVERS, default="fire")
    p.add_argument("--option", action="append", default=[], help="NAME=VALUE of the solver")
    p.add_argument("--out", default=None, help="append the lines to this file")
    a = p.parse_args()
    options = {k: float(v) for k, v in (o.split("=", 1) for o in a.option)}
    solver = solvers.SOLVERS[a.solver].make(**options)
    label = a.solver + "".join(f" {k}={v:g}" for k, v in options.items())
    values, lines = [], []
    for seed in a.seeds:
        scene = hom.Homogeneous(n=a.n)
        packing, state, nb, _ = scene.prepare(seed)
        steps = []
        t0 = time.perf_counter()
        res = hom_m.critical_stress(
            scene,
            packing,
            state,
            nb,
            a.sigma_start,
            a.sigma_step,
            progress=lambda sigma, status, strain, k, steps=steps: steps.append(k),
            solver=solver,
        )
        values.append(res.sigma_c)
        lines.append(
            f"N={a.n} {label} l={float(packing.lengths[0]):.1f} seed={seed}: "
            f"sigma_c = {res.sigma_c:.5f} ({len(res.sigmas)} stress levels, "
            f"{sum(steps)} FIRE steps, {time.perf_counter() - t0:.1f} s)"
        )
        print(lines[-1], flush=True)
    v = np.array(values)
    err = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    lines.append(f"sigma_c = {v.mean():.5f} +- {err:.5f} (mean +- s.e. over {len(v)} seeds)")
    print(lines[-1])
    if a.out:
        append_block(a.out, "critical_stress.py", sys.argv[1:], lines, ", kernel native")


if __name__ == "__main__":
    main()
