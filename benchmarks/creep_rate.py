"""The paper's Fig. 4 from a homogeneous sweep file: the creep rate against sigma and Delta.

Usage:
  python benchmarks/creep_rate.py FILE.h5 [--tail 20] [--zero 1e-9]
      [--out docs/creep_rate_n2000.png] [--csv benchmarks/results/creep_rate_n2000.csv]
      [--txt benchmarks/results/creep_rate_n2000.txt]

FILE.h5 is a finished (or checkpointed) ``jaxcreep sweep`` run of the homogeneous scene,
with ``--critical`` (each seed's sigma_c is then in the file). For each point the strain
increase per cycle is taken over the cycles after the file's transient; the printed
checks are the paper's four statements on its Fig. 4:

- growth with sigma at fixed Delta, and its steepening toward sigma_c: each seed's creep
  rate against its own distance to sigma_c, sigma_c - sigma, with the log-log slope of the
  seed-pooled points per Delta (a divergence (sigma_c - sigma)^-b has slope -b);
- sigma_0, the stress below which creep stops: a point is *periodic* when its strain
  returns within ``--zero`` (1e-9) of itself over the last ``--tail`` cycles (the smallest
  creep rate of a creeping point of the paper-size sweep, 0.007 per cycle, is far above it);
  per Delta and seed, sigma_0 is bracketed by the largest periodic stress below the lowest
  stress from which every stress up to sigma_c creeps;
- small Delta: creep for a few cycles, then a periodic state (the cycle from which the
  strain stays within ``--zero`` of its final value);
- stationarity: the mean over the first and over the second half of the measured cycles.

Table entries are the mean over the seeds that held (did not flow), with the standard error
over those seeds, taken over every measured cycle (also those before a point stopped); "0"
where every seed that held was periodic from the end of the transient on, "flows" where every
seed flowed. The CSV keeps one row per
point (seed) with its rate, its standard error over cycles, both halves and its arrest cycle;
the text file what was printed, with the command, date and commit.
"""

import argparse
import contextlib
import csv
import datetime
import io
import platform
import sys
from pathlib import Path

import h5py
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _results import commit  # noqa: E402

ROOT = Path(__file__).parents[1]
FIELDS = (
    "delta",
    "sigma",
    "seed",
    "sigma_c",
    "status",
    "deps",
    "deps_err",
    "first_half",
    "second_half",
    "periodic",
    "arrest_cycle",
)


def load(path):
    """Attributes and the per-point arrays of one homogeneous sweep file (``--critical``)."""
    with h5py.File(path, "r", locking=False) as f:
        attrs = dict(f.attrs)
        if attrs.get("scene") != "homogeneous" or attrs.get("kind") != "sweep":
            raise SystemExit(f"{path}: not a homogeneous sweep file")
        if "seeds/sigma_c" not in f:
            raise SystemExit(f"{path}: no seeds/sigma_c (run the sweep with --critical)")
        done = int(attrs["completed_cycles"])
        data = {k: f[k][...] for k in ("points/sigma", "points/delta", "points/seed")}
        data["status"] = f["points/status"][...]
        data["strain"] = f["cycles/strain"][:, : done + 1]
        sc = dict(zip(f["seeds/seed"][...], f["seeds/sigma_c"][...], strict=True))
    data["sigma_c"] = np.array([sc[s] for s in data["points/seed"]])
    return attrs, data, done


def points(attrs, data, done, tail, zero):
    """One dict per point: its rate over the measured cycles and its periodicity."""
    transient = int(attrs["transient"])
    if done - transient < max(tail, 2):
        raise SystemExit(f"{done} cycles done: fewer than {max(tail, 2)} after the transient")
    rows = []
    for i in range(data["strain"].shape[0]):
        strain = data["strain"][i]
        row = dict(
            delta=float(data["points/delta"][i]),
            sigma=float(data["points/sigma"][i]),
            seed=int(data["points/seed"][i]),
            sigma_c=float(data["sigma_c"][i]),
            status=int(data["status"][i]),
        )
        if row["status"]:
            rows.append(row)
            continue
        de = np.diff(strain)[transient:]
        half = de.size // 2
        off = np.abs(strain - strain[-1]) >= zero
        row.update(
            deps=de.mean(),
            deps_err=de.std(ddof=1) / np.sqrt(de.size),
            first_half=de[:half].mean(),
            second_half=de[half:].mean(),
            periodic=bool(np.all(~off[-tail - 1 :])),
            arrest_cycle=int(np.nonzero(off)[0].max() + 1) if off.any() else 0,
        )
        rows.append(row)
    return rows


