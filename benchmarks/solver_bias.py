"""Which creep rate is the paper's: the solvers side by side on the same seeds.

Usage:
  python benchmarks/solver_bias.py --n 200 --sigma 0.004 --delta 0.1 --seeds 12 \
      --cycles 8 --transient 2 --dir RUNS --solver fire --solver slow-shift \
      --solver overdamped:eta=0.03 [--reference overdamped:eta=0.03] [--out FILE]

Each ``--solver NAME[:key=value,...]`` is one sweep of the same points (every seed at
(sigma, Delta)) into ``RUNS/<tag>.h5`` with :func:`jaxcreep.run_sweep` (resumed if the file
is there, so an interrupted comparison goes on where it stopped); the keys are those of
the solver (any option of :data:`jaxcreep.solver.SOLVERS`, as a float: ``eta``, ``period``,
``shift_step``, ``hold_shift_step``, ...). Then, for
each solver:

- the first cycle's delta eps per seed (from the common start: every solver loads by
  FIRE, so the first cycle is a deterministic, seed-by-seed comparison);
- the creep rate: each seed's mean delta eps over the cycles after the transient, then the
  mean and standard error over the seeds (seeds are independent; cycles of one seed are
  not);
- against the reference solver (default: the first one), the paired difference per seed
  (mean +- s.e. over seeds, and in standard errors) and the ratio of the means;
- the wall seconds of its sweep (this process's run; a sweep resumed from a complete file
  reports the seconds stored beside it);
- ``--pair A@B``: the paired difference of two other specs (e.g. each solver against the
  paper's dynamics at its own eta) and in how many seeds their first cycles agree.

One block is printed and appended to ``--out`` (default
benchmarks/results/solver_bias.txt), headed by the command, date, commit and machine.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _results import append_block  # noqa: E402

import jaxcreep  # noqa: E402


def parse_solver(text: str) -> tuple[str, dict]:
    """``NAME[:key=value,...]`` -> (name, {key: value})."""
    name, _, rest = text.partition(":")
    values = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        values[key] = float(value)
    return name, values


def tag(text: str) -> str:
    """A file name for a solver spec."""
    return text.replace(":", "_").replace(",", "_").replace("=", "")


def run_one(spec, args, runs: Path) -> dict:
    """The sweep of one solver spec (resumed or run); per-seed numbers and its seconds."""
    name, values = parse_solver(spec)
    scene = jaxcreep.Homogeneous(n=args.n, increments=args.increments)
    inc = "" if args.increments == 20 else f"_inc{args.increments}"
    out = runs / f"{tag(spec)}_n{args.n}{inc}.h5"
    timing = out.with_suffix(".seconds.json")
    t0 = time.perf_counter()
    res = jaxcreep.run_sweep(
        scene,
        out,
        sigma=[args.sigma],
        delta=[args.delta],
        seeds=args.seeds,
        cycles=args.cycles,
        chunk=args.chunk,
        transient=args.transient,
        solver=name,
        progress=False,
        **values,
    )
    seconds = time.perf_counter() - t0
    if timing.exists() and seconds < 0.5 * json.loads(timing.read_text())["seconds"]:
        seconds = json.loads(timing.read_text())["seconds"]  # a resumed, complete file
    else:
        timing.write_text(json.dumps(dict(seconds=seconds)))
    strain = np.asarray(res["cycles"]["strain"])  # (P, C + 1)
    steps = np.asarray(res["cycles"]["steps"])
    deps = np.diff(strain, axis=1)
    ok = np.asarray(res["status"]) == 0
    return dict(
        spec=spec,
        first=deps[:, 0],
        rate=deps[:, args.transient :].mean(axis=1),
        ok=ok,
        steps=steps[:, 1:].mean(),
        seconds=seconds,
    )


def mean_se(v):
    v = np.asarray(v, float)
    return v.mean(), v.std(ddof=1) / np.sqrt(v.size) if v.size > 1 else np.nan


def report(results, reference: str, args) -> list[str]:
    ref = next(r for r in results if r["spec"] == reference)
    seeds = np.arange(args.seeds)
    lines = [
        f"N={args.n} increments={args.increments} sigma={args.sigma} Delta={args.delta} "
        f"seeds=0-{args.seeds - 1} "
        f"cycles={args.cycles} transient={args.transient} (rate: cycles "
        f"{args.transient + 1}-{args.cycles}); reference {reference}",
        "",
        "first cycle's delta eps per seed (from the common FIRE-loaded start)",
        "| seed | " + " | ".join(r["spec"] for r in results) + " |",
        "|---" * (len(results) + 1) + "|",
    ]
    for k in seeds:
        lines.append(f"| {k} | " + " | ".join(f"{r['first'][k]:.4f}" for r in results) + " |")
    lines += [
        "",
        "| solver | held | rate mean +- s.e. (seeds) | paired diff to reference | diff / s.e. "
        "| ratio | first-cycle diff | steps/cycle | wall s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        both = r["ok"] & ref["ok"]
        m, e = mean_se(r["rate"][r["ok"]])
        d, de = mean_se((r["rate"] - ref["rate"])[both])
        f, fe = mean_se((r["first"] - ref["first"])[both])
        ratio = m / ref["rate"][ref["ok"]].mean()
        lines.append(
            f"| {r['spec']} | {int(r['ok'].sum())}/{r['ok'].size} | {m:.4f} +- {e:.4f} "
            f"| {d:+.4f} +- {de:.4f} | {d / de if de > 0 else np.nan:+.1f} | {ratio:.2f} "
            f"| {f:+.4f} +- {fe:.4f} | {r['steps']:.0f} | {r['seconds']:.0f} |"
        )
    lines.append("")
    for pair in args.pair or ():
        a, b = (next(r for r in results if r["spec"] == s) for s in pair.split("@"))
        both = a["ok"] & b["ok"]
        d, de = mean_se((a["rate"] - b["rate"])[both])
        same = int(np.sum(np.abs(a["first"] - b["first"])[both] < 1e-3))
        lines.append(
            f"paired {a['spec']} - {b['spec']}: {d:+.4f} +- {de:.4f}; first cycle within 1e-3 "
            f"in {same} of {int(both.sum())} seeds"
        )
    return lines


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--n", type=int, default=200)
    p.add_argument("--sigma", type=float, default=0.004)
    p.add_argument("--delta", type=float, default=0.1)
    p.add_argument("--seeds", type=int, default=12)
    p.add_argument("--cycles", type=int, default=8)
    p.add_argument("--chunk", type=int, default=2)
    p.add_argument("--increments", type=int, default=20, help="quasistatic increments per half")
    p.add_argument("--transient", type=int, default=2)
    p.add_argument("--dir", default="solver_bias_runs", help="folder of the sweeps' files")
    p.add_argument("--solver", action="append", required=True, help="NAME[:key=value,...]")
    p.add_argument("--reference", default=None, help="the spec the others are compared with")
    p.add_argument("--pair", action="append", help="A@B: also the paired difference of two specs")
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "solver_bias.txt"))
    args = p.parse_args(argv)
    runs = Path(args.dir)
    runs.mkdir(parents=True, exist_ok=True)
    results = [run_one(spec, args, runs) for spec in args.solver]
    lines = report(results, args.reference or args.solver[0], args)
    kernel = "native" if jaxcreep.native.available("float64", "int32") else "xla"
    args_text = sys.argv[1:] if argv is None else argv
    append_block(args.out, "solver_bias.py", args_text, lines, f", kernel {kernel}")


if __name__ == "__main__":
    main()
