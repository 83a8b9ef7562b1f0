"""The paper's finite-size question: sigma_c, the periodic locking at small Delta and the creep
rate against the system size N (docs/finite-size.md).

Usage:
  python benchmarks/finite_size.py critical --n N (--seeds K | --seed-list a,b)
      [--step 0.0002] [--start 0.02] [--solver fire|slow-shift|quasistatic] --csv critical.csv
      [--preparations DIR]
  python benchmarks/finite_size.py locking --n N --critical critical.csv --out sweep.h5
      [--solver S] [--deltas 0.01,0.02,0.03] [--below 1,2,4,8] [--cycles 100] [--chunk 5]
      [--seeds K | --seed-list a,b] [--critical-start S] [--preparations DIR]
      [--max-steps 100000]
  python benchmarks/finite_size.py creep --n N --critical critical.csv --out sweep.h5
      [--solver S] [--points 0.45:0.1,0.65:0.06,0.9:0.15] [--cycles 40] [--transient 10]
      [--seeds K | --seed-list a,b] [--critical-start S] [--preparations DIR]
      [--max-steps 100000]
  python benchmarks/finite_size.py time --n N [--sigma 0.004] [--delta 0.02] [--cycles 3]
  python benchmarks/finite_size.py report sweep.h5 [sweep.h5 ...] [--tail 10] [--zero 1e-9]
  python benchmarks/finite_size.py starts --critical critical.csv
  python benchmarks/finite_size.py figure sweep.h5 [sweep.h5 ...] --critical critical.csv
      --png finite_size.png
  python benchmarks/finite_size.py figure --reports benchmarks/results/finite_size_*.txt
      --png docs/finite_size.png

``critical`` measures sigma_c of seeds 0 .. K-1 (or ``--seed-list``) by the
descending-stress protocol (the paper's,
:func:`jaxcreep.scenes.homogeneous_measurements.critical_stress`) in steps of ``--step``,
one CSV row per seed appended as it is done (a rerun skips the seeds in the
file: resumable). ``locking`` sweeps, for every seed in the CSV at this N and solver, the
stresses sigma_c - k * step (k in ``--below``) at each Delta, every point from the seed's
packing, and ``creep`` the points (sigma / sigma_c, Delta); both are ordinary checkpointed
sweeps (the same command resumes) in which every point starts from its seed's state arrested
at sigma_c by the same descent (the paper's preparation, ``Setup.from_above`` with
``Setup.critical_solver`` the CSV rows' solver, ``--critical-solver`` or else ``--solver``,
from the rows' start, ``--critical-start`` where the CSV holds descents of a size from
several starts; the sweep records its own descents' sigma_c, which must equal the CSV's),
with repeating
points not integrated (:class:`jaxcreep.RunSettings` ``stop_repeats``) and ``--max-steps``
FIRE steps allowed per relaxation (the scene's ``max_steps``, its default 100 000; a
relaxation that hits it stops its point as NOT_CONVERGED). With
``--preparations DIR`` (a store, :mod:`jaxcreep.preparations`) ``critical`` keeps each seed's
arrested state there and the sweeps given the same store start from it instead of descending
again. ``report`` prints,
per point, whether it locks (its strain within ``--zero`` of its final value over the last
``--tail`` cycles), the cycle from which it stays there, the strain it crept before (before
its lock or the cycle in which it failed), the cycle from which its state repeated, and the
fraction of locked points per (N, Delta, k) with its Wilson score interval (68 %); then each
locking sweep's histories (a held point that did not lock: its rate over windows of
``--window`` cycles; a point that failed later: the strain it crept before, and how it
failed); for creep sweeps the mean delta eps per (N, sigma / sigma_c, Delta) over the seeds.
``starts`` compares, seed by seed, sigma_c of the descents of one N from two starts.
``time`` times a few cycles of each solver at N (seed 0, after compilation); ``figure`` draws
sigma_c, the locked fraction of held points per Delta and delta eps against N, per solver
and start of the descent, from the sweep files and the CSV or, with ``--reports``, from
text files instead: ``report``'s outputs (each sweep file's latest block, one per h5 name,
N and solver, however many files repeat it) and sigma_c rows (the ``critical`` command's
printed lines or the CSV's, each seed's once).
"""

import argparse
import csv
import datetime
import platform
import re
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from _results import append_row, commit  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import io, preparations, solvers, sweep  # noqa: E402
from jaxcreep.scenes.homogeneous import Homogeneous, Setup  # noqa: E402
from jaxcreep.scenes.homogeneous_measurements import DESCENT_SOLVERS  # noqa: E402
from jaxcreep.status import Status  # noqa: E402

CRITICAL_FIELDS = ("n", "seed", "solver", "step", "start", "sigma_c", "levels", "seconds", "commit")


def header() -> str:
    """The raw-output header: command, date, commit, machine."""
    return (
        f"# python benchmarks/finite_size.py {' '.join(sys.argv[1:])}\n"
        f"# {datetime.date.today()}, commit {commit()}, {platform.machine()} "
        f"{len(jax.devices())} device(s) ({jax.devices()[0].platform}), float64"
    )


def critical(a) -> None:
    """sigma_c of each seed, a CSV row per seed; seeds already in the CSV (same N, solver,
    step and start) are skipped. With ``--preparations``, each seed's arrested state goes
    into that store, from which the sweeps of the same descent then start."""
    path = Path(a.csv)
    done = {
        (int(r["n"]), int(r["seed"]), r["solver"], float(r["step"]), float(r["start"]))
        for r in _rows(path)
    }
    scene = Homogeneous(n=a.n)
    # The descent the sweeps' preparation makes (Setup.from_above), so the store serves them.
    setup = Setup(
        from_above=True, critical_start=a.start, critical_step=a.step, critical_solver=a.solver
    )
    print(header(), flush=True)
    seeds = range(a.seeds) if a.seed_list is None else _ints(a.seed_list)
    for seed in seeds:
        if (a.n, seed, a.solver, a.step, a.start) in done:
            continue
        params, store = scene.make_params(), a.preparations
        stored = store and preparations.entry(store, scene, seed, params, setup)[0]
        cached = bool(stored) and stored.exists()
        t0 = time.perf_counter()
        prep = preparations.prepare(scene, seed, params, setup, store)
        # a descent read from the store: the time it took when it was made
        seconds = io.read(stored)[0]["seconds"] if cached else time.perf_counter() - t0
        sigma_c = prep.seed_data["sigma_c"]
        row = dict(
            n=a.n,
            seed=seed,
            solver=a.solver,
            step=a.step,
            start=a.start,
            sigma_c=f"{sigma_c:.6g}",
            levels=round((a.start - sigma_c) / a.step) + 1,
            seconds=f"{seconds:.1f}",
            commit=commit(),
        )
        append_row(path, CRITICAL_FIELDS, row)


