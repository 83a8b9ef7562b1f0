"""sigma_c by the paper's recipe taken literally: the stress lowered in steps, the overdamped
dynamics (explicit Euler, the shift's feedback d(delta)/dt = eta_eff (sigma - sigma_m)) watched
for a finite time at each level, the level arrested when the strain stays constant within a
tolerance over the window's second half (its change in either direction: a flowing level
creeps forward, an arrested one relaxes back after the stress was lowered).

Usage: python benchmarks/critical_recipe.py [--n 2000] [--seeds 0 1 2 3]
    [--readings stress,lx,area] [--window 1e4] [--tols 1e-3,1e-4,1e-5] [--sigma-start 0.02]
    [--sigma-step 0.0005] [--sigma-floor 0.004] [--dt 0.1] [--csv FILE] [--out FILE]

Each reading is a rate of the feedback: ``stress`` eta_eff = eta = 0.03 (sigma_m a stress, as
jaxcreep defines it), ``lx`` eta_eff = eta l_x (sigma_m the shear force on a line of the box,
not divided by l_x), ``area`` eta_eff = eta l_x l_y (sigma_m not divided by the area). At each
level the dynamics runs ``window / 2`` time units twice from the previous level's end (one
:func:`jaxcreep.relax_state` each, the overdamped solver's hold with ``hold = window / 2``):
the level's strain change is that of the second half. A level at which the dynamics reaches
an equilibrium (the scene's convergence test) is arrested for every tolerance; one that moves
by more than ``flow_strain`` in a half is flowing. sigma_c for a tolerance is the first level
whose change is below it. The descent goes on down to the level at which every tolerance has
arrested (or to ``--sigma-floor``), so one descent gives sigma_c for each tolerance.

With ``--csv`` one row per (seed, reading, level) is appended as it is done, and a rerun
skips the (seed, reading) pairs whose descent the file holds (resumable); ``--out`` appends
the summary block (command, date, commit, machine).
"""

import argparse
import csv
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _results import append_block, append_row  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import boxes, solvers  # noqa: E402
from jaxcreep.status import Status  # noqa: E402

FIELDS = ["seed", "reading", "eta_eff", "sigma", "status", "dstrain", "strain", "steps", "wall"]
ETA = solvers.Overdamped.DEFAULTS["eta"]  # the paper's 0.03


def eta_of(reading: str, lengths) -> float:
    """The feedback rate of ``reading`` for a box of side lengths ``lengths``."""
    lx, ly = (float(v) for v in lengths)
    return {"stress": ETA, "lx": ETA * lx, "area": ETA * lx * ly}[reading]


def ends(row, a) -> bool:
    """Whether a descent stops after ``row``: an equilibrium, every tolerance arrested, or the
    next level below ``a.sigma_floor``."""
    return (
        int(row["status"]) == 0
        or abs(float(row["dstrain"])) < min(a.tols)
        or float(row["sigma"]) - a.sigma_step < a.sigma_floor - 1e-12
    )


def descend(scene, seed, reading, a, done_row):
    """One descent: rows (dicts of FIELDS) per level, appended to ``a.csv`` as they are done."""
    packing, state, nb, _ = scene.prepare(seed)
    eta = eta_of(reading, packing.lengths)
    solver = solvers.Overdamped.make(eta=eta, dt=a.dt, hold=a.window / 2)
    params = scene.make_params()
    sigma, rows = a.sigma_start, []
    while True:
        p = params._replace(sigma=jnp.asarray(sigma, params.sigma.dtype))
        t0, strains, steps, status = time.perf_counter(), [], 0, 0
        for _ in range(2):
            state, nb, _, k, status = jaxcreep.relax_state(
                scene, state, packing, p, nb, where=f"sigma={sigma}", solver=solver
            )
            steps += int(k)
            strains.append(float(boxes.strain(state.shift, state.wraps, packing.lengths)))
            if status == 0 or status & Status.FLOWING:
                break
        dstrain = 0.0 if status == 0 else strains[-1] - strains[0]
        if status & Status.FLOWING:
            dstrain = float("inf")
        row = dict(seed=seed, reading=reading, eta_eff=f"{eta:.6g}", sigma=f"{sigma:.6g}",
                   status=int(status), dstrain=f"{dstrain:.3e}", strain=f"{strains[-1]:.6f}",
                   steps=steps, wall=f"{time.perf_counter() - t0:.1f}")  # fmt: skip
        done_row(row)
        rows.append(row)
        if ends(row, a):
            break
        sigma = round(sigma - a.sigma_step, 12)
    return rows


