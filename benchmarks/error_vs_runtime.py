"""Error against run time for every accuracy knob, on the three observables.

Usage:
  python benchmarks/error_vs_runtime.py run --part homogeneous|overdamped|critical|layered
  python benchmarks/error_vs_runtime.py plot          # CSVs -> docs/error_vs_runtime.png

docs/accuracy.md's figure and table were made with ``JAXCREEP_NATIVE=0`` (every part
on the XLA pair kernel, so that all rows share one kernel; the native kernel
changes the seconds, not the errors beyond round-off).

Each part appends one CSV row per setting to benchmarks/results/error_<part>.csv
and skips settings already there (an interrupted part resumes). The parts are
independent processes; two of them run side by side on a 2-core machine.

Observables (a trajectory is chaotic, so every number is a mean over seeds
and cycles, with its standard error):
- homogeneous: delta eps per cycle at N = 200, sigma = 0.004, Delta = 0.1,
  mean over seeds 0-5 and cycles 3-8 (2 transient); the s.e. is over those
  36 samples. Knobs: force_tol (= stress_tol) 1e-2 .. 1e-10, increments per
  half cycle 5 .. 120, float32 against float64 (at force_tol 3e-5, above the
  float32 floor), and (part overdamped) the paper's dynamics with period
  1e3 .. 1e5 at dt = 0.1, dt 0.025 .. 0.1 at period 1e4, and the feedback
  rate eta 0.3 and 3 (the paper: 0.03) at period 1e4, all without holds (hold = 0); then
  (solver overdamped-hold) the paper's protocol, each extreme held until nothing moves
  (hold at most 1e6, ended at force_tol = stress_tol = 1e-5), at periods 1e4 and 3e4.
- critical: sigma_c by the descending-stress protocol at N = 200, seeds 0-5;
  knobs sigma_step 0.002 .. 0.00025 and force_tol.
- layered: surface advance per cycle (mean x advance of the top fifth of the
  mobile disks) of a 120-disk slope on l_x = 14 (g_x = 0.0008, Delta_0 = 0.1,
  y_0 = 35), seeds 0-5, cycles 1-8 (this small slope creeps for a few cycles
  and then settles into a periodic state, so no cycle is left out); knobs
  force_tol, increments, and the
  overdamped period.

The reference of each observable is its most accurate quasistatic setting
(force_tol 1e-10 and the most increments / the finest stress step); the
error of a setting is |mean - reference mean|, reported beside the combined
standard error (an error below about twice it is not resolved). Because that
statistical floor hides the numerical error of a setting, each row also has
``seed_error``: the median over seeds of the deviation from the reference of
one deterministic number per seed (the first cycle's delta eps or advance
from the common start, or the seed's sigma_c); it shows how a single
trajectory converges until chaos takes over. Seconds are
wall seconds of the setting's work after compilation (relaxation at sigma and
the cycles, all seeds, one process), compile time apart.
"""

import argparse
import csv
import functools
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _results import append_row  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import boxes  # noqa: E402
from jaxcreep.physics import layered as lay  # noqa: E402
from jaxcreep.scenes import homogeneous_measurements as hom_m  # noqa: E402
from jaxcreep.scenes.homogeneous import Homogeneous  # noqa: E402
from jaxcreep.scenes.layered import Layered  # noqa: E402
from jaxcreep.solvers import Overdamped  # noqa: E402

RESULTS = Path(__file__).parent / "results"
FIELDS = (
    "observable solver knob value dtype samples mean se error error_se per_seed seed_error "
    "seconds compile_s note"
).split()
N, SIGMA, DELTA, SEEDS, CYCLES, TRANSIENT = 200, 0.004, 0.1, tuple(range(6)), 8, 2
REF_TOL, REF_INCREMENTS = 1e-10, 120


def _cast(tree, dtype):
    return jax.tree.map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


class Table:
    """One part's CSV: rows by (solver, knob, value, dtype), the reference first."""

    def __init__(self, part):
        RESULTS.mkdir(exist_ok=True)
        self.path = RESULTS / f"error_{part}.csv"
        self.rows = []
        if self.path.exists():
            with self.path.open() as f:
                self.rows = list(csv.DictReader(f))

    def find(self, solver, knob, value, dtype="float64"):
        for r in self.rows:
            key = (r["solver"], r["knob"], float(r["value"]), r["dtype"])
            if key == (solver, knob, float(value), dtype):
                return r
        return None

    def add(self, row):
        self.rows.append({k: row.get(k, "") for k in FIELDS})
        append_row(self.path, FIELDS, self.rows[-1])


