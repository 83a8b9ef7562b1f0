"""The FIRE step of this tree beside that of an earlier commit, in one run.

Usage:
  python benchmarks/versus.py REV [--rounds 5] [--sizes 2000] [--scenes homogeneous layered]

REV (a commit, tag or branch) is checked out into a temporary git worktree. Each round runs
``benchmarks/throughput.py _one`` (one process: the steps table's relaxation forced to take
1000 FIRE steps, best of five in the process, compile apart) once for REV and once for this
tree, alternating, so that both see the same machine; each side builds its own compiled
engine (the library cache is keyed by the sources). Printed: per (scene, N, dtype) the best
microseconds per step of each side over the rounds, the median, and the ratio of the bests.
Both sides relax the same packing with the same parameters, so the step counts agree.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _results import commit

ROOT = Path(__file__).parents[1]


def _one(tree: Path, scenes, n: int) -> list:
    """The rows of one ``throughput.py _one`` process of ``tree`` (its own jaxcreep)."""
    cmd = [sys.executable, str(tree / "benchmarks" / "throughput.py"), "_one", scenes, str(n)]
    cmd.append("1000")
    env = dict(os.environ, PYTHONPATH=str(tree))
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tree)
    if res.returncode:
        raise SystemExit(f"{tree}: throughput.py failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", help="the earlier commit to compare with")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--sizes", type=int, nargs="+", default=[2000])
    ap.add_argument("--scenes", nargs="+", default=["homogeneous", "layered"])
    a = ap.parse_args()
    head = commit()
    dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True)
    here = f"{head}{' + working tree' if dirty.stdout.strip() else ''}"
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "rev"
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(old), a.rev],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
        try:
            times = {}
            for n in a.sizes:
                for _ in range(a.rounds):
                    for side, tree in (("rev", old), ("this", ROOT)):
                        for row in _one(tree, ",".join(a.scenes), n):
                            key = (row["scene"], row["n"], row["dtype"])
                            times.setdefault(key, {}).setdefault(side, []).append(row)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(old)], cwd=ROOT)
    print(f"rev = {a.rev}, this = {here}; {a.rounds} alternating rounds per N")
    cols = ("scene", "n", "dtype", "rev_best_us", "rev_median_us", "this_best_us")
    cols += ("this_median_us", "rev/this", "steps")
    print(" ".join(f"{c:>14}" for c in cols))
    for (scene, n, dtype), sides in times.items():
        us = {k: np.array([r["us_per_step"] for r in v]) for k, v in sides.items()}
        steps = {r["steps"] for v in sides.values() for r in v}
        row = (scene, n, dtype, us["rev"].min(), np.median(us["rev"]), us["this"].min())
        row += (np.median(us["this"]), us["rev"].min() / us["this"].min())
        row += ("same" if len(steps) == 1 else "differ",)
        print(" ".join(f"{v:>14.3g}" if isinstance(v, float) else f"{v!s:>14}" for v in row))


if __name__ == "__main__":
    main()
