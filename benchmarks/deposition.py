"""FIRE steps the layered deposition needs: each seed deposited in one budget of max_steps,
at two budgets, and by the default continuation (``SETTLE_ROUNDS`` budgets).

Usage:
  python benchmarks/deposition.py --out benchmarks/results/deposition_budgets.txt

At N = 2000, l_x = 125, g_y = 0.003 (the paper-size slope), seeds 0 .. S-1: whether the
settling converges within one budget of each ``--budgets`` value (``SETTLE_ROUNDS`` set to
1), and within the default rounds of the first budget; the wall seconds of each deposition.
"""

import argparse
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

from _results import append_block  # noqa: E402

from jaxcreep import Layered  # noqa: E402
from jaxcreep.scenes import layered as scene_module  # noqa: E402
from jaxcreep.status import SimulationError  # noqa: E402


def _deposited(scene, seed, setup):
    """``"settles"`` or ``"fails"`` and the wall seconds."""
    t0 = time.perf_counter()
    try:
        scene.prepare(seed, scene.make_params(gy=0.003), setup)
        out = "settles"
    except SimulationError:
        out = "fails"
    return out, time.perf_counter() - t0


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--lx", type=float, default=125.0)
    p.add_argument("--seeds", type=int, default=8)
    p.add_argument("--budgets", type=int, nargs="+", default=[100_000, 200_000])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--machine", default="2-core x86-64 VM, CPU only")
    a = p.parse_args()
    setup = Layered.Setup(lx=a.lx)
    rounds = scene_module.SETTLE_ROUNDS
    head = [f"one budget of {b}" for b in a.budgets] + [f"{rounds} budgets of {a.budgets[0]}"]
    lines = [
        f"N={a.n} lx={a.lx} gy=0.003 (FIRE under (0, -g_y) from a loose strip)",
        "",
        "| seed | " + " | ".join(head) + " |",
        "|---|" + "---|" * len(head),
    ]
    for seed in range(a.seeds):
        cells = []
        scene_module.SETTLE_ROUNDS = 1
        for budget in a.budgets:
            out, s = _deposited(Layered(n=a.n, max_steps=budget), seed, setup)
            cells.append(f"{out} ({s:.1f} s)")
        scene_module.SETTLE_ROUNDS = rounds
        out, s = _deposited(Layered(n=a.n, max_steps=a.budgets[0]), seed, setup)
        cells.append(f"{out} ({s:.1f} s)")
        lines.append(f"| {seed} | " + " | ".join(cells) + " |")
    append_block(a.out, "deposition.py", sys.argv[1:], lines, ", " + a.machine)


if __name__ == "__main__":
    main()