def timing(a) -> None:
    """Seconds and FIRE steps per cycle of each solver at N, from a prepared and loaded
    packing of seed 0, after compilation, the state carried from cycle to cycle."""
    print(header(), flush=True)
    scene = Homogeneous(n=a.n)
    t0 = time.perf_counter()
    prep = scene.prepare(0)
    t_prep = time.perf_counter() - t0
    params = scene.make_params(sigma=a.sigma, delta=a.delta)
    t0 = time.perf_counter()
    loaded, _ = jax.block_until_ready(
        jaxcreep.load(scene, prep.state, prep.nb, prep.packing, params)
    )
    t_load = time.perf_counter() - t0
    print(
        f"N = {a.n}, l = {float(prep.packing.lengths[0]):.1f}: prepared in {t_prep:.1f} s, "
        f"loaded at sigma = {a.sigma} in {t_load:.1f} s (with compilation), status "
        f"{int(loaded.status)}"
    )
    print("| N | solver | Delta | cycle | wall s | FIRE steps | status |")
    print("|---|---|---|---|---|---|---|")
    for solver in a.solvers.split(","):
        slow = solvers.make(solver, scene)
        st, nb = loaded.x, loaded.aux
        args = (scene, st, nb, prep.packing, params, 1, None, 0, slow)
        fn = jaxcreep.run_cycles.lower(*args).compile()
        for k in range(a.cycles):
            t0 = time.perf_counter()
            st, nb, status, rec = jax.block_until_ready(
                fn(st, nb, prep.packing, params, None, 0, slow)
            )
            wall = time.perf_counter() - t0
            print(
                f"| {a.n} | {solver} | {a.delta:g} | {k + 1} | {wall:.2f} | "
                f"{int(rec.steps[0])} | {int(status)} |",
                flush=True,
            )


def _ints(text: str) -> list:
    """The integers of a comma-separated option ("1,2,4")."""
    return [int(v) for v in text.split(",")]


def _rows(path: Path) -> list:
    """The rows of a CSV file as dicts (none where it does not exist)."""
    return list(csv.DictReader(path.open(newline=""))) if path.exists() else []


def _critical_of(path, n, solver, start=None) -> dict:
    """{seed: (sigma_c, step, start)} at this N by this solver's descent from ``start`` (None:
    the one start the CSV has at this N and solver)."""
    out: dict = {}
    for r in _rows(Path(path)):
        if int(r["n"]) == n and r["solver"] == solver:
            out.setdefault(float(r["start"]), []).append(r)
    if start is None and len(out) > 1:
        raise SystemExit(
            f"sigma_c at N = {n} by {solver} from the starts {sorted(out)} in {path}: "
            "choose one (--critical-start)"
        )
    rows = out.get(start, []) if start is not None else next(iter(out.values()), [])
    if not rows:
        raise SystemExit(f"no sigma_c at N = {n} by {solver} from {start or 'any start'} in {path}")
    crit = {}
    for r in rows:
        if int(r["seed"]) in crit:
            raise SystemExit(f"seed {r['seed']} at N = {n} by {solver} twice in {path}")
        crit[int(r["seed"])] = (float(r["sigma_c"]), float(r["step"]), float(r["start"]))
    return crit


def _sweep(a, crit, seeds, sigmas, deltas, **extra) -> None:
    """The points as one sweep, each from its seed's state arrested at sigma_c (the
    paper's preparation: ``Setup.from_above``, the descent of the CSV rows ``crit``)."""
    step, start = _descent_of(crit)
    scene = Homogeneous(n=a.n, max_steps=a.max_steps)
    grid = sweep.points_grid(scene, seeds, sigma=sigmas, delta=deltas)
    print(header(), flush=True)
    print(f"{len(grid.seed)} points, solver {a.solver}, {a.cycles} cycles, chunk {a.chunk}")
    t0 = time.perf_counter()
    res = sweep.run(
        scene,
        a.out,
        setup=Setup(
            from_above=True,
            critical_start=start,
            critical_step=step,
            critical_solver=_descent(a),
        ),
        points=grid,
        cycles=a.cycles,
        chunk=a.chunk,
        solver=a.solver,
        progress=not a.quiet,
        preparations=a.preparations,
        **extra,
    )
    print(f"wall {time.perf_counter() - t0:.1f} s, status {np.bincount(res['status'])}")
    print(f"sigma_c of the sweep's own descents: {res['seeds']['sigma_c']}")


def _descent(a) -> str:
    """Whose descent places the points: ``--critical-solver``, else ``--solver``."""
    return a.critical_solver or a.solver


def _chosen(a, crit: dict) -> list:
    """The CSV's (seed, row) pairs a sweep runs: ``--seed-list`` if given, else the first
    ``--seeds``; a listed seed without a row is an error."""
    if a.seed_list is None:
        return sorted(crit.items())[: a.seeds]
    seeds = _ints(a.seed_list)
    missing = [v for v in seeds if v not in crit]
    if missing:
        raise SystemExit(f"--seed-list: no sigma_c for seed(s) {missing} at N = {a.n}")
    return [(v, crit[v]) for v in seeds]


def locking(a) -> None:
    """Stresses k fine steps below each seed's sigma_c at each Delta."""
    crit = _critical_of(a.critical, a.n, _descent(a), a.critical_start)
    below = _ints(a.below)
    deltas = [float(d) for d in a.deltas.split(",")]
    seeds, sigmas, ds = [], [], []
    for seed, (sc, step, _) in _chosen(a, crit):
        for d in deltas:
            for k in below:
                seeds.append(seed)
                sigmas.append(round(sc - k * step, 12))
                ds.append(d)
    _sweep(a, crit, seeds, sigmas, ds, transient=0)


def creep(a) -> None:
    """The points (sigma / sigma_c, Delta) of the creep-rate figure, per seed's sigma_c."""
    crit = _critical_of(a.critical, a.n, _descent(a), a.critical_start)
    pts = [tuple(float(v) for v in p.split(":")) for p in a.points.split(",")]
    seeds, sigmas, ds = [], [], []
    for seed, (sc, _, _) in _chosen(a, crit):
        for ratio, d in pts:
            seeds.append(seed)
            sigmas.append(round(ratio * sc, 12))
            ds.append(d)
    _sweep(a, crit, seeds, sigmas, ds, transient=a.transient)