def grid(rows):
    """{(delta, sigma): [rows]} and the sorted deltas and sigmas."""
    out = {}
    for r in rows:
        out.setdefault((r["delta"], r["sigma"]), []).append(r)
    deltas = sorted({k[0] for k in out})
    sigmas = sorted({k[1] for k in out})
    return out, deltas, sigmas


def seed_mean(group):
    """Mean and standard error over the seeds that held, and how many flowed."""
    held = [r["deps"] for r in group if not r["status"]]
    flowed = len(group) - len(held)
    if not held:
        return np.nan, np.nan, flowed
    err = np.std(held, ddof=1) / np.sqrt(len(held)) if len(held) > 1 else np.nan
    return float(np.mean(held)), float(err), flowed


def sigma0(rows_of_seed):
    """(periodic stress below the creeping range, lowest stress of it) for one (Delta, seed).

    The creeping range is the set of stresses from the top held one down to the lowest
    from which every higher held stress creeps (is not periodic)."""
    held = sorted((r for r in rows_of_seed if not r["status"]), key=lambda r: r["sigma"])
    lowest = None
    for r in reversed(held):
        if r["periodic"]:
            return r["sigma"], lowest
        lowest = r["sigma"]
    return None, lowest


def creeping_points(rows, delta):
    """(sigma_c - sigma, deps) of every point at ``delta`` that held, still creeps and lies
    below its seed's sigma_c."""
    return [
        (r["sigma_c"] - r["sigma"], r["deps"])
        for r in rows
        if r["delta"] == delta
        and not r["status"]
        and not r["periodic"]
        and r["sigma"] < r["sigma_c"]
        and r["deps"] > 0
    ]


def loglog_slope(x, y):
    """Least-squares slope of log y against log x and its standard error."""
    lx, ly = np.log(x), np.log(y)
    a = np.polyfit(lx, ly, 1)
    res = ly - np.polyval(a, lx)
    err = np.sqrt(res @ res / (lx.size - 2) / np.sum((lx - lx.mean()) ** 2))
    return a[0], err


