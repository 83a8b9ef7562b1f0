"""Two layered sweeps of the same point and seeds by two solvers, paired seed by seed.

Usage: python benchmarks/compare_slopes.py A.h5 B.h5

Prints each seed's surface advance per cycle (``summary/top_du``: the top fifth of the mobile
disks, over the cycles after the files' transient) in both files, the means with their
standard errors over the seeds, the paired difference A - B and the ratio of the means.
"""

import argparse

import numpy as np

from jaxcreep import io


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a")
    p.add_argument("b")
    a = p.parse_args()
    runs = [io.read(path) for path in (a.a, a.b)]
    for path, (attrs, data) in zip((a.a, a.b), runs, strict=True):
        print(
            f"{path}: solver {attrs['solver']}, {attrs['completed_cycles']} cycles, transient "
            f"{attrs['transient']}, status {data['points/status'].tolist()}"
        )
    (attrs_a, da), (attrs_b, db) = runs
    if not np.array_equal(da["points/seed"], db["points/seed"]):
        raise SystemExit("the files hold other seeds: nothing to pair")
    ta, tb = da["summary/top_du"], db["summary/top_du"]
    print(f"| seed | {attrs_a['solver']} | {attrs_b['solver']} | difference |")
    print("|---|---|---|---|")
    for s, x, y in zip(da["points/seed"], ta, tb, strict=True):
        print(f"| {s} | {x:.4f} | {y:.4f} | {x - y:+.4f} |")
    n, d = len(ta), ta - tb
    se = [v.std(ddof=1) / np.sqrt(n) for v in (ta, tb, d)]
    print(
        f"means: {ta.mean():.4f} +- {se[0]:.4f} ({attrs_a['solver']}), {tb.mean():.4f} +- "
        f"{se[1]:.4f} ({attrs_b['solver']}); paired difference {d.mean():+.4f} +- {se[2]:.4f}; "
        f"ratio {ta.mean() / tb.mean():.3f}"
    )


if __name__ == "__main__":
    main()