def _stats(samples, per_seed, ref=None):
    x = np.asarray(samples, float)
    mean, se = x.mean(), x.std(ddof=1) / np.sqrt(x.size)
    out = dict(
        samples=x.size,
        mean=f"{mean:.6g}",
        se=f"{se:.3g}",
        per_seed=";".join(f"{v:.10g}" for v in per_seed),
    )
    if ref is not None:
        out["error"] = f"{abs(mean - float(ref['mean'])):.3g}"
        out["error_se"] = f"{np.hypot(se, float(ref['se'])):.3g}"
        ref_seed = np.array([float(v) for v in ref["per_seed"].split(";")])
        out["seed_error"] = f"{np.median(np.abs(np.asarray(per_seed) - ref_seed)):.3g}"
    return out


def _measure(table, solver, knob, value, work, dtype="float64", ref=None, note=""):
    """Run ``work() -> (samples, per_seed, seconds, compile_s)`` unless the row exists; add it."""
    row = table.find(solver, knob, value, dtype)
    if row is None:
        samples, per_seed, seconds, compile_s = work()
        row = dict(
            observable=table.path.stem.removeprefix("error_"),
            solver=solver,
            knob=knob,
            value=value,
            dtype=dtype,
            seconds=f"{seconds:.2f}",
            compile_s=f"{compile_s:.2f}",
            note=note() if callable(note) else note,
            **_stats(samples, per_seed, ref),
        )
        table.add(row)
    return row


# ------------------------------------------------------------------------- homogeneous


_PREPARED = {}


def _prepared(seed):
    """Stress-free packing of one seed, relaxed to 1e-10 (shared by every setting)."""
    if seed not in _PREPARED:
        scene = Homogeneous(n=N)
        tight = scene.make_params(force_tol=REF_TOL, stress_tol=REF_TOL)
        _PREPARED[seed] = scene.prepare(seed, tight)[:3]
    return _PREPARED[seed]


def _homogeneous_work(increments=20, tol=1e-8, dtype=jnp.float64, dynamics=None):
    """delta eps samples (cycles after the transient, every seed), the first cycle's delta eps
    of each seed, seconds, compile seconds."""

    def work():
        scene = Homogeneous(n=N, increments=increments)
        samples, first, seconds, compile_s = [], [], 0.0, 0.0
        for seed in SEEDS:
            packing, state, nb = _prepared(seed)
            if dtype != jnp.float64:
                packing, state = _cast(packing, dtype), _cast(state, dtype)
                nb = _cast(nb, dtype)
            params = scene.make_params(
                dtype, sigma=SIGMA, delta=DELTA, force_tol=tol, stress_tol=tol
            )
            solver = jaxcreep.solvers.Fire() if dynamics is None else dynamics
            args = (packing, params, CYCLES)
            t0 = time.perf_counter()
            run = functools.partial(jaxcreep.run_cycles, solver=solver)
            run(scene, state, nb, *args, active=0)[3].strain.block_until_ready()  # compile only
            compile_s += time.perf_counter() - t0
            t0 = time.perf_counter()
            st, nb_s, info, steps, status = jaxcreep.relax_state(scene, state, packing, params, nb)
            if status:
                raise RuntimeError(f"seed {seed}: relaxation at sigma failed ({status})")
            solver.check(scene, [(st, nb_s, packing, params)])
            _, _, status, rec = run(scene, st, nb_s, *args)
            strain = np.asarray(rec.strain)
            seconds += time.perf_counter() - t0
            if int(status):
                raise RuntimeError(f"seed {seed}: cycles failed with status {int(status)}")
            samples += list(np.diff(strain)[TRANSIENT - 1 :])
            first.append(strain[0] - float(boxes.strain(st.shift, st.wraps, packing.lengths)))
            stress.append(np.asarray(rec.stress))
        work.sigma_m = float(np.mean(stress))
        return samples, first, seconds, compile_s

    stress = []
    return work


def part_homogeneous(table):
    ref = _measure(table, "fire", "reference", 0, _homogeneous_work(REF_INCREMENTS, REF_TOL))
    for tol in (1e-2, 1e-3, 1e-4, 1e-6, 1e-8):
        _measure(table, "fire", "force_tol", tol, _homogeneous_work(tol=tol), ref=ref)
    for inc in (5, 10, 20, 40, 80):
        _measure(table, "fire", "increments", inc, _homogeneous_work(inc, REF_TOL), ref=ref)
    for dtype in (jnp.float64, jnp.float32):
        name = jnp.dtype(dtype).name
        work = _homogeneous_work(tol=3e-5, dtype=dtype)
        _measure(table, "fire", "force_tol", 3e-5, work, name, ref)


