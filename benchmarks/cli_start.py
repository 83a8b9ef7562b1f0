"""How long the command line takes to answer before it runs anything: ``--help``, a
subcommand's help and a mistyped option, with the parsers cached by an earlier command and
without (a fresh cache folder), against ``python -c "import jax"`` and ``import jax_md``.

Usage:
  python benchmarks/cli_start.py [--repeats 5] [--out FILE]

Each command runs ``--repeats`` times as a whole process (``jaxcreep`` is the console
script); the table gives the median and the range of the wall seconds. "cold": a fresh
``$JAXCREEP_CACHE`` for every run (the compiled kernels are not needed to answer, so none are
built); "cached": the parsers written by one earlier command. One block is printed and
appended to ``--out`` (default benchmarks/results/cli_start.txt).
"""

import argparse
import os
import shlex
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _results import append_block

COMMANDS = [
    "python -c 'import jax'",
    "python -c 'import jax_md'",
    "jaxcreep --help",
    "jaxcreep homogeneous --help",
    "jaxcreep sweep --scene layered --help",
    "jaxcreep homogeneous --sigmaa 0.1 --out x.h5",
]


def timed(argv, env) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, env=env, capture_output=True)
    return time.perf_counter() - t0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--out", default=str(Path(__file__).parent / "results" / "cli_start.txt"))
    a = p.parse_args(argv)
    cached = tempfile.mkdtemp()
    env = dict(os.environ, JAXCREEP_CACHE=cached)
    subprocess.run(["jaxcreep", "--help"], env=env, capture_output=True, check=True)
    rows = ["| command | cached: median s (min-max) | cold: median s (min-max) |", "|---|---|---|"]
    for label in COMMANDS:
        cmd = shlex.split(label.replace("python", sys.executable, 1))
        cells = []
        for cold in (False, True):
            if cold and cmd[0] != "jaxcreep":
                cells.append("-")
                continue
            times = []
            for _ in range(a.repeats):
                folder = tempfile.mkdtemp() if cold else cached
                times.append(timed(cmd, dict(env, JAXCREEP_CACHE=folder)))
                if cold:
                    shutil.rmtree(folder)
            cells.append(f"{statistics.median(times):.2f} ({min(times):.2f}-{max(times):.2f})")
        rows.append(f"| `{label}` | {cells[0]} | {cells[1]} |")
    shutil.rmtree(cached)
    append_block(a.out, "cli_start.py", argv if argv is not None else sys.argv[1:], rows)


if __name__ == "__main__":
    main()
