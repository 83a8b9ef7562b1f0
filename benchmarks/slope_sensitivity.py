"""The slope's gradient, d(surface advance per cycle)/d(g_x, Delta_0, y_0), pooled over
`jaxcreep slope-sensitivity` calls on disjoint seeds, with the elasticities.

Usage:
  python benchmarks/slope_sensitivity.py --common "--n 2000 --lx 125 --cycles 6 \\
      --transient 2 --max-steps 200000 --out RUNS/slope2000 --quiet" \\
      --part "--seeds 8" --part "--seed 8 --seeds 24 --no-check" \\
      --out benchmarks/results/slope_sensitivity_n2000.txt

Each part is one `jaxcreep slope-sensitivity` command line (the common options, then its
own); a part whose runs are in the folder already is read back from its files, so a part
run before by the command costs nothing here. The block gives every part's printed report,
then ``jaxcreep.sensitivity.pooled`` of them all: each derivative with its standard error
over all the seeds, and the elasticity d ln a / d ln theta = theta g / a (a: the mean
advance per cycle over all the seeds; the gradient's and the advance's relative errors in
quadrature).
"""

import argparse
import shlex
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _results import append_block  # noqa: E402

from jaxcreep import sensitivity  # noqa: E402
from jaxcreep.cli import build_parser  # noqa: E402
from jaxcreep.scenes.layered_commands import gradient_of  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--common", default="", help="options of every part")
    p.add_argument("--part", action="append", required=True, help="one part's own options")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--machine", default="2-core x86-64 VM, CPU only")
    a = p.parse_args()
    parser, parts, lines = build_parser(), [], []
    for own in a.part:
        args = parser.parse_args(["slope-sensitivity", *shlex.split(a.common), *shlex.split(own)])
        g = gradient_of(args)
        parts.append((args, g))
        lines += [f"part `{own}`: seeds {args.seed}-{args.seed + args.seeds - 1}"]
        lines += sensitivity.report(g) + [""]
    args = parts[0][0]
    g = sensitivity.pooled(*[g for _, g in parts])
    f, f_se, seeds = g.info["mean"], g.info["mean_se"], g.info["per_seed"].shape[0]
    cost = g.info["cost"]
    lines += [
        f"pooled over {seeds} seeds ({cost['runs']} runs, {cost['cycles_run']} cycles, "
        f"{cost['seconds']:.0f} s in all the parts): mean advance per cycle {f:.4g} +- "
        f"{f_se:.2g}",
        "",
        "| name | at | d(advance)/d(name) | s.e. / value | elasticity d ln a / d ln name |",
        "|---|---|---|---|---|",
    ]
    for k, name in enumerate(g.names):
        theta, v, se = getattr(args, name), g.value[k], g.se[k]
        e = theta * v / f
        e_se = abs(e) * np.hypot(se / v, f_se / f)
        lines.append(
            f"| {name} | {theta:g} | {v:.5g} +- {se:.2g} | {100 * se / abs(v):.0f} % | "
            f"{e:.3f} +- {e_se:.3f} ({100 * e_se / abs(e):.0f} %) |"
        )
    argv = [shlex.quote(x) for x in sys.argv[1:]]
    append_block(a.out, "slope_sensitivity.py", argv, lines, ", " + a.machine)


if __name__ == "__main__":
    main()