def part_overdamped(table):
    ref = Table("homogeneous").find("fire", "reference", 0)
    if ref is None:
        sys.exit("run --part homogeneous first (its reference is this part's reference)")

    def note(work, fixed):
        return lambda: f"{fixed}; mean sigma_m at cycle ends {work.sigma_m:.4g}"

    def period_row(period):
        work = _homogeneous_work(dynamics=Overdamped.make(period=period, hold=0.0))
        _measure(table, "overdamped", "period", period, work, ref=ref, note=note(work, "dt=0.1"))

    for period in (1e3, 3e3, 1e4, 3e4):
        period_row(period)
    # Not an accuracy knob of the paper's model (eta = 0.03 is), but the test of why the
    # rate lags: with a faster feedback the stress is held through the cycle.
    for eta in (0.3, 3.0):
        dynamics = Overdamped.make(eta=eta, period=1e4, hold=0.0)
        work = _homogeneous_work(dynamics=dynamics)
        _measure(
            table, "overdamped", "eta", eta, work, ref=ref, note=note(work, "dt=0.1 period=1e4")
        )
    for dt in (0.05, 0.025):
        work = _homogeneous_work(dynamics=Overdamped.make(dt=dt, period=1e4, hold=0.0))
        _measure(table, "overdamped", "dt", dt, work, ref=ref, note=note(work, "period=1e4"))
    # The paper's protocol: each extreme held until nothing moves: every disk slower than
    # 1e-5 and |sigma_m - sigma| < 1e-5 (force_tol = stress_tol = 1e-5; the quasistatic
    # delta eps at 1e-4 and at 1e-6 is within error of the reference). Overdamped motion
    # needs times of order ln(F0 / tol) / rate of the slowest mode, and the feedback's rate
    # eta G vanishes near a plastic instability: at hold = 1e5 seed 1 stops NOT_CONVERGED in
    # its sixth cycle (|sigma_m - sigma| = 1.8e-5 at the bound), so the bound here is 1e6.
    for period in (1e4, 3e4):
        dynamics = Overdamped.make(period=period, hold=1e6)
        work = _homogeneous_work(tol=1e-5, dynamics=dynamics)
        fixed = "dt=0.1 hold=1e6 force_tol=stress_tol=1e-5"
        _measure(table, "overdamped-hold", "period", period, work, ref=ref, note=note(work, fixed))
    period_row(1e5)


# ------------------------------------------------------------------------- critical stress


def _critical_work(step=0.0005, tol=1e-8):
    def work():
        values, seconds = [], 0.0
        scene = Homogeneous(n=N)
        params = scene.make_params(force_tol=tol, stress_tol=tol)
        for seed in SEEDS:
            packing, state, nb = _prepared(seed)
            t0 = time.perf_counter()
            res = hom_m.critical_stress(scene, packing, state, nb, 0.02, step, params)
            seconds += time.perf_counter() - t0
            values.append(res.sigma_c)
        return values, values, seconds, 0.0

    return work


def part_critical(table):
    ref = _measure(table, "fire", "reference", 0, _critical_work(0.000125, REF_TOL))
    for step in (0.002, 0.001, 0.0005, 0.00025):
        _measure(table, "fire", "sigma_step", step, _critical_work(step), ref=ref)
    for tol in (1e-4, 1e-6):
        _measure(table, "fire", "force_tol", tol, _critical_work(tol=tol), ref=ref)


# ------------------------------------------------------------------------- layered

L_N, L_LX, L_SEEDS, L_CYCLES, L_TRANSIENT = 120, 14.0, tuple(range(6)), 8, 0


def _layered_work(increments=20, tol=1e-8, dynamics=None):
    def work():
        scene = Layered(n=L_N, increments=increments)
        params = scene.make_params(gx=0.0008, delta0=0.1, y0=35.0, force_tol=tol)
        samples, first, seconds, compile_s = [], [], 0.0, 0.0
        for seed in L_SEEDS:
            tight = params._replace(force_tol=jnp.asarray(REF_TOL))
            packing, state, nb, _ = scene.prepare(seed, tight, lay.Setup(lx=L_LX, yb=10.0))
            loaded, _ = jaxcreep.load(scene, state, nb, packing, tight)
            state, nb = loaded.x, loaded.aux
            if int(loaded.status):
                raise RuntimeError(f"seed {seed}: the slope flowed while tilting")
            solver = jaxcreep.solvers.Fire() if dynamics is None else dynamics
            run = functools.partial(jaxcreep.run_cycles, solver=solver)
            args = (packing, params, L_CYCLES)
            t0 = time.perf_counter()
            run(scene, state, nb, *args, active=0)[3].x.block_until_ready()
            compile_s += time.perf_counter() - t0
            t0 = time.perf_counter()
            solver.check(scene, [(state, nb, packing, params)])
            _, _, status, rec = run(scene, state, nb, *args)
            x = np.asarray(rec.x)
            seconds += time.perf_counter() - t0
            if int(status):
                raise RuntimeError(f"seed {seed}: cycles failed with status {int(status)}")
            r0 = np.asarray(lay.unwrapped(state, packing))
            mobile = ~np.asarray(packing.frozen)
            top = mobile & (r0[:, 1] > np.percentile(r0[mobile, 1], 80))
            advance = np.diff(np.concatenate([r0[None, :, 0], x]), axis=0)[:, top].mean(axis=1)
            samples += list(advance[L_TRANSIENT:])
            first.append(advance[0])
        return samples, first, seconds, compile_s

    return work