def _descent_of(crit: dict) -> tuple:
    """The one descent (step, start) of the seeds' sigma_c."""
    descents = {(step, start) for _, step, start in crit.values()}
    if len(descents) != 1:
        raise SystemExit(f"sigma_c by several descents (step, start) {sorted(descents)}")
    return descents.pop()


def _point_rows(attrs, data, tail, zero) -> list:
    """One dict per point: status, locked, lock cycle, ``crept`` (the strain gained before
    its lock; for a point that failed, before the cycle in which it failed, 0 for a failure
    in the loading or the first cycle; else over every cycle done), repeat found, delta eps
    over the cycles after the file's transient and, for a point that held, its mean FIRE
    steps per cycle (a repeating point's copied cycles count as recorded); also ``gains`` and
    ``cycle_steps``: its strain gain and FIRE steps in each cycle done."""
    done = int(attrs["completed_cycles"])
    transient = int(attrs["transient"])
    strain = data["cycles/strain"][:, : done + 1]
    repeat = data.get("points/repeat_cycle", np.full(strain.shape[0], -1))
    rows = []
    measured = done > transient  # cycles after the transient (a sweep still running may lack them)
    for i in range(strain.shape[0]):
        off = np.abs(strain[i] - strain[i, -1]) >= zero
        held = int(data["points/status"][i]) == 0
        locked = held and not off[-tail - 1 :].any()
        cycle = int(np.nonzero(off)[0].max() + 1) if off.any() else 0
        failed = int(data["points/failed_cycle"][i])
        # a failed point's records after its failure hold the failing relaxation's strain
        end = max(failed - 1, 0) if not held else cycle if locked else done
        rows.append(
            dict(
                seed=int(data["points/seed"][i]),
                sigma=float(data["points/sigma"][i]),
                delta=float(data["points/delta"][i]),
                status=int(data["points/status"][i]),
                failed=failed,
                locked=locked,
                cycle=cycle,
                crept=float(strain[i, end] - strain[i, 0]),
                repeat=int(repeat[i]),
                deps=float(np.diff(strain[i])[transient:].mean()) if held and measured else np.nan,
                steps=float(data["cycles/steps"][i, 1 : done + 1].mean())
                if held and done
                else np.nan,
                gains=np.diff(strain[i]),
                cycle_steps=data["cycles/steps"][i, 1 : done + 1],
            )
        )
    return rows


def _histories(rows, locked_known: bool, window: int) -> None:
    """Per held point that did not lock: delta eps per cycle over consecutive windows of
    ``window`` cycles, its smallest and largest single cycle and FIRE steps per cycle; per
    point that failed (flowed, or another failure, named) after its first cycle: the strain
    it crept before."""
    out = []
    for r in rows:
        head = f"| {r['seed']} | {r['sigma']:.5f} | {r['k']} | {r['delta']:g} |"
        g = r["gains"]
        if r["status"] == 0 and not (locked_known and r["locked"]) and len(g):
            spans = [(a, min(a + window, len(g))) for a in range(0, len(g), window)]
            rates = ", ".join(f"{a + 1}-{b}: {g[a:b].mean():.3g}" for a, b in spans)
            st = r["cycle_steps"]
            state = "held, not locked" if locked_known else "held (too few cycles for a lock)"
            out.append(
                f"{head} {state}: per cycle over cycles {rates}; single cycles "
                f"{g.min():.3g} to {g.max():.3g}; FIRE steps per cycle {st.min():.0f} to "
                f"{st.max():.0f} |"
            )
        elif r["status"] != 0 and r["failed"] > 1:
            ended = "flowed" if r["status"] & Status.FLOWING else "stopped"
            if r["status"] != Status.FLOWING:
                ended += f" ({_bits(r['status'])})"
            before = "in cycle 1" if r["failed"] == 2 else f"over cycles 1-{r['failed'] - 1}"
            out.append(f"{head} crept {r['crept']:.3g} {before}, {ended} in cycle {r['failed']} |")
    if out:
        print(f"\n| seed | sigma | k | Delta | history (windows of {window} cycles) |")
        print("|---|---|---|---|---|")
        print("\n".join(out))


def _bits(code: int) -> str:
    """A status code's flag names, joined by '+' (jaxcreep.status.Status)."""
    return "+".join(f.name for f in Status if f and f & code) or str(code)


def _binomial(k: int, n: int) -> tuple:
    """k / n and its Wilson score interval at one standard deviation (z = 1, 68 %): inside
    [0, 1] and not of zero width at k = 0 or n, where the standard error sqrt(p (1 - p) / n)
    is zero."""
    p = k / n
    centre = (p + 1 / (2 * n)) / (1 + 1 / n)
    half = np.sqrt(p * (1 - p) / n + 1 / (4 * n**2)) / (1 + 1 / n)
    # the bounds hold p and stay in [0, 1] through round-off (at k = 0 or n one is p)
    return p, float(np.clip(centre - half, 0.0, p)), float(np.clip(centre + half, p, 1.0))


def _fraction(k: int, n: int) -> str:
    """k / n with its Wilson score interval (:func:`_binomial`) as text."""
    p, lo, hi = _binomial(k, n)
    return f"{k}/{n} = {p:.2f} ({lo:.2f}-{hi:.2f})"


def _sweeps(a):
    """Each file of ``a.files`` as (path, attrs, rows): its points (:func:`_point_rows`) with
    ``k`` (fine steps below the seed's sigma_c, -1 unknown) and ``ratio`` (sigma / sigma_c)
    from the CSV ``a.critical``, by ``a.critical_solver`` or else the file's descent, from the
    file's descent's start."""
    crit = {}
    for r in _rows(Path(a.critical)) if a.critical else []:
        key = (int(r["n"]), r["solver"], float(r["start"]), int(r["seed"]))
        crit[key] = (float(r["sigma_c"]), float(r["step"]))
    for path in a.files:
        attrs, data = io.read(path)
        whose = a.critical_solver or attrs.get("critical_solver", io.IMPLIED["critical_solver"])
        start = _start(attrs)
        rows = _point_rows(attrs, data, a.tail, a.zero)
        for r in rows:
            sc, step = crit.get((int(attrs["n"]), whose, start, r["seed"]), (np.nan, np.nan))
            r["k"] = int(round((sc - r["sigma"]) / step)) if np.isfinite(sc) else -1
            r["ratio"] = round(r["sigma"] / sc, 2) if np.isfinite(sc) else np.nan
        yield path, attrs, rows


