"""The paper's Figs. 5-7 from layered sweep files: creep profiles, the arrest, the collapse.

Usage:
  python benchmarks/creep_profiles.py FILE.h5 [FILE.h5 ...] [--ratio-y0 45]
      [--collapse-ratio R] [--out docs/creep_profiles.png]
      [--csv benchmarks/results/creep_profiles.csv]

Each file is a finished (or checkpointed) ``jaxcreep sweep --scene layered`` run. For each
(g_x, Delta_0, y_0) the creep profile du(y) of every seed (``creep_profile``: each mobile
disk's x advance per cycle binned by its height at the cycle's start, averaged over the
cycles after the file's transient) is averaged over seeds; the error bar is the standard
error over seeds (over cycles where there is a single seed). A point with any seed that
flowed or failed is reported as such and drawn nowhere.

Panels: (a) du(y) for every g_x/g_y at y_0 = --ratio-y0 (the paper's Fig. 5 and its arrest);
(b) du(y) for every y_0 at g_x/g_y = --collapse-ratio (default: the largest ratio with every
y_0 present); (c) the local strain rate d(du)/dy (centred differences of the seed-mean
profile) against the local breathing amplitude Delta(y) for the curves of (b), bins above
y_0 only (the paper's collapse); (d) every seed's surface advance (top fifth of the mobile
disks) summed from the first cycle, for the curves of (a) (the arrest). The CSV holds every
point's profile with its error and the local Delta; the printed table the surface advance
(top_advance, the mean x advance per cycle of the top fifth of the mobile disks) per point.
"""

import argparse
import csv
from pathlib import Path

import h5py
import numpy as np

from jaxcreep import schedules
from jaxcreep.scenes import layered_measurements as lay_m

ROOT = Path(__file__).parents[1]


def _load(path):
    """Attributes and the arrays this script needs of one layered sweep file."""
    with h5py.File(path, "r", locking=False) as f:
        attrs = dict(f.attrs)
        if attrs.get("scene") != "layered" or attrs.get("kind") != "sweep":
            raise SystemExit(f"{path}: not a layered sweep file")
        done = int(attrs["completed_cycles"])
        data = {k: f[k][...] for k in ("points/gx", "points/y0", "points/delta0")}
        data.update({k: f[k][...] for k in ("points/seed", "points/status", "packing/frozen")})
        for k in ("x", "y", "surface", "status"):
            data[k] = f[f"cycles/{k}"][:, : done + 1]
    return attrs, data, done


def profiles(paths):
    """Seed-averaged profiles: {(gx_over_gy, delta0, y0): dict}, sorted keys."""
    out = {}
    for path in paths:
        attrs, d, done = _load(path)
        gy, transient, width = float(attrs["gy"]), int(attrs["transient"]), attrs["bin_width"]
        if done <= transient:
            raise SystemExit(f"{path}: {done} cycles done, none after the transient {transient}")
        y, du, err = lay_m.creep_profile(d["x"], d["y"], d["packing/frozen"], transient, width)
        top, top_err = lay_m.top_advance(d["x"], d["y"], d["packing/frozen"], transient)
        per_cycle = np.stack(
            [
                lay_m.top_advance(d["x"][:, c : c + 2], d["y"][:, c : c + 2], d["packing/frozen"])[
                    0
                ]
                for c in range(done)
            ],
            axis=1,
        )
        surface = np.nanmean(d["surface"][:, 1:], axis=1)
        failed = np.any(d["status"] != 0, axis=1) | (d["points/status"] != 0)
        keys = np.stack([d["points/gx"] / gy, d["points/delta0"], d["points/y0"]], axis=1)
        for key in np.unique(np.round(keys, 10), axis=0):
            sel = np.all(np.isclose(keys, key), axis=1)
            k = tuple(float(v) for v in key)
            seeds = int(sel.sum())
            entry = dict(file=str(path), gy=gy, cycles=done - transient, seeds=seeds, y=y)
            entry["failed"] = int(failed[sel].sum())
            entry["advance"] = np.cumsum(per_cycle[sel], axis=1)  # (seeds, cycles)
            if entry["failed"]:
                out[k] = entry
                continue
            h = float(surface[sel].mean())
            delta = np.asarray(schedules.depth_profile(y, k[1], k[2], h))
            delta = np.where(y <= h, delta, np.nan)
            if seeds > 1:
                mean = np.nanmean(du[sel], axis=0)
                e = np.nanstd(du[sel], axis=0, ddof=1) / np.sqrt(seeds)
                t, te = top[sel].mean(), top[sel].std(ddof=1) / np.sqrt(seeds)
            else:
                mean, e, t, te = du[sel][0], err[sel][0], top[sel][0], top_err[sel][0]
            entry.update(du=mean, err=e, delta=delta, top=t, top_err=te, surface=h)
            out[k] = entry
    return dict(sorted(out.items()))