def report(attrs, rows, tail, zero):
    """Print the table and the four checks."""
    g, deltas, sigmas = grid(rows)
    transient = int(attrs["transient"])
    seeds = sorted({r["seed"] for r in rows})
    sc = {r["seed"]: r["sigma_c"] for r in rows}
    print(
        f"N={attrs['n']} cycles={attrs['cycles']} transient={attrs['transient']} "
        f"seeds={seeds} sigma_c per seed {[sc[s] for s in seeds]}"
    )
    print("\ndeps per cycle, mean +- s.e. over the seeds that held [flowed/seeds]")
    print("| Delta \\ sigma | " + " | ".join(f"{s:g}" for s in sigmas) + " |")
    print("|---" * (len(sigmas) + 1) + "|")
    for d in deltas:
        cells = []
        for s in sigmas:
            m, e, flowed = seed_mean(g[(d, s)])
            n = len(g[(d, s)])
            if np.isnan(m):
                cells.append("flows")
                continue
            held = [r for r in g[(d, s)] if not r["status"]]
            per = sum(r["periodic"] for r in held)
            still = all(r["periodic"] and r["arrest_cycle"] <= transient for r in held)
            text = "0" if still else f"{m:.3g} +- {e:.2g}"
            if per and not still:
                text += f" ({per} periodic)"
            cells.append(text + (f" [{flowed}/{n}]" if flowed else ""))
        print(f"| {d:.3g} | " + " | ".join(cells) + " |")
    print(
        f"\n('0': every seed that held periodic from the end of the transient on, strain "
        f"within {zero:g} of its final value; '(k periodic)': k of them periodic over the last "
        f"{tail} cycles, the mean including the cycles before they stopped)"
    )

    print(
        "\nsteepening toward sigma_c: log-log slope of deps against sigma_c - sigma "
        "(each seed's own sigma_c; creeping points only)"
    )
    for d in deltas:
        pts = creeping_points(rows, d)
        if len(pts) < 3:
            print(f"  Delta {d:.3g}: {len(pts)} creeping points, no fit")
            continue
        x, y = np.array(pts).T
        b, e = loglog_slope(x, y)
        near = [p[1] for p in pts if p[0] <= 0.0011]
        far = [p[1] for p in pts if p[0] >= 0.0039]
        ratio = np.mean(near) / np.mean(far) if near and far else np.nan
        print(
            f"  Delta {d:.3g}: slope {b:.2f} +- {e:.2f} over {len(pts)} points; "
            f"deps at sigma_c - sigma <= 0.001 / at >= 0.004: {ratio:.3g}"
        )

    print(
        "\nsigma_0 per seed: (largest periodic stress below the creeping range, lowest "
        "stress of the range); None: no periodic stress below it in the grid"
    )
    for d in deltas:
        cells = [sigma0([r for r in rows if r["delta"] == d and r["seed"] == s]) for s in seeds]
        print(
            f"  Delta {d:.3g}: "
            + "; ".join(f"seed {s}: {c}" for s, c in zip(seeds, cells, strict=True))
        )

    print(
        "\nperiodic points: arrest cycle (the strain within the threshold of its final value "
        "from then on)"
    )
    for d in deltas:
        per = [r for r in rows if r["delta"] == d and not r["status"] and r["periodic"]]
        held = sum(1 for r in rows if r["delta"] == d and not r["status"])
        cyc = sorted(r["arrest_cycle"] for r in per)
        print(f"  Delta {d:.3g}: {len(per)} of {held} held points periodic; arrest cycles {cyc}")

    creeping = [r for r in rows if not r["status"] and not r["periodic"]]
    diff = np.array([r["second_half"] - r["first_half"] for r in creeping])
    # each half's mean has about sqrt(2) times the whole's standard error, their difference 2x
    err = np.array([2 * r["deps_err"] for r in creeping])
    ratio = np.array([r["second_half"] / r["first_half"] for r in creeping if r["first_half"] > 0])
    print(
        f"\nstationarity: {len(creeping)} creeping points; second-half / first-half mean "
        f"ratio median {np.median(ratio):.3f}, quartiles {np.percentile(ratio, 25):.3f} "
        f"{np.percentile(ratio, 75):.3f}; halves apart by more than 2 s.e. of their "
        f"difference: {int(np.sum(np.abs(diff) > 2 * err))} (about {0.046 * diff.size:.0f} "
        "for stationary, independent cycles)"
    )
    return g, deltas, sigmas