def _start(attrs) -> float:
    """The start of the descent that prepared a sweep file's points."""
    return float(attrs.get("critical_start", io.IMPLIED["critical_start"]))


def _locked_by_delta(rows) -> list:
    """(Delta, points that held, of them locked) over every k, per Delta of a locking sweep."""
    out = []
    for d in sorted({r["delta"] for r in rows}):
        held = [r for r in rows if r["delta"] == d and r["status"] == 0]
        out.append((d, len(held), sum(r["locked"] for r in held)))
    return out


def _mean_err(v) -> tuple:
    """Mean and its standard error (nan for fewer than two values)."""
    err = np.std(v, ddof=1) / np.sqrt(len(v)) if len(v) > 1 else np.nan
    return float(np.mean(v)), float(err)


def _decided(attrs, tail: int) -> bool:
    """Whether a sweep file has cycles enough for its numbers: a locking sweep more than
    ``tail`` (a lock is the last ``tail`` cycles unchanged), a creep sweep more than its
    transient (a sweep still running may have fewer)."""
    done = int(attrs["completed_cycles"])
    return done > (tail if attrs["transient"] == 0 else int(attrs["transient"]))


def _block(attrs, rows, tail: int) -> dict:
    """A sweep file's points (:func:`_point_rows`, with ``ratio``) as :func:`_pooled` takes
    them: its N, solver, the start of its descent, whether it is a creep sweep (one with a
    transient) and whether it has cycles enough for its numbers (:func:`_decided`)."""
    return dict(
        n=int(attrs["n"]),
        solver=attrs["solver"],
        start=_start(attrs),
        creep=int(attrs["transient"]) != 0,
        decided=_decided(attrs, tail),
        rows=rows,
    )


def _pooled(blocks) -> tuple:
    """The sweeps' points (:func:`_block`) pooled per size, over files (a size's seeds may be
    split): locking {(solver, start, Delta): {N: [locked, held]}} and creep
    {(solver, start, sigma / sigma_c, Delta): {N: [delta eps of each held point]}}, start
    the descent's that prepared the points; a sweep without cycles enough is left out."""
    locked: dict = {}
    rates: dict = {}
    for b in blocks:
        n, solver, start, rows = b["n"], b["solver"], b["start"], b["rows"]
        if not b["decided"]:
            continue
        if not b["creep"]:
            for d, held, lk in _locked_by_delta(rows):
                pair = locked.setdefault((solver, start, d), {}).setdefault(n, [0, 0])
                pair[0] += lk
                pair[1] += held
            continue
        for r in rows:
            key = (solver, start, r["ratio"], r["delta"])
            v = rates.setdefault(key, {}).setdefault(n, [])
            if r["status"] == 0:
                v.append(r["deps"])
    return locked, rates


def _descents(rows) -> dict:
    """sigma_c of each seed per descent and size, {(solver, start): {N: [sigma_c, ...]}},
    from rows of the critical CSV (or of its text, :func:`_critical_lines`)."""
    by: dict = {}
    for r in rows:
        key = (r["solver"], float(r["start"]))
        by.setdefault(key, {}).setdefault(int(r["n"]), []).append(float(r["sigma_c"]))
    return by


_SIGMA_C_KEYS = {"n", "seed", "solver", "start", "sigma_c"}
_PAIR = re.compile(r"(\w+)=([^,\s]+)")
_BLOCK = re.compile(
    r"^## (?P<h5>\S+\.h5): N = (?P<n>\d+), solver (?P<solver>[\w-]+),"
    r"(?: descent from (?P<start>[0-9.e-]+),)? (?P<cycles>\d+) cycles"
)


def _critical_lines(lines) -> list:
    """The sigma_c rows in a text file's lines, each a dict of strings as the CSV's: the
    ``critical`` command's printed rows (``n=500, seed=0, solver=..., sigma_c=...``) and the
    CSV's rows under its header line (``n,seed,solver,...``), commented out (#) or not."""
    rows, fields = [], None
    for line in lines:
        text = line.lstrip("#").strip()
        pairs = dict(_PAIR.findall(text))
        values = [v.strip() for v in text.split(",")]
        if _SIGMA_C_KEYS <= pairs.keys():
            rows.append(pairs)
        elif _SIGMA_C_KEYS <= set(values):
            fields = values  # a CSV's header: its rows follow
            continue
        elif fields and len(values) == len(fields) and values[0].isdigit():
            rows.append(dict(zip(fields, values, strict=True)))
            continue
        fields = None
    return rows


def _point_of(line: str) -> dict:
    """A point of a report's per-seed table (``| seed | sigma | k | Delta | status | locked
    | ... | deps | ... |``): seed, sigma, k, Delta, status, locked (None where the report had
    too few cycles for it) and delta eps after the transient (nan where it did not hold)."""
    c = [v.strip() for v in line.strip().strip("|").split("|")]
    return dict(
        seed=int(c[0]),
        sigma=float(c[1]),
        k=int(c[2]),
        delta=float(c[3]),
        status=int(c[4].split()[0]),
        locked={"yes": True, "no": False}.get(c[5]),
        deps=float(c[9]),
    )


def _report_blocks(lines) -> list:
    """The blocks of ``report`` in a text file's lines, one per sweep file reported (its
    header ``## F.h5: N = ..., solver ..., descent from ..., C cycles``): the h5 file's name,
    N, solver, start, cycles, its points (:func:`_point_of`; ``text``: their table's lines)
    and, for a creep sweep, its table per (sigma / sigma_c, Delta) as ``summary`` [(ratio,
    Delta, deps, held)]; a line starting with # other than a header ends a block."""
    blocks, b, table = [], None, None
    for line in lines:
        m = _BLOCK.match(line)
        if m:
            start = float(m["start"] or io.IMPLIED["critical_start"])
            b = dict(name=Path(m["h5"]).name, n=int(m["n"]), solver=m["solver"], start=start)
            b.update(cycles=int(m["cycles"]), rows=[], text=[], summary=[], creep=False)
            blocks.append(b)
        elif line.startswith("#"):
            b = None
        elif b is None:
            continue
        elif line.startswith("| seed | sigma | k | Delta | status |"):
            table = "points"
        elif line.startswith("| sigma/sigma_c | Delta |"):
            table, b["creep"] = "summary", True
        elif not line.startswith("|"):
            table = None
            transient = re.search(r"more than the transient (\d+)", line)
            b["creep"] = b["creep"] or bool(transient and int(transient[1]))
        elif line.startswith("|---") or table is None:
            continue
        elif table == "points":
            b["rows"].append(_point_of(line))
            b["text"].append(line.strip())
        else:
            c = [v.strip() for v in line.strip().strip("|").split("|")]
            b["summary"].append((float(c[0]), float(c[1]), c[2], c[3]))
    for b in blocks:
        b["decided"] = bool(b["rows"]) and all(r["locked"] is not None for r in b["rows"])
    return blocks


