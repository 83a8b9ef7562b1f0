"""The creep rate against the breathing time scale: each finite-period solver's rate as a
fraction of the quasistatic limit on the same seeds, against Lambda = eta G (period / 2) / l_y
(the ramp's time in units of the shift's relaxation time), from the raw files of
``solver_bias.py`` (docs/solvers.md, "Against the period").

Usage: python benchmarks/time_scale.py [--runs benchmarks/results/quasistatic_period.txt
    benchmarks/results/overdamped_period_n500.txt]
    [--moduli benchmarks/results/shear_modulus.txt] [--png docs/time_scale.png]

Prints one row per (N, sigma, seeds, solver): the period and eta it ran at, Lambda, the rate
and its ratio to the block's reference (the limit, on the block's seeds); draws the ratio
against Lambda, one marker per N, filled at sigma = 0.004 and open at 0.007, the overdamped
dynamics as crosses, and FIRE's ratio in a panel of its own at the right. G is the mean over
the seeds of ``--moduli`` at that N, l_y the box side it gives.
"""

import argparse
import re
from collections import defaultdict

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from solver_bias import parse_solver  # noqa: E402

from jaxcreep import solvers  # noqa: E402

BLOCK = re.compile(r"^N=(\d+) increments=\d+ sigma=([\d.]+) Delta=([\d.]+) seeds=([\d-]+)")
ROW = re.compile(
    r"^\| ([a-z][\w:=.,-]*) \| (\d+)/(\d+) \| ([\d.]+) \+- ([\d.]+) \|.*?\| ([\d.]+) \|"
)


def moduli(path):
    """{N: (mean G, l_y)} from shear_modulus.py's tables."""
    by = defaultdict(list)
    for line in open(path):
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 5 and cells[0].isdigit():
            by[int(cells[0])].append((float(cells[3]), float(cells[2])))
    return {n: (sum(g for g, _ in v) / len(v), v[0][1]) for n, v in by.items()}


def timing(spec):
    """(kind, eta, period) of a solver spec such as ``slow-shift:period=3e5`` (the solver's
    defaults where the spec is silent); None for the limit and FIRE."""
    name, values = parse_solver(spec)
    if name not in ("slow-shift", "overdamped"):
        return None
    values = {**solvers.SOLVERS[name].DEFAULTS, **values}
    if values["period"] == float("inf"):
        return None
    return name, float(values["eta"]), float(values["period"])


def rows(path, mod):
    """Dicts per (block, solver row) of ``path`` with Lambda where the solver has a period."""
    out, block = [], None
    for line in open(path):
        m = BLOCK.match(line)
        if m:
            block = dict(n=int(m[1]), sigma=float(m[2]), delta=float(m[3]), seeds=m[4])
            continue
        m = ROW.match(line)
        if m and block:
            g, ly = mod[block["n"]]
            t = timing(m[1])
            lam = None if t is None else t[1] * g * (t[2] / 2) / ly
            out.append(dict(block, solver=m[1], held=f"{m[2]}/{m[3]}", rate=float(m[4]),
                            se=float(m[5]), ratio=float(m[6]), timing=t, lam=lam))  # fmt: skip
    return out


def figure(data, png):
    fig, (ax, side) = plt.subplots(
        1, 2, figsize=(8.5, 4.2), sharey=True, gridspec_kw=dict(width_ratios=(6, 1))
    )
    markers = {200: "^", 500: "o", 2000: "s", 8000: "D"}
    colors = {200: "C3", 500: "C0", 2000: "C1", 8000: "C2"}
    finite = [r for r in data if r["lam"] is not None]
    for (n, sigma, kind, seeds), group in sorted(_groups(finite).items()):
        group.sort(key=lambda r: r["lam"])
        face = colors[n] if sigma == 0.004 else "none"
        ax.plot([r["lam"] for r in group], [r["ratio"] for r in group],
                marker="x" if kind == "overdamped" else markers[n], mfc=face, color=colors[n],
                ls="--" if kind == "overdamped" else "-",
                label=f"N={n}, sigma={sigma:g}, {kind}, seeds {seeds}")  # fmt: skip
    fire = [r for r in data if r["solver"] == "fire"]
    for i, r in enumerate(sorted(fire, key=lambda r: (r["sigma"], r["n"]))):
        side.plot([i], [r["ratio"]], markers[r["n"]], color=colors[r["n"]],
                  mfc=colors[r["n"]] if r["sigma"] == 0.004 else "none")  # fmt: skip
    for a in (ax, side):
        a.axhline(1.0, color="k", lw=0.8)
        a.axhline(0.9, color="k", lw=0.5, ls=":")
        a.grid(alpha=0.3)
    ax.set_xscale("log")
    ax.set_xlabel("Lambda = eta G (period / 2) / l_y")
    ax.set_ylabel("creep rate / the quasistatic limit")
    ax.set_title("finite periods (20 increments per half cycle, Delta = 0.1)", fontsize=9)
    side.set_xticks([])
    side.set_xlim(-1, len(fire))
    side.set_title("FIRE", fontsize=9)
    side.legend(*ax.get_legend_handles_labels(), fontsize=7, loc="center left",
                bbox_to_anchor=(1.05, 0.5))  # fmt: skip
    fig.tight_layout()
    fig.savefig(png, dpi=130)


def _groups(finite):
    out = defaultdict(list)
    for r in finite:
        out[(r["n"], r["sigma"], r["timing"][0], r["seeds"])].append(r)
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument(
        "--runs",
        nargs="+",
        default=[
            "benchmarks/results/quasistatic_period.txt",
            "benchmarks/results/overdamped_period_n500.txt",
        ],
    )
    p.add_argument("--moduli", default="benchmarks/results/shear_modulus.txt")
    p.add_argument("--png", default="docs/time_scale.png")
    a = p.parse_args()
    mod = moduli(a.moduli)
    data = [r for path in a.runs for r in rows(path, mod)]
    print(
        "| N | sigma | seeds | solver | eta | period | Lambda | held | rate | ratio to the limit |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in data:
        t = r["timing"]
        eta, period = ("", "inf") if t is None else (f"{t[1]:g}", f"{t[2]:g}")
        eta, period = ("", "") if r["solver"] == "fire" else (eta, period)
        lam = "" if r["lam"] is None else f"{r['lam']:.2g}"
        head = f"| {r['n']} | {r['sigma']:g} | {r['seeds']} | {r['solver']} | {eta} | {period} "
        print(
            f"{head}| {lam} | {r['held']} | {r['rate']:.4f} +- {r['se']:.4f} | {r['ratio']:.2f} |"
        )
    figure(data, a.png)
    print(f"wrote {a.png}")


if __name__ == "__main__":
    main()