def figure(attrs, rows, strains, g, deltas, sigmas, out):
    """(a) deps against sigma per Delta; (b) each seed's deps against sigma_c - sigma,
    log-log; (c) the strain of every held point of the smallest Delta against cycles."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    colors = plt.cm.viridis(np.linspace(0, 0.9, len(deltas)))
    for d, c in zip(deltas, colors, strict=True):
        stats = [seed_mean(g[(d, s)]) for s in sigmas]
        m = np.array([t[0] for t in stats])
        e = np.array([t[1] for t in stats])
        axes[0].errorbar(
            sigmas, m, yerr=e, fmt="o-", ms=4, color=c, capsize=2, label=rf"$\Delta$={d:.3g}"
        )
        pts = np.array(creeping_points(rows, d))
        if pts.size:
            axes[1].plot(pts[:, 0], pts[:, 1], "o", ms=4, color=c, alpha=0.8)
    sc = dict(sorted((r["seed"], r["sigma_c"]) for r in rows))
    axes[0].axvline(
        np.mean(list(sc.values())),
        color="k",
        ls="--",
        lw=1,
        label=rf"mean $\sigma_c$ of the seeds ({', '.join(f'{v:g}' for v in sc.values())})",
    )
    axes[0].set_xlabel(r"$\sigma$")
    axes[0].set_ylabel(r"$\delta\varepsilon$ per cycle")
    axes[0].legend(fontsize=7)
    axes[0].set_title(
        "mean over the seeds that held; a seed flows at and above its own "
        r"$\sigma_c$",
        fontsize=9,
    )
    axes[1].set_xscale("log")
    axes[1].set_yscale("log")
    axes[1].xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ticks = [t for t in (0.001, 0.002, 0.004, 0.008, 0.016) if t <= max(sigmas)]
    axes[1].set_xticks(ticks, [f"{t:g}" for t in ticks])
    axes[1].set_xlabel(r"$\sigma_c - \sigma$ (each seed's own $\sigma_c$)")
    axes[1].set_ylabel(r"$\delta\varepsilon$ per cycle")
    axes[1].set_title("every creeping point (periodic ones left out)", fontsize=9)
    d0 = deltas[0]
    for r, strain in zip(rows, strains, strict=True):
        if r["delta"] == d0 and not r["status"]:
            axes[2].plot(
                strain - strain[0],
                lw=1,
                color=plt.cm.plasma(r["sigma"] / max(sigmas) * 0.9),
                ls="-" if r["periodic"] else "--",
            )
    axes[2].axvline(int(attrs["transient"]), color="k", lw=0.8, ls=":")
    axes[2].set_yscale("symlog", linthresh=1e-3)
    axes[2].set_ylim(bottom=0)
    axes[2].set_xlabel("cycle")
    axes[2].set_ylabel(r"$\varepsilon - \varepsilon_0$ (symmetric log, linear below 1e-3)")
    axes[2].set_title(
        rf"$\Delta$={d0:.3g}, every held point (colour: $\sigma$); dashed: "
        "not periodic at the end",
        fontsize=9,
    )
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.suptitle(
        f"homogeneous, N={attrs['n']}, {attrs['cycles']} cycles "
        f"(first {attrs['transient']} left out)",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    print(f"\nfigure: {out}")


def main():
    """Command line: see the module docstring."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("file")
    p.add_argument("--tail", type=int, default=20, help="cycles a periodic state must last")
    p.add_argument(
        "--zero", type=float, default=1e-9, help="strain a periodic state returns within"
    )
    p.add_argument("--out", default=str(ROOT / "docs" / "creep_rate_n2000.png"))
    p.add_argument("--csv", default=str(ROOT / "benchmarks" / "results" / "creep_rate_n2000.csv"))
    p.add_argument("--txt", default=str(ROOT / "benchmarks" / "results" / "creep_rate_n2000.txt"))
    a = p.parse_args()
    if a.tail < 1 or not a.zero > 0:
        p.error("--tail must be >= 1 and --zero > 0")
    attrs, data, done = load(a.file)
    rows = points(attrs, data, done, a.tail, a.zero)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        print(f"# python benchmarks/creep_rate.py {' '.join(sys.argv[1:])}")
        print(f"# {datetime.date.today()}, commit {commit()}, {done} cycles done in the file")
        print(
            f"# machine {platform.machine()} {platform.system()} (this analysis); the sweep: "
            f"solver {attrs.get('solver', 'fire')}, jaxcreep {attrs.get('jaxcreep_version')}, "
            f"{attrs.get('kernel')} kernels"
        )
        g, deltas, sigmas = report(attrs, rows, a.tail, a.zero)
    print(printed.getvalue(), end="")
    Path(a.txt).write_text(printed.getvalue())
    figure(attrs, rows, data["strain"], g, deltas, sigmas, a.out)
    with open(a.csv, "w", newline="") as f:
        w = csv.DictWriter(f, FIELDS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    print(f"csv: {a.csv}")


if __name__ == "__main__":
    main()