def _latest(blocks) -> list:
    """One block per sweep file (its name, N and solver): of its blocks (in several files,
    or twice in one: a sweep reported when stopped and again later) the one of the most
    cycles, of those the last read; one dropped at the same cycles with other points is
    printed."""
    kept: dict = {}
    for b in blocks:
        key = (b["name"], b["n"], b["solver"])
        old = kept.get(key)
        if old is not None:
            if old["cycles"] == b["cycles"] and old["text"] != b["text"]:
                print(
                    f"{key[0]} at {b['cycles']} cycles: other points in {b['file']} than in "
                    f"{old['file']}: {b['file']}'s kept"
                )
            if old["cycles"] > b["cycles"]:
                continue
        kept[key] = b
    print(f"{len(blocks)} report blocks read, {len(kept)} sweep files kept (the latest of each)")
    return list(kept.values())


def _ratios(b, crit: dict) -> None:
    """Each point's ``ratio`` sigma / sigma_c (to 2 decimals, as :func:`_sweeps`) by its
    seed's sigma_c in ``crit`` {(N, solver, start, seed): row} of the block's descent (where
    it has none: the ratio of its Delta in the report's table, printed); the points whose k
    disagrees with that sigma_c and, in a creep block, a (ratio, Delta) whose held points or
    mean delta eps (to 0.1 %: the points' are rounded) differ from the report's own table
    are printed."""
    table = {d: ratio for ratio, d, _, _ in b["summary"]}  # a creep sweep's one ratio per Delta
    for r in b["rows"]:
        row = crit.get((b["n"], b["solver"], b["start"], r["seed"]))
        sc = float(row["sigma_c"]) if row else np.nan
        r["ratio"] = round(r["sigma"] / sc, 2) if row else table.get(r["delta"], np.nan)
        if not row:
            print(
                f"{b['name']}: no sigma_c of seed {r['seed']}; sigma / sigma_c {r['ratio']:g} "
                "from the report's table, by Delta"
            )
        if row and "step" in row and round((sc - r["sigma"]) / float(row["step"])) != r["k"]:
            print(
                f"{b['name']}: seed {r['seed']}, sigma {r['sigma']}: k {r['k']} in the "
                f"report, not that of sigma_c {sc}"
            )
    if not b["creep"] or not b["decided"]:
        return
    mine = {(r["ratio"], r["delta"]) for r in b["rows"]}
    if mine != {(ratio, d) for ratio, d, _, _ in b["summary"]}:
        print(f"{b['name']}: points at (sigma/sigma_c, Delta) {sorted(mine)}, not the table's")
    for ratio, d, text, held in b["summary"]:
        g = [r for r in b["rows"] if (r["ratio"], r["delta"]) == (ratio, d)]
        v = [r["deps"] for r in g if r["status"] == 0]
        mean = "{:.4g} +- {:.2g}".format(*_mean_err(v)) if v else "flows"
        table = float(text.split()[0]) if text != "flows" else np.nan
        same = text == mean or (bool(v) and np.isclose(_mean_err(v)[0], table, rtol=1e-3))
        if not same or f"{len(v)}/{len(g)}" != held:  # the table's from unrounded rates
            print(
                f"{b['name']}: at {ratio:g} sigma_c, Delta {d:g}: {mean} ({len(v)}/{len(g)} "
                f"held) from the points, {text} ({held}) in the table"
            )


def _read_reports(paths) -> tuple:
    """The sigma_c rows (:func:`_critical_lines`) and the report blocks (:func:`_report_blocks`)
    of text files: each seed's sigma_c once per (N, solver, start) (a row printed twice, as
    the command's line and the CSV's, or in two files, counted once), the latest block of
    each sweep file (:func:`_latest`) with its points' sigma / sigma_c (:func:`_ratios`);
    a file with neither and a seed's sigma_c that differs between rows are printed."""
    crit: dict = {}
    blocks = []
    for path in paths:
        lines = Path(path).read_text().splitlines()
        found = _critical_lines(lines)
        for r in found:
            key = (int(r["n"]), r["solver"], float(r["start"]), int(r["seed"]))
            if key in crit and float(crit[key]["sigma_c"]) != float(r["sigma_c"]):
                print(
                    f"{path}: sigma_c {r['sigma_c']} of (N, solver, start, seed) {key}, "
                    f"before {crit[key]['sigma_c']}: the first kept"
                )
            crit.setdefault(key, r)
        got = _report_blocks(lines)
        blocks += [dict(b, file=path) for b in got]
        if not found and not got:
            print(f"{path}: no sigma_c rows and no report blocks, not used")
    blocks = _latest(blocks)
    for b in blocks:
        _ratios(b, crit)
    return list(crit.values()), blocks


def _figure_data(a) -> tuple:
    """The figure's numbers, from the sweep files ``a.files`` and the critical CSV or from
    the text files ``a.reports`` (``report``'s outputs and sigma_c rows): sigma_c per descent
    and size (:func:`_descents`), then the locked counts and the rates of :func:`_pooled`."""
    if a.reports:
        if a.files or a.critical:
            raise SystemExit("figure: sweep files with --critical, or --reports, not both")
        crit, blocks = _read_reports(a.reports)
        return _descents(crit), *_pooled(blocks)
    if not a.critical:
        raise SystemExit("figure: sweep files with --critical, or --reports")
    blocks = [_block(attrs, rows, a.tail) for _, attrs, rows in _sweeps(a)]
    return _descents(_rows(Path(a.critical))), *_pooled(blocks)


def _label(solver: str, start: float) -> str:
    """A descent's name in the legends: its solver (the scenes' default marked) and start."""
    default = " (default)" if solver == Homogeneous.default_solver else ""
    return f"{solver}{default} from {start:g}"


_STYLES = (("s", ":"), ("o", "-"), ("^", "--"), ("D", "-."), ("v", (0, (1, 3))))


