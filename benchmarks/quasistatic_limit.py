"""The quasistatic limit against increments per half cycle: the sweeps of
``benchmarks/solver_bias.py`` at several ``--increments``, paired seed by seed.

Usage:
  python benchmarks/quasistatic_limit.py --dir RUNS --n 500 --increments 20 40 80 160 \
      --solver quasistatic --solver fire [--transient 2] [--out FILE]

Reads ``RUNS/<tag>_n<N>[_inc<K>].h5`` (the files ``solver_bias.py`` writes for the solver
spec ``<tag>``, with ``.seconds.json`` beside them) and prints, for each solver and
increments count: the creep rate (each seed's mean delta eps over the cycles after
``--transient``, then mean +- s.e. over the seeds), the paired difference to the same solver
at the largest increments count given (seed by seed, the seeds held at both), FIRE steps per
cycle and the sweep's wall seconds; then, at each increments count, the paired difference of
every solver to the first one. One block is printed and appended to ``--out`` (default
benchmarks/results/quasistatic_increments.txt), headed by the command, date, commit and
machine; the sweeps' own commits and solvers are listed from their files.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from _results import append_block
from solver_bias import mean_se, tag

from jaxcreep import io


def load(runs: Path, spec: str, n: int, increments: int, transient: int) -> dict:
    """Per-seed rates, status, steps and seconds of one sweep file."""
    inc = "" if increments == 20 else f"_inc{increments}"
    path = runs / f"{tag(spec)}_n{n}{inc}.h5"
    attrs, data = io.read(path)
    if int(attrs["increments"]) != increments:
        raise ValueError(f"{path}: increments {attrs['increments']}, not {increments}")
    strain = np.asarray(data["cycles/strain"])
    done = int(attrs["completed_cycles"]) if "completed_cycles" in attrs else strain.shape[1] - 1
    deps = np.diff(strain[:, : done + 1], axis=1)
    seconds = json.loads(path.with_suffix(".seconds.json").read_text())["seconds"]
    return dict(
        rate=deps[:, transient:].mean(axis=1),
        ok=np.asarray(data["points/status"]) == 0,
        steps=np.asarray(data["cycles/steps"])[:, 1 : done + 1].mean(),
        seconds=seconds,
        cycles=done,
        seeds=len(deps),
        made=f"{spec} solver={attrs['solver']} jaxcreep {attrs['jaxcreep_version']} "
        f"kernel {attrs['kernel']}",
    )


def paired(a: dict, b: dict) -> str:
    both = a["ok"] & b["ok"]
    d, e = mean_se((a["rate"] - b["rate"])[both])
    return f"{d:+.4f} +- {e:.4f} ({d / e if e > 0 else np.nan:+.1f} s.e., {int(both.sum())})"


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--dir", required=True, help="folder of solver_bias.py's sweep files")
    p.add_argument("--n", type=int, required=True)
    p.add_argument("--increments", type=int, nargs="+", required=True)
    p.add_argument("--solver", action="append", required=True, help="solver_bias.py specs")
    p.add_argument("--transient", type=int, default=2)
    p.add_argument(
        "--out", default=str(Path(__file__).parent / "results" / "quasistatic_increments.txt")
    )
    a = p.parse_args(argv)
    runs = Path(a.dir)
    got = {(s, k): load(runs, s, a.n, k, a.transient) for s in a.solver for k in a.increments}
    finest = max(a.increments)
    first = next(iter(got.values()))
    lines = [
        f"N={a.n}, seeds {first['seeds']}, cycles {first['cycles']}, rate over cycles "
        f"{a.transient + 1}-{first['cycles']}; paired differences seed by seed (the seeds "
        "held by both)",
        "",
        f"| solver | increments | held | rate mean +- s.e. | minus the same at {finest} "
        "| steps/cycle | wall s |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in a.solver:
        for k in a.increments:
            r = got[(s, k)]
            m, e = mean_se(r["rate"][r["ok"]])
            diff = "-" if k == finest else paired(r, got[(s, finest)])
            lines.append(
                f"| {s} | {k} | {int(r['ok'].sum())}/{r['ok'].size} | {m:.4f} +- {e:.4f} "
                f"| {diff} | {r['steps']:.0f} | {r['seconds']:.0f} |"
            )
    lines += ["", f"| increments | solver minus {a.solver[0]} | wall ratio |", "|---|---|---|"]
    for k in a.increments:
        ref = got[(a.solver[0], k)]
        for s in a.solver[1:]:
            r = got[(s, k)]
            lines.append(f"| {k} | {s}: {paired(r, ref)} | {r['seconds'] / ref['seconds']:.2f} |")
    lines += ["", "files: " + "; ".join(sorted({r["made"] for r in got.values()}))]
    append_block(a.out, "quasistatic_limit.py", sys.argv[1:] if argv is None else argv, lines)


if __name__ == "__main__":
    main()