def part_layered(table):
    ref = _measure(table, "fire", "reference", 0, _layered_work(80, REF_TOL))
    for tol in (1e-4, 1e-6, 1e-8):
        _measure(table, "fire", "force_tol", tol, _layered_work(tol=tol), ref=ref)
    for inc in (5, 10, 20, 40):
        _measure(table, "fire", "increments", inc, _layered_work(inc, REF_TOL), ref=ref)
    for period in (1e3, 3e3, 1e4, 3e4):
        work = _layered_work(dynamics=Overdamped.make(period=period))
        _measure(table, "overdamped", "period", period, work, ref=ref, note="dt=0.1")


PARTS = dict(
    homogeneous=part_homogeneous,
    overdamped=part_overdamped,
    critical=part_critical,
    layered=part_layered,
)

# ------------------------------------------------------------------------- figure


def plot(out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    panels = [
        ("homogeneous", "overdamped", r"$\delta\epsilon$ per cycle (N = 200, $\sigma$ = 0.004)"),
        ("critical", None, r"$\sigma_c$ (N = 200)"),
        ("layered", None, "surface advance per cycle (N = 120 slope)"),
    ]
    seed_label = dict(
        homogeneous=r"median over seeds of |first-cycle $\delta\epsilon$ - reference|",
        critical=r"median over seeds of |$\sigma_c$ - reference|",
        layered="median over seeds of |first-cycle advance - reference|",
    )
    markers = dict(force_tol="o", increments="s", sigma_step="^", period="D", dt="v")
    fig, axes = plt.subplots(2, 3, figsize=(16, 9))
    for col, (main, extra, title) in enumerate(panels):
        rows = Table(main).rows + (Table(extra).rows if extra else [])
        ref = next((r for r in rows if r["knob"] == "reference"), None)
        groups = {}
        for r in rows:
            if r["knob"] != "reference":
                groups.setdefault((r["solver"], r["knob"], r["dtype"]), []).append(r)
        for row, key in ((0, "error"), (1, "seed_error")):
            ax = axes[row, col]
            for (solver, knob, dtype), rs in groups.items():
                rs.sort(key=lambda r: float(r["seconds"]))
                t = [float(r["seconds"]) for r in rs]
                e = [max(float(r[key]), 1e-12) for r in rs]
                label = f"{solver}: {knob}" + ("" if dtype == "float64" else f" ({dtype})")
                ax.plot(t, e, marker=markers.get(knob, "x"), label=label)
                for ti, ei, r in zip(t, e, rs, strict=True):
                    ax.annotate(
                        f"{float(r['value']):g}",
                        (ti, ei),
                        fontsize=7,
                        xytext=(3, 3),
                        textcoords="offset points",
                    )
            if row == 0 and ref is not None:
                floor = 2 * np.median([float(r["error_se"]) for g in groups.values() for r in g])
                ax.axhspan(min(ax.get_ylim()[0], floor / 10), floor, color="0.9", zorder=0)
                ax.text(
                    0.02,
                    0.02,
                    f"not resolved: below 2 s.e. = {floor:.2g}\n"
                    f"reference: {ref['mean']} +- {ref['se']}, {float(ref['seconds']):.0f} s",
                    transform=ax.transAxes,
                    fontsize=7,
                    color="0.3",
                )
            ax.set(xscale="log", yscale="log", xlabel="wall seconds (after compile)")
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_ylabel("|mean - reference|" if row == 0 else seed_label[main], fontsize=8)
            if row == 0:
                ax.set_title(title)
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


def main():
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--part", choices=tuple(PARTS), required=True)
    q = sub.add_parser("plot")
    q.add_argument("--out", default=str(Path(__file__).parents[1] / "docs/error_vs_runtime.png"))
    a = p.parse_args()
    if a.cmd == "run":
        PARTS[a.part](Table(a.part))
    else:
        plot(a.out)


if __name__ == "__main__":
    main()