def _draw_critical(ax, by: dict, colour: dict) -> None:
    """sigma_c against N per descent (solver, start): each seed's (dots) and their mean +-
    its standard error."""
    for i, ((solver, start), sizes) in enumerate(sorted(by.items())):
        ns = sorted(sizes)
        stats = [_mean_err(sizes[n]) for n in ns]
        c = colour[solver, start]
        label = _label(solver, start)
        apart = 1.05 ** (i - (len(by) - 1) / 2)  # the descents' seeds side by side
        ax.errorbar(
            [n * apart for n in ns],
            [m for m, _ in stats],
            [e for _, e in stats],
            marker="o",
            capsize=3,
            color=c,
            label=label,
        )
        for n in ns:
            ax.plot([n * apart] * len(sizes[n]), sizes[n], ".", color=c, alpha=0.4)
    ax.set(xlabel="N", ylabel="sigma_c (descent from above)")
    ax.set_title("sigma_c: seeds (dots), mean +- s.e.")


def _draw_locking(ax, locked: dict, colour: dict) -> None:
    """The locked fraction of the held points against N (Wilson 68 % interval), per descent
    (colour) and Delta (marker), the sizes with a held point; the series side by side, their
    counts (N: locked / held) in the legend."""
    pts = {key: sorted((n, *v) for n, v in by_n.items() if v[1]) for key, by_n in locked.items()}
    pts = {key: p for key, p in sorted(pts.items()) if p}  # the sizes with a held point
    deltas = sorted({d for _, _, d in pts})
    for i, ((solver, start, d), p) in enumerate(pts.items()):
        frac, lo, hi = np.array([_binomial(lk, held) for _, lk, held in p]).T
        x = [q[0] * 1.08 ** (i - (len(pts) - 1) / 2) for q in p]  # apart, not on top
        marker, line = _STYLES[deltas.index(d) % len(_STYLES)]
        counts = ", ".join(f"{n}: {lk}/{held}" for n, lk, held in p)
        label = f"{_label(solver, start)}, Delta {d:g}: {counts}"
        ax.errorbar(
            x,
            frac,
            (frac - lo, hi - frac),
            marker=marker,
            ls=line,
            capsize=3,
            color=colour[solver, start],
            label=label,
        )
    ax.set(xlabel="N", ylabel="locked / held (every k; Wilson 68 % interval)", ylim=(-0.05, 1.05))
    ax.set_title("periodic locking of the held points")


def _draw_rates(ax, rates: dict, colour: dict) -> None:
    """delta eps per cycle against N (mean +- s.e. over the held seeds, the sizes with two
    of them) per descent (colour) and point (sigma / sigma_c, Delta; marker)."""
    pts = {
        key: sorted((n, *_mean_err(v)) for n, v in by_n.items() if len(v) > 1)
        for key, by_n in sorted(rates.items())
    }
    pts = {key: p for key, p in pts.items() if p}  # the points with two held seeds at a size
    ratios = sorted({ratio for _, _, ratio, _ in pts})
    for i, ((solver, start, ratio, d), p) in enumerate(pts.items()):
        apart = 1.03 ** (i - (len(pts) - 1) / 2)  # the error bars side by side
        marker, line = _STYLES[ratios.index(ratio) % len(_STYLES)]
        label = f"{_label(solver, start)}, {ratio:g} sigma_c, Delta {d:g}"
        ax.errorbar(
            [q[0] * apart for q in p],
            [q[1] for q in p],
            [q[2] for q in p],
            marker=marker,
            ls=line,
            capsize=3,
            color=colour[solver, start],
            label=label,
        )
    ax.set(
        yscale="log",  # the rates at 0.9 sigma_c, Delta 0.15 are ten times the others
        xlabel="N",
        ylabel="delta eps per cycle (mean +- s.e. over seeds)",
    )
    ax.set_title("creep rate at fixed sigma / sigma_c")


