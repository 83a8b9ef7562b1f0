"""sigma_c at the paper's size (N = 2000, l = 125) by the descending-stress protocol.

Usage: python benchmarks/critical_stress.py [--n 2000] [--seeds 0 1 2] [--solver slow-shift]
Prints one line per seed and the mean; the paper reports sigma_c ~ 0.009. ``--solver
slow-shift`` relaxes each stress by the slow-shift solver's hold (the paper's dynamics with
the disks adiabatic) instead of FIRE.
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jaxcreep import solvers  # noqa: E402
from jaxcreep.scenes import homogeneous as hom  # noqa: E402
from jaxcreep.scenes import homogeneous_measurements as hom_m  # noqa: E402


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--sigma-start", type=float, default=0.02)
    p.add_argument("--sigma-step", type=float, default=0.0005)
    p.add_argument("--solver", choices=("fire", "slow-shift"), default="fire")
    a = p.parse_args()
    solver = solvers.SOLVERS[a.solver].make()
    values = []
    for seed in a.seeds:
        t0 = time.perf_counter()
        scene = hom.Homogeneous(n=a.n)
        packing, state, nb, _ = scene.prepare(seed)
        res = hom_m.critical_stress(
            scene, packing, state, nb, a.sigma_start, a.sigma_step, solver=solver
        )
        values.append(res.sigma_c)
        print(
            f"N={a.n} {a.solver} l={float(packing.lengths[0]):.1f} seed={seed}: "
            f"sigma_c = {res.sigma_c:.5f} "
            f"({len(res.sigmas)} stress levels, {time.perf_counter() - t0:.1f} s)",
            flush=True,
        )
    v = np.array(values)
    err = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else float("nan")
    print(f"sigma_c = {v.mean():.5f} +- {err:.5f} (mean +- s.e. over {len(v)} seeds; paper ~0.009)")


if __name__ == "__main__":
    main()
