"""Two solvers' creep rates on the same points, paired seed by seed, from creep_rate.py's CSVs.

Usage:
  python benchmarks/compare_rates.py A.csv B.csv [--names A,B] [--out results.txt]
      [--png figure.png]

A.csv and B.csv (each also ``x.csv+y.csv``, read together) are ``benchmarks/creep_rate.py``
outputs of two sweeps of the same points (the same seeds, stresses and amplitudes; for
example the paper-size table by FIRE and by the slow-shift solver). For every (Delta, sigma)
held by both solvers in at least two common seeds the table gives each solver's seed mean,
the ratio of the means A/B, and the paired difference A - B (mean over the common seeds, with
its standard error), in units of the creep rate per cycle. A point that flowed under one
solver only is listed as such. The paired difference removes the seed-to-seed spread that
both solvers share (the packings are the same). ``--png`` draws both solvers' seed means
(with their standard errors over the seeds that held) against sigma, one curve per Delta
(against Delta for points of a single sigma), and their ratio.
"""

import argparse
import csv
import datetime
import platform
import sys
from pathlib import Path

import numpy as np
from _results import commit


def read(paths):
    """{(delta, sigma): {seed: (status, deps)}} from creep_rate.py CSVs (``a.csv+b.csv``)."""
    out = {}
    for path in paths.split("+"):
        rows = list(csv.DictReader(open(path, newline="")))
        for row in rows:
            key = (round(float(row["delta"]), 9), round(float(row["sigma"]), 9))
            deps = float(row["deps"]) if row["deps"] else float("nan")  # empty: it flowed
            out.setdefault(key, {})[int(row["seed"])] = (int(row["status"]), deps)
    return out


def compare(a, b, names):
    """The lines of the paired table of ``a`` against ``b``."""
    na, nb = names
    lines = [
        f"| Delta | sigma | {na} | {nb} | {na}/{nb} | {na} - {nb} (paired, s.e.) | seeds |",
        "|---|---|---|---|---|---|---|",
    ]
    for key in sorted(set(a) & set(b)):
        pa, pb = a[key], b[key]
        seeds = sorted(set(pa) & set(pb))
        held_a = [s for s in seeds if pa[s][0] == 0]
        held_b = [s for s in seeds if pb[s][0] == 0]
        both = [s for s in seeds if s in held_a and s in held_b]
        cells = [f"{key[0]:g}", f"{key[1]:g}"]
        for held, p in ((held_a, pa), (held_b, pb)):
            v = [p[s][1] for s in held]
            cells.append(f"{np.mean(v):.4g}" if v else "flows")
        if len(both) >= 2:
            ma = np.mean([pa[s][1] for s in both])
            mb = np.mean([pb[s][1] for s in both])
            d = np.array([pa[s][1] - pb[s][1] for s in both])
            ratio = f"{ma / mb:.2f}" if mb > 1e-12 else "-"
            diff = f"{d.mean():+.4g} +- {d.std(ddof=1) / np.sqrt(d.size):.2g}"
        else:
            ratio, diff = "-", "-"
        held = f"{len(both)} of {len(seeds)} held by both"
        lines.append("| " + " | ".join([*cells, ratio, diff, held]) + " |")
    return lines


def figure(a, b, names, out):
    """Both solvers' seed means against sigma per Delta (log scale), and the ratio A/B; for
    points of one sigma (a column of the table), against Delta."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    common = set(a) & set(b)
    column = len({k[1] for k in common}) == 1 and len(common) > 1
    if column:  # swap the axes' roles: one curve, x = Delta
        a = {(k[1], k[0]): v for k, v in a.items()}
        b = {(k[1], k[0]): v for k, v in b.items()}
        common = set(a) & set(b)
    curve, x_name = ("sigma", "Delta") if column else ("Delta", "sigma")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for delta in sorted({k[0] for k in common}):
        keys = sorted(k for k in common if k[0] == delta)
        ratio = []
        for p, name, style in ((a, names[0], "s--"), (b, names[1], "o-")):
            sig, mean, err = [], [], []
            for k in keys:
                v = [d for st, d in p[k].values() if st == 0]
                if v:
                    sig.append(k[1])
                    mean.append(np.mean(v))
                    err.append(np.std(v, ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0)
            label = f"{name}, {curve}={delta:g}"
            axes[0].errorbar(sig, mean, err, fmt=style, capsize=2, label=label)
        for k in keys:
            va = [d for st, d in a[k].values() if st == 0]
            vb = [d for st, d in b[k].values() if st == 0]
            if va and vb and min(np.mean(va), np.mean(vb)) > 1e-12:  # not round-off zeros
                ratio.append((k[1], np.mean(va) / np.mean(vb)))
        if ratio:
            axes[1].plot(*zip(*ratio, strict=True), "o-", label=f"{curve}={delta:g}")
    axes[0].set(xlabel=x_name, ylabel="delta eps per cycle", yscale="symlog" if column else "log")
    if column:
        axes[0].set_yscale("symlog", linthresh=1e-3)
    axes[0].set_title("seed means (s.e. over the seeds that held)", fontsize=9)
    axes[1].set(xlabel=x_name, ylabel=f"{names[0]} / {names[1]}")
    axes[1].set_title("ratio of the seed means", fontsize=9)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"figure: {out}")


def main():
    """Command line: see the module docstring."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a")
    p.add_argument("b")
    p.add_argument("--names", default="A,B", help="the two columns' names")
    p.add_argument("--out", default=None, help="also write the table here")
    p.add_argument("--png", default=None, help="also draw the two solvers' rates here")
    args = p.parse_args()
    names = args.names.split(",")
    if len(names) != 2:
        p.error("--names must be two comma-separated names")
    head = [
        f"# python benchmarks/compare_rates.py {' '.join(sys.argv[1:])}",
        f"# {datetime.date.today()}, commit {commit()}, machine {platform.machine()} "
        f"{platform.system()} (an analysis of the two CSVs: no simulation)",
    ]
    a, b = read(args.a), read(args.b)
    text = "\n".join([*head, *compare(a, b, names)]) + "\n"
    print(text, end="")
    if args.out:
        Path(args.out).write_text(text)
    if args.png:
        figure(a, b, names, args.png)


if __name__ == "__main__":
    main()
