"""The benchmarks' raw-output files: one CSV row appended at a time (a run interrupted keeps
the rows it finished)."""

import csv
import datetime
import os
import platform
import subprocess
from pathlib import Path


def append_row(path: Path, fields, row: dict) -> None:
    """Append ``row`` (keys ``fields``) to the CSV ``path``, with a header if the file is new,
    and print it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fields)
        if new:
            w.writeheader()
        w.writerow(row)
    print(", ".join(f"{k}={row.get(k, '')}" for k in fields), flush=True)


def commit() -> str:
    """The short hash of the repository's HEAD (the commit a results file names)."""
    return subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
        cwd=Path(__file__).parent,
    ).stdout.strip()  # fmt: skip


def append_block(path, script: str, args, lines, machine_extra: str = "") -> None:
    """Print ``lines`` headed by the command (``python benchmarks/<script> args``), date,
    commit and machine, and append them to ``path`` as one block."""
    head = [
        f"# python benchmarks/{script} " + " ".join(args),
        f"# {datetime.date.today()}, commit {commit()}, "
        f"{platform.processor() or platform.machine()} {os.cpu_count()} cores, float64"
        + machine_extra,
    ]
    block = "\n".join(head + list(lines)) + "\n\n"
    print(block)
    with open(path, "a") as f:
        f.write(block)