def sigma_c(rows, tol):
    """The first level of ``rows`` (one descent) whose strain change is below ``tol``."""
    for r in rows:
        if abs(float(r["dstrain"])) < tol:
            return float(r["sigma"])
    return float("nan")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    p.add_argument("--readings", default="stress,lx,area")
    p.add_argument("--window", type=float, default=1e4, help="time units watched per level")
    p.add_argument("--tols", default="1e-3,1e-4,1e-5", help="strain tolerances (second half)")
    p.add_argument("--sigma-start", type=float, default=0.02)
    p.add_argument("--sigma-step", type=float, default=0.0005)
    p.add_argument("--sigma-floor", type=float, default=0.004)
    p.add_argument("--dt", type=float, default=0.1)
    p.add_argument("--csv", default=None, help="rows per level (resumable)")
    p.add_argument("--out", default=None, help="append the summary block to this file")
    a = p.parse_args()
    a.tols = [float(t) for t in a.tols.split(",")]
    readings = a.readings.split(",")
    held: list = []
    if a.csv and Path(a.csv).exists():
        with open(a.csv) as f:
            held = list(csv.DictReader(f))

    def done_row(row):
        if a.csv:
            append_row(Path(a.csv), FIELDS, row)

    scene = jaxcreep.Homogeneous(n=a.n)
    lines = [f"N={a.n} window={a.window:g} dt={a.dt:g} step={a.sigma_step:g} tols={a.tols}"]
    lines[0] += f" start={a.sigma_start:g} floor={a.sigma_floor:g}"
    tol_heads = " | ".join(f"sigma_c (tol {t:g})" for t in a.tols)
    lines.append(f"| seed | reading | eta_eff | {tol_heads} | levels | Euler steps | wall s |")
    lines.append("|---" * (6 + len(a.tols)) + "|")
    values = {}
    for reading in readings:
        for seed in a.seeds:
            rows = [r for r in held if int(r["seed"]) == seed and r["reading"] == reading]
            if not (rows and ends(rows[-1], a)):
                rows = descend(scene, seed, reading, a, done_row)
            cs = [sigma_c(rows, t) for t in a.tols]
            values.setdefault(reading, []).append(cs)
            lines.append(
                f"| {seed} | {reading} | {rows[0]['eta_eff']} | "
                + " | ".join(f"{c:.4f}" for c in cs)
                + f" | {len(rows)} | {sum(int(r['steps']) for r in rows)} | "
                f"{sum(float(r['wall']) for r in rows):.0f} |"
            )
            print(lines[-1], flush=True)
    for reading, cs in values.items():
        v = np.array(cs)
        err = np.nanstd(v, 0, ddof=1) / np.sqrt(len(v))
        means = [f"{m:.4f} +- {s:.4f}" for m, s in zip(np.nanmean(v, 0), err, strict=True)]
        lines.append(
            f"{reading}: sigma_c mean +- s.e. over {len(v)} seeds, per tol: {', '.join(means)}"
        )
    print("\n".join(lines[-len(values) :]))
    if a.out:
        append_block(a.out, "critical_recipe.py", sys.argv[1:], lines, ", kernel native")


if __name__ == "__main__":
    main()
