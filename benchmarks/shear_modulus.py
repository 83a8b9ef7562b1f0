"""The shear modulus G of the homogeneous packings, and the paper's shift time l_y / (eta G).

Usage:
  python benchmarks/shear_modulus.py [--sizes 200 500 2000] [--seeds 2] [--sigma 0.004]

For each N and seed: the prepared packing relaxed by FIRE at ``sigma``, then at ``sigma +
1e-5``; G = 1e-5 / (the strain between the two). The feedback d(shift)/dt = eta (sigma -
sigma_m) relaxes the shift on tau = l_y / (eta G) (printed at the paper's eta = 0.03), the
time scale that decides which limit of the paper's protocol its period of 1e4 is near
(docs/solvers.md). One block is printed and appended to benchmarks/results/shear_modulus.txt
with its command, date, commit and machine.
"""

import argparse
import datetime
import os
import platform
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from _results import commit  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import boxes  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[200, 500, 2000])
    p.add_argument("--seeds", type=int, default=2)
    p.add_argument("--sigma", type=float, default=0.004)
    a = p.parse_args()
    lines = [
        "# python benchmarks/shear_modulus.py " + " ".join(sys.argv[1:]),
        f"# {datetime.date.today()}, commit {commit()}, "
        f"{platform.processor() or platform.machine()} {os.cpu_count()} cores, float64",
        "| N | seed | l_y | G | tau = l_y / (0.03 G) |",
        "|---|---|---|---|---|",
    ]
    print("\n".join(lines), flush=True)
    for n in a.sizes:
        scene = jaxcreep.Homogeneous(n=n)
        for seed in range(a.seeds):
            prep = scene.prepare(seed)
            state, nb, strains = prep.state, prep.nb, []
            for sigma in (a.sigma, a.sigma + 1e-5):
                params = scene.make_params(sigma=sigma)
                state, nb, *_ = jaxcreep.relax_state(scene, state, prep.packing, params, nb)
                strains.append(float(boxes.strain(state.shift, state.wraps, prep.packing.lengths)))
            g = 1e-5 / (strains[1] - strains[0])
            ly = float(prep.packing.lengths[1])
            lines.append(f"| {n} | {seed} | {ly:.1f} | {g:.3f} | {ly / (0.03 * g):.3g} |")
            print(lines[-1], flush=True)
    with open(Path(__file__).parent / "results" / "shear_modulus.txt", "a") as f:
        f.write("\n".join(lines) + "\n\n")


if __name__ == "__main__":
    main()