def figure(a) -> None:
    """sigma_c, the locked fraction of held points and delta eps against N, per descent
    (solver and start), from the sweep files and the critical CSV or from the text files of
    ``--reports`` (:func:`_figure_data`), in one drawing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by, locked, rates = _figure_data(a)
    keys = set(by) | {k[:2] for k in locked} | {k[:2] for k in rates}
    colour = {key: f"C{i}" for i, key in enumerate(sorted(keys))}
    fig, (ax_c, ax_l, ax_r) = plt.subplots(1, 3, figsize=(15, 5))
    _draw_critical(ax_c, by, colour)
    _draw_locking(ax_l, locked, colour)
    _draw_rates(ax_r, rates, colour)
    sizes = sorted({n for solver in by.values() for n in solver})
    for ax in (ax_c, ax_l, ax_r):  # the legends under the panels, off the points
        ax.set_xscale("log")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16))
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.set_xlim(sizes[0] / 1.6, sizes[-1] * 1.6)  # room for the series side by side
        ax.minorticks_off()
    fig.tight_layout()
    fig.savefig(a.png, dpi=120, bbox_inches="tight")
    print(f"wrote {a.png}")


def starts(a) -> None:
    """The descent's start against sigma_c: per N and solver, the seeds measured from two
    starts, their paired differences (sigma_c from the lower start minus from the higher)
    and the mean difference with its standard error."""
    print(header())
    by: dict = {}
    for r in _rows(Path(a.critical)):
        key = (int(r["n"]), r["solver"])
        by.setdefault(key, {}).setdefault(float(r["start"]), {})[int(r["seed"])] = float(
            r["sigma_c"]
        )
    print("\n| N | solver | starts | seeds | sigma_c per seed (first start; second) "
          "| paired differences | mean +- s.e. | higher from the lower start |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for (n, solver), by_start in sorted(by.items()):
        if len(by_start) < 2:
            continue
        hi, lo = sorted(by_start, reverse=True)[:2]  # from the higher start, then the lower
        seeds = sorted(set(by_start[hi]) & set(by_start[lo]))
        if not seeds:
            continue
        first = [by_start[hi][k] for k in seeds]
        second = [by_start[lo][k] for k in seeds]
        diff = np.subtract(second, first)
        m, e = _mean_err(diff)
        print(
            f"| {n} | {solver} | {hi:g}, {lo:g} | {len(seeds)} | "
            f"{', '.join(f'{v:g}' for v in first)}; {', '.join(f'{v:g}' for v in second)} | "
            f"{', '.join(f'{v:+.4f}' for v in diff)} | {m:+.5f} +- {e:.5f} | "
            f"{int((diff > 0).sum())} of {len(seeds)} |"
        )


def _locking_table(rows) -> None:
    """Per (Delta, k): locked of held, flowed, the lock cycle, the creep before locking, the
    distance below sigma_c relative to it, and the rate of held points that did not lock."""
    print(
        "\n| Delta | k | (sigma_c - sigma)/sigma_c | locked (of held, Wilson 68 % interval) "
        "| flowed (in cycle 1) | median lock cycle | mean creep before locking "
        "| not locked: mean deps per cycle |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for d in sorted({r["delta"] for r in rows}):
        for k in sorted({r["k"] for r in rows}):
            g = [r for r in rows if r["delta"] == d and r["k"] == k]
            if not g:
                continue
            held = [r for r in g if r["status"] == 0]
            lk = [r for r in held if r["locked"]]
            creeping = [r["deps"] for r in held if not r["locked"]]
            below = f"{1 - np.mean([r['ratio'] for r in g]):.3f}"
            frac = _fraction(len(lk), len(held)) if held else "-"
            med = f"{np.median([r['cycle'] for r in lk]):g}" if lk else "-"
            mean = f"{np.mean([r['crept'] for r in lk]):.3g}" if lk else "-"
            flowing = [r for r in g if r["status"] & Status.FLOWING]
            first = sum(r["failed"] == 1 for r in flowing)
            flowed = f"{len(flowing)} ({first})"
            other = [r for r in g if r["status"] and not r["status"] & Status.FLOWING]
            if other:  # a failure other than flowing: the point neither held nor flowed
                flowed += "; " + ", ".join(
                    f"{_bits(r['status'])} in cycle {r['failed']}" for r in other
                )
            rate = f"{np.mean(creeping):.3g} ({len(creeping)})" if creeping else "-"
            print(f"| {d:g} | {k} | {below} | {frac} | {flowed} | {med} | {mean} | {rate} |")
    for d, held, lk in _locked_by_delta(rows):
        print(f"| {d:g} | all | | {_fraction(lk, held) if held else '-'} | | | | |")


def report(a) -> None:
    """Per point and per group: locked or not, when, how much creep before; creep rates;
    then both pooled per size over the files."""
    print(header())
    sweeps = list(_sweeps(a))
    for path, attrs, rows in sweeps:
        n, solver = int(attrs["n"]), attrs["solver"]
        print(
            f"\n## {path}: N = {n}, solver {solver}, descent from {_start(attrs):g}, "
            f"{attrs['completed_cycles']} cycles, at most {attrs['max_steps']} FIRE steps a "
            "relaxation"
        )
        print(
            "| seed | sigma | k | Delta | status | locked | lock cycle | creep before | repeat "
            "found | deps (after transient) | FIRE steps / cycle |"
        )
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        decided = _decided(attrs, a.tail)
        for r in rows:
            locked = ("yes" if r["locked"] else "no") if decided else "-"
            print(
                f"| {r['seed']} | {r['sigma']:.5f} | {r['k']} | {r['delta']:g} | {r['status']} "
                f"({r['failed']}) "
                f"| {locked} | {r['cycle'] if r['locked'] and decided else '-'} | "
                f"{r['crept']:.4g} | {r['repeat']} | {r['deps']:.4g} | {r['steps']:.0f} |"
            )
        if not decided:
            print(
                f"\ntoo few cycles yet for its numbers (a lock needs more than --tail {a.tail}, "
                f"a creep rate more than the transient {attrs['transient']}); left out of the "
                "tables and the pooled numbers"
            )
        elif attrs["transient"] == 0:  # a locking sweep: fractions per (Delta, k)
            _locking_table(rows)
        if attrs["transient"] == 0:  # the histories, as far as the sweep ran
            _histories(rows, decided, a.window)
        elif decided:  # a creep sweep: delta eps per (sigma / sigma_c, Delta) over the seeds
            print("\n| sigma/sigma_c | Delta | deps (mean +- s.e. over held seeds) | held |")
            print("|---|---|---|---|")
            for key in sorted({(r["ratio"], r["delta"]) for r in rows}):
                v = [r["deps"] for r in rows if (r["ratio"], r["delta"]) == key and not r["status"]]
                mean = "flows" if not v else "{:.4g} +- {:.2g}".format(*_mean_err(v))
                g = [r for r in rows if (r["ratio"], r["delta"]) == key]
                print(f"| {key[0]:g} | {key[1]:g} | {mean} | {len(v)}/{len(g)} |")
    _pooled_tables(sweeps, a.tail)


def survival(a) -> None:
    """Lock times as survival curves at matched distance to sigma_c: each locking sweep's
    points binned by (sigma_c - sigma) / s, s the standard deviation of sigma_c over the
    file's seeds (its size's seed spread); per bin the points that flowed (and when) and, of
    those that held, the fraction still creeping (not locked) after t cycles; a held point
    not locked when the file ends is censored there (counted as creeping to the end, no
    further)."""
    print(header())
    times = [1, 2, 5, 10, 20, 50, 100, 200]
    edges = [float(x) for x in a.bands.split(",")]
    print(
        "\n| solver | N | Delta | seed spread s | (sigma_c - sigma) / s | points | flowed (cycles) "
        "| held | " + " | ".join(f"creeping after {t}" for t in times) + " | censored at |"
    )
    print("|---|---|---|---|---|---|---|---|" + "---|" * len(times) + "---|")
    for _path, attrs, rows in _sweeps(a):
        done = int(attrs["completed_cycles"])
        sc = {r["seed"]: r["sigma"] + r["k"] * float(a.step) for r in rows if r["k"] >= 0}
        spread = float(np.std(list(sc.values()), ddof=1))
        for d in sorted({r["delta"] for r in rows}):
            group = [r for r in rows if r["delta"] == d and r["k"] >= 0]
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                band = [r for r in group if lo < r["k"] * float(a.step) / spread <= hi]
                if not band:
                    continue
                flowed = sorted(r["failed"] for r in band if r["status"])
                held = [r for r in band if not r["status"]]
                cells = []
                for t in times:
                    if t > done:
                        cells.append("-")
                        continue
                    still = sum(1 for r in held if not (r["locked"] and r["cycle"] <= t))
                    cells.append(f"{still}/{len(held)}" if held else "-")
                censored = sum(1 for r in held if not r["locked"])
                print(
                    f"| {attrs['solver']} | {attrs['n']} | {d:g} | {spread:.5f} | {lo:g}-{hi:g} | "
                    f"{len(band)} | {len(flowed)} ({','.join(map(str, flowed)) or '-'}) | "
                    f"{len(held)} | " + " | ".join(cells) + f" | {censored} at {done} |"
                )


def _pooled_tables(sweeps, tail: int) -> None:
    """The locked fraction and delta eps against N, pooled over the files of a size."""
    locked, rates = _pooled(_block(attrs, rows, tail) for _, attrs, rows in sweeps)
    if locked:
        print("\n## Pooled per size: locked of held\n")
        print("| solver | descent from | Delta | N | locked |\n|---|---|---|---|---|")
        for (solver, start, d), by_n in sorted(locked.items()):
            for n, (lk, held) in sorted(by_n.items()):
                frac = _fraction(lk, held) if held else "-"
                print(f"| {solver} | {start:g} | {d:g} | {n} | {frac} |")
    if rates:
        print("\n## Pooled per size: delta eps\n")
        print("| solver | descent from | sigma/sigma_c | Delta | N | deps |")
        print("|---|---|---|---|---|---|")
        for (solver, start, ratio, d), by_n in sorted(rates.items()):
            for n, v in sorted(by_n.items()):
                m, e = _mean_err(v) if v else (np.nan, np.nan)
                text = f"{m:.4g} +- {e:.2g} ({len(v)} held)" if v else "every point flowed"
                print(f"| {solver} | {start:g} | {ratio:g} | {d:g} | {n} | {text} |")


def _figure_parser(sub) -> None:
    """The ``figure`` command's options: the sweep files and the critical CSV, or the text
    files of ``--reports`` instead."""
    f = sub.add_parser("figure")
    f.add_argument("files", nargs="*", help="locking and creep sweeps (h5)")
    f.add_argument("--critical", help="the critical CSV (with the sweep files)")
    f.add_argument(
        "--reports",
        nargs="+",
        help="instead of the sweep files and the CSV: text files of report's outputs and of "
        "sigma_c rows (the critical command's printed lines or the CSV's), read together; "
        "their locks and rates as report made them (--tail, --zero and --critical-solver "
        "are the sweep files')",
    )
    f.add_argument("--critical-solver", help="whose sigma_c (default: each file's descent)")
    f.add_argument("--tail", type=int, default=10)
    f.add_argument("--zero", type=float, default=1e-9)
    f.add_argument("--png", required=True)
    f.set_defaults(func=figure)


def main():
    """The command line: one subcommand per measurement, report or figure."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("critical")
    c.add_argument("--n", type=int, required=True)
    which = c.add_mutually_exclusive_group(required=True)
    which.add_argument("--seeds", type=int, help="seeds 0 .. K-1")
    which.add_argument("--seed-list", help="these seeds (a,b,c) instead")
    c.add_argument("--step", type=float, default=0.0002)
    c.add_argument("--start", type=float, default=0.02)
    c.add_argument("--solver", choices=DESCENT_SOLVERS, default="fire")
    c.add_argument("--csv", required=True)
    c.add_argument("--preparations", help="store of the arrested states (a folder)")
    c.set_defaults(func=critical)
    for name, func in (("locking", locking), ("creep", creep)):
        s = sub.add_parser(name)
        s.add_argument("--n", type=int, required=True)
        s.add_argument("--critical", required=True, help="the critical command's CSV")
        s.add_argument("--critical-solver", help="whose sigma_c and descent (default: --solver's)")
        s.add_argument(
            "--critical-start", type=float, help="the descent's start, where the CSV has several"
        )
        s.add_argument("--seeds", type=int, default=1000, help="the first K seeds of the CSV")
        s.add_argument("--seed-list", help="these seeds of the CSV (a,b,c) instead")
        s.add_argument("--solver", choices=DESCENT_SOLVERS, default="quasistatic")
        s.add_argument("--chunk", type=int, default=5)
        s.add_argument("--out", required=True)
        s.add_argument("--preparations", help="store of the seeds' descents (a folder)")
        s.add_argument("--quiet", action="store_true")
        s.add_argument(
            "--max-steps",
            type=int,
            default=Homogeneous.max_steps,
            help="FIRE steps allowed per relaxation (default: the scene's, %(default)s)",
        )
        s.set_defaults(func=func)
    lk = sub.choices["locking"]
    lk.add_argument("--deltas", default="0.01,0.02,0.03")
    lk.add_argument("--below", default="1,2,4,8", help="fine steps below sigma_c")
    lk.add_argument("--cycles", type=int, default=100)
    cr = sub.choices["creep"]
    cr.add_argument("--points", default="0.45:0.1,0.65:0.06,0.9:0.15")
    cr.add_argument("--cycles", type=int, default=40)
    cr.add_argument("--transient", type=int, default=10)
    tm = sub.add_parser("time")
    tm.add_argument("--n", type=int, required=True)
    tm.add_argument("--sigma", type=float, default=0.004)
    tm.add_argument("--delta", type=float, default=0.02)
    tm.add_argument("--cycles", type=int, default=3)
    tm.add_argument("--solvers", default="fire,slow-shift")
    tm.set_defaults(func=timing)
    r = sub.add_parser("report")
    r.add_argument("files", nargs="+")
    r.add_argument("--tail", type=int, default=10)
    r.add_argument("--zero", type=float, default=1e-9)
    r.add_argument("--critical", help="the critical CSV (k and sigma / sigma_c per point)")
    r.add_argument("--critical-solver", help="whose sigma_c (default: each file's descent)")
    r.add_argument("--window", type=int, default=20, help="cycles per window of the histories")
    r.set_defaults(func=report)
    sv = sub.add_parser("survival")
    sv.add_argument("files", nargs="+", help="locking sweeps")
    sv.add_argument("--critical", required=True, help="the critical command's CSV")
    sv.add_argument("--critical-solver", help="whose sigma_c (default: each file's descent)")
    sv.add_argument("--step", type=float, default=0.0002, help="the fine step of k")
    sv.add_argument("--bands", default="0,1,3,100", help="edges in units of the seed spread")
    sv.add_argument("--tail", type=int, default=10)
    sv.add_argument("--zero", type=float, default=1e-9)
    sv.set_defaults(func=survival)
    st = sub.add_parser("starts")
    st.add_argument("--critical", required=True, help="the critical CSV")
    st.set_defaults(func=starts)
    _figure_parser(sub)
    a = p.parse_args()
    if getattr(a, "window", 1) < 1:
        p.error(f"--window: a window of at least 1 cycle, not {a.window}")
    a.func(a)


if __name__ == "__main__":
    main()