def _rate(entry, y0):
    """d(du)/dy by centred differences of the seed-mean profile, bins above y0."""
    y, du = entry["y"], entry["du"]
    rate = np.gradient(du, y)
    keep = (y > y0) & np.isfinite(rate) & np.isfinite(entry["delta"])
    return entry["delta"][keep], rate[keep]


def write_csv(table, path):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(
            ["gx_over_gy", "gy", "delta0", "y0", "seeds", "cycles", "y", "du", "du_se", "delta"]
        )
        for (ratio, delta0, y0), e in table.items():
            if e["failed"]:
                w.writerow([ratio, e["gy"], delta0, y0, e["seeds"], e["cycles"], "flowed"])
                continue
            for row in zip(e["y"], e["du"], e["err"], e["delta"], strict=True):
                w.writerow([ratio, e["gy"], delta0, y0, e["seeds"], e["cycles"], *row])


def report(table):
    print("g_x/g_y  Delta0    y0  seeds cycles  surface du/cycle     s.e.   surface height")
    for (ratio, delta0, y0), e in table.items():
        head = f"{ratio:7.3f} {delta0:7.3f} {y0:5.0f} {e['seeds']:6d} {e['cycles']:6d}"
        if e["failed"]:
            print(f"{head}  {e['failed']} of {e['seeds']} seeds flowed or failed")
        else:
            print(f"{head}  {e['top']:15.5f} {e['top_err']:8.5f} {e['surface']:10.1f}")


def figure(table, ratio_y0, collapse_ratio, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = {k: e for k, e in table.items() if not e["failed"]}
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.8))
    for (ratio, _, y0), e in ok.items():
        if np.isclose(y0, ratio_y0):
            line = axes[0].errorbar(e["du"], e["y"], xerr=e["err"], marker="o", ms=3, capsize=2,
                                    label=f"$g_x/g_y$ = {ratio:.3f}")  # fmt: skip
            cycles = np.arange(1, e["advance"].shape[1] + 1)
            for k, adv in enumerate(e["advance"]):
                axes[3].plot(cycles, adv, color=line[0].get_color(),
                             label=f"$g_x/g_y$ = {ratio:.3f}" if k == 0 else None)  # fmt: skip
    axes[0].set(xlabel=r"$\delta u$ per cycle", ylabel="height y",
                title=rf"(a) $y_0$ = {ratio_y0:g}, $\Delta_0$ = 0.1")  # fmt: skip
    curves = {k: e for k, e in ok.items() if np.isclose(k[0], collapse_ratio)}
    for (_, _, y0), e in curves.items():
        axes[1].errorbar(e["du"], e["y"], xerr=e["err"], marker="o", ms=3, capsize=2,
                         label=f"$y_0$ = {y0:g}")  # fmt: skip
        axes[1].axhline(y0, color="0.8", lw=0.8)
        delta, rate = _rate(e, y0)
        axes[2].plot(delta, rate, "o-", ms=3, label=f"$y_0$ = {y0:g}")
    axes[1].set(xlabel=r"$\delta u$ per cycle", ylabel="height y",
                title=rf"(b) $g_x/g_y$ = {collapse_ratio:.3f}")  # fmt: skip
    axes[2].set(xlabel=r"local $\Delta(y)$", ylabel=r"$d(\delta u)/dy$ per cycle",
                title="(c) local strain rate against local breathing")  # fmt: skip
    axes[3].set(xlabel="cycle", ylabel="surface advance since the tilt", yscale="symlog",
                title=rf"(d) surface advance, every seed, $y_0$ = {ratio_y0:g}")  # fmt: skip
    for ax in axes[:2]:
        ax.axvline(0.0, color="0.6", lw=0.8)
    for ax in axes:
        ax.legend(fontsize=8)
    gys = sorted({e["gy"] for e in table.values()})
    fig.suptitle(f"layered sweeps, g_y = {', '.join(f'{g:g}' for g in gys)}; "
                 "error bars: s.e. over seeds", fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("files", nargs="+")
    p.add_argument("--ratio-y0", type=float, default=45.0)
    p.add_argument("--collapse-ratio", type=float, default=None)
    p.add_argument("--out", default=str(ROOT / "docs/creep_profiles.png"))
    p.add_argument("--csv", default=str(ROOT / "benchmarks/results/creep_profiles.csv"))
    a = p.parse_args()
    table = profiles(a.files)
    report(table)
    write_csv(table, a.csv)
    ratio = a.collapse_ratio
    if ratio is None:
        y0s = {k[2] for k in table}
        full = [r for r in {k[0] for k in table} if all((r, 0.1, y) in table for y in y0s)]
        ratio = max(full) if full else max(k[0] for k in table)
    figure(table, a.ratio_y0, ratio, a.out)


if __name__ == "__main__":
    main()
