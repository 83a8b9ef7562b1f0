"""Checkpointed runs and sweeps: one host loop over compiled chunks, one HDF5 file per run.

Written once against the scene interface (:mod:`jaxcreep.scene`). A run is a
batch of P points, each a (parameters, seed) pair: every point is prepared
from its seed's packing, loaded (:meth:`Scene.load`) and cycled, all P as one
vmapped, sharded batch (:mod:`jaxcreep.batch`). A single run is one point,
stored without the point axis. The only host work between chunks is
progress, the atomic checkpoint, and neighbor-list reallocation (after which
the chunk is rerun from its start, which changes nothing but the capacity).

Each point carries its own status: in a sweep a point that flows or fails
stops (its state is kept) and the others go on; a single run stops at its
failure, writes everything done before it and raises. Started again with the
same arguments, a run resumes from its last checkpoint; a file from other
parameters is refused, never overwritten.

File layout (P points; a single run drops the P axis): root attributes (the
scene's structure, every parameter, the setup, the run's settings,
``completed_cycles``); ``cycles/<record field>`` (P, C + 1, ...);
``points/<parameter>``, ``points/seed``, ``points/status``,
``points/failed_cycle``, ``points/failed_increment`` (sweeps);
``state/<field>``, ``packing/<field>`` and ``state/positions`` (the last
checkpoint); ``summary/<name>`` (the scene's observables);
``seeds/<name>`` (per-seed measurements); ``neighbors/*`` (the list layout).
"""

from __future__ import annotations

import dataclasses
import hashlib
import time
import warnings
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _checks, batch, disks, io, native, overdamped, slow_shift
from .status import STATUS_CODES, SimulationError

SOLVERS = ("fire", "overdamped", "slow-shift")


class Grid(NamedTuple):
    """The points of a run: parameter values and seeds, one entry each (shape (P,)).

    Attributes:
      params: ``{name: values (P,)}`` for the parameters that vary by point.
      seed: the seed of each point's packing, shape (P,) int.
    """

    params: dict
    seed: np.ndarray


def solver_name(dynamics) -> str:
    """The ``--solver`` name of a run's solver settings (None: quasistatic FIRE)."""
    if dynamics is None:
        return "fire"
    return "overdamped" if isinstance(dynamics, overdamped.Dynamics) else "slow-shift"


def dynamics_for(
    solver: str,
    scene,
    eta=None,
    dt=None,
    period=None,
    hold=None,
    shift_step=None,
    hold_shift_step=None,
):
    """The settings of a solver: None for ``"fire"`` (quasistatic FIRE), a validated
    :class:`jaxcreep.overdamped.Dynamics` for ``"overdamped"``, a
    :class:`jaxcreep.slow_shift.SlowShift` for ``"slow-shift"``. Unset values take
    the defaults.

    Raises:
      ValueError: an unknown solver, one the scene does not offer, or a bad value.
    """
    _checks.choice("solver", solver, SOLVERS)
    if solver not in scene.solvers:
        raise ValueError(
            f"solver must be one of {', '.join(scene.solvers)} in the {scene.name} scene; got "
            f"{solver!r} (the slow-shift solver needs a Lees-Edwards shift)"
        )
    if solver == "fire":
        return None
    if solver == "slow-shift":
        given = dict(shift_step=shift_step, eta=eta, period=period)
        return slow_shift.make_slow_shift(**{k: v for k, v in given.items() if v is not None})
    given = dict(eta=eta, dt=dt, period=period, hold=hold)
    values = {k: v for k, v in given.items() if v is not None and k in scene.dynamics_fields}
    if hold_shift_step is not None:
        if "slow-shift" not in scene.solvers:
            raise ValueError(
                f"hold_shift_step needs a Lees-Edwards shift: the {scene.name} scene has none"
            )
        values["hold_shift_step"] = hold_shift_step
    return overdamped.make_dynamics(**values)


def run_attrs(scene, params, dynamics, setup, **extra) -> dict:
    """Root attributes of a run file: the scene, every traced parameter and static setting.

    Args:
      scene: the scene (its structure becomes attributes).
      params: the Params shared by every point (varying ones are left out by the caller).
      dynamics: the solver's settings (:func:`dynamics_for`), None for FIRE.
      setup: the scene's Setup.
      **extra: the run's settings (seed, cycles, chunk, ...).
    """
    attrs = dict(scene=scene.name, solver=solver_name(dynamics))
    attrs["dtype"] = str(jnp.result_type(params[0]))
    attrs.update({k: float(v) for k, v in params._asdict().items()})
    if isinstance(dynamics, slow_shift.SlowShift):
        attrs.update({k: float(v) for k, v in dynamics._asdict().items() if v is not None})
    elif dynamics is not None:
        attrs.update({k: float(getattr(dynamics, k)) for k in scene.dynamics_fields})
        if dynamics.hold_shift_step is not None:
            attrs["hold_shift_step"] = float(dynamics.hold_shift_step)
        # The cycle takes an even number of Euler steps: the period actually run.
        attrs["period_used"] = float(overdamped.cycle_steps(dynamics)) * float(dynamics.dt)
    attrs.update(scene.attrs())
    for k, v in dataclasses.asdict(setup).items():
        attrs[k] = v if isinstance(v, (bool, int, float, str)) else str(v)
    attrs.update(extra)
    return attrs


def _stack(trees):
    return jax.tree.map(lambda *a: jnp.stack(a), *trees)


def _take(tree, i):
    return jax.tree.map(lambda a: a[i], tree)


def shared_layout(scene, template: disks.Neighbors, packing) -> tuple[int, int | None]:
    """Pair and cell capacity from the geometry alone (N, area, cutoff), not from a packing.

    So that every grid of the same N and box compiles to the same program: the
    pair capacity is ``capacity_multiplier`` x 0.9 x the number of pairs within
    the listing distance (:func:`jaxcreep.disks.listing_area`) of N uniformly
    placed disks over the area they fill (allocated lists hold 0.85 of it);
    the cell capacity is the mean count per cell plus 3 standard deviations
    plus 2. An overflow grows both and reruns.
    """
    n, area = scene.n, scene.occupied_area(packing)
    pairs = 0.5 * n * (n - 1) * disks.listing_area(template, scene.cutoff) / area
    occupancy = int(np.ceil(scene.capacity_multiplier * 0.9 * pairs / 64.0)) * 64
    occupancy = min(occupancy, n * (n - 1) // 2)
    size = template.nbrs.cell_size
    if template.nbrs.cell_list_capacity is None:
        return occupancy, None
    mean = (
        n
        * float(np.prod(np.broadcast_to(np.asarray(size), (2,))))
        * float(np.prod(np.asarray(packing.lengths)) / area)
    )
    return occupancy, int(np.ceil(mean + 3.0 * np.sqrt(mean) + 2.0))


def _layout_nb(template: disks.Neighbors, layout, reach) -> disks.Neighbors:
    """The template's list in the shared layout for every point, with each point's own reach."""
    nb = disks.with_layout(template, *layout)
    nb = jax.tree.map(lambda a: jnp.broadcast_to(a, (reach.shape[0], *a.shape)), nb)
    return nb._replace(reach=reach)


def _grow_layout(layout) -> tuple[int, int | None]:
    occ, cap = layout
    return 2 * occ, None if cap is None else cap + max(2, cap // 2)


def _grid_key(grid: Grid) -> str:
    """A digest of every point (parameters and seeds), for the compatibility check."""
    arrays = [np.asarray(grid.params[k], np.float64) for k in sorted(grid.params)]
    arrays.append(np.asarray(grid.seed, np.int64))
    return hashlib.sha1(b"".join(a.tobytes() for a in arrays)).hexdigest()[:16]


def execute(
    scene,
    out,
    grid: Grid,
    base: dict,
    setup,
    cycles: int,
    chunk: int,
    transient: int,
    dynamics=None,
    progress: bool = True,
    single: bool = False,
    extra_attrs: dict | None = None,
    allow_kernel_change: bool = False,
) -> dict:
    """Run (or resume) the points of ``grid`` into one HDF5 file: the one driver.

    The file is locked for the length of the run (:func:`jaxcreep.io.exclusive`):
    a second run on it is refused. The kernels that ran (``"native"``: the
    compiled engine; ``"xla"``: the XLA path) are a file attribute; a resume on
    the other kernels would not repeat the uninterrupted run bit for bit and is
    refused unless ``allow_kernel_change`` (recorded in ``kernel_changes``).

    Args:
      scene: the scene.
      out: HDF5 path.
      grid: the points (parameters varying by point, seeds).
      base: the other Params values, shared by every point.
      setup: the scene's Setup.
      cycles, chunk: breathing cycles, and cycles per checkpoint.
      transient: cycles left out of the summary.
      dynamics: the solver's settings (:func:`dynamics_for`), None for quasistatic FIRE.
      progress: show a tqdm bar.
      single: one point stored without the point axis; a failure raises.
      extra_attrs: more root attributes (checked on resume like the rest).
      allow_kernel_change: resume a file written with the other kernels.

    Returns:
      ``dict(path, grid, completed_cycles, transient, cycles, status,
      failed_cycle, failed_increment, summary, seeds)``: records (P, C + 1, ...),
      per-point status, the scene's summary, the per-seed measurements (single
      runs without the point axis).

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      FileProblem: the file is damaged, locked, unreadable or of another format.
      WriteFailed: a checkpoint could not be written (the last one is intact).
      SimulationError: a single run's numerical failure (after writing everything
        done before it), or a neighbor list that keeps overflowing.
    """
    cycles = _checks.integer("cycles", cycles, lo=1)
    chunk = _checks.integer("chunk", chunk, lo=1)
    transient = _checks.integer("transient", transient, lo=0, hi=cycles - 1)
    points = len(grid.seed)
    params = [
        scene.make_params(**base, **{k: v[i] for k, v in grid.params.items()})
        for i in range(points)
    ]
    for p in params:
        scene.validate(p, setup)
    common = params[0]
    attrs = run_attrs(
        scene,
        common,
        dynamics,
        setup,
        cycles=cycles,
        chunk=chunk,
        transient=transient,
        **(extra_attrs or {}),
    )
    if single:
        attrs.update(kind="run", seed=int(grid.seed[0]))
    else:
        for k in grid.params:
            attrs.pop(k)
            attrs[f"{k}_values"] = ",".join(repr(float(v)) for v in dict.fromkeys(grid.params[k]))
        seeds = ",".join(str(int(k)) for k in dict.fromkeys(grid.seed))
        attrs.update(kind="sweep", points=points, seed_values=seeds, grid_key=_grid_key(grid))
    attrs["kernel"] = "native" if native.available(jnp.result_type(common[0]), "int32") else "xla"
    if attrs["kernel"] == "native":
        attrs["kernel_sources"] = native.sources_digest()
    out = Path(out)
    with io.exclusive(out, jax.process_index() == 0):
        return _execute(
            scene,
            out,
            grid,
            params,
            setup,
            cycles,
            chunk,
            transient,
            dynamics,
            progress,
            single,
            attrs,
            allow_kernel_change,
        )


def _execute(
    scene,
    out,
    grid,
    params,
    setup,
    cycles,
    chunk,
    transient,
    dynamics,
    progress,
    single,
    attrs,
    allow_kernel_change,
):
    """:func:`execute` once the file is locked."""
    points = len(grid.seed)
    mesh = batch.make_mesh(points)
    size = batch.padded(points, mesh)
    pad = np.concatenate([np.arange(points), np.zeros(size - points, np.int64)])
    params_b = _stack(params)
    params_d = batch.shard(_take(params_b, pad), mesh)
    dyn_d = None
    if dynamics is not None:
        dyn_d = batch.shard(jax.tree.map(lambda a: np.full(size, np.asarray(a)), dynamics), mesh)
    writer = jax.process_index() == 0
    seeds = list(dict.fromkeys(int(k) for k in grid.seed))

    required = [f"state/{k}" for k in scene.State._fields]
    required += [f"packing/{k}" for k in scene.Packing._fields]
    required += [f"cycles/{k}" for k in _kept(scene, single)] + [f"points/{k}" for k in _BOOK]
    required += ["neighbors/max_occupancy", "neighbors/cell_capacity"]
    ignore = ("kernel", "kernel_sources", "kernel_changes", "cycles", "cycles_changes")
    ignore += ("transient",)
    resumed = io.resume(out, attrs, required, ignore=ignore)
    if resumed is not None:
        file_attrs, data = resumed
        done = int(file_attrs["completed_cycles"])
        attrs = _kernel_checked(out, attrs, file_attrs, done, allow_kernel_change)
        attrs = _cycles_checked(out, attrs, file_attrs, done)
        lift = (lambda a: np.asarray(a)[None]) if single else np.asarray
        state = scene.State(*(jnp.asarray(lift(data[f"state/{k}"])) for k in scene.State._fields))
        packing = scene.Packing(
            *(jnp.asarray(lift(data[f"packing/{k}"])) for k in scene.Packing._fields)
        )
        template = scene.allocate(_take(state, 0), _take(packing, 0), params_b)
        cell = int(data["neighbors/cell_capacity"])
        layout = (int(data["neighbors/max_occupancy"]), None if cell < 0 else cell)
        rows = {k: _resized(lift(data[f"cycles/{k}"]), cycles) for k in _kept(scene, single)}
        book = {k: lift(data[f"points/{k}"]).copy() for k in _BOOK}
        seed_data = {k[6:]: np.atleast_1d(v) for k, v in data.items() if k.startswith("seeds/")}
        seed_data.pop("seed", None)
    else:
        done = 0
        prepared = {}
        for k in seeds:
            first = int(np.flatnonzero(grid.seed == k)[0])
            prepared[k] = scene.prepare(k, params[first], setup)
        seed_data = {
            name: np.array([prepared[k].seed_data[name] for k in seeds])
            for name in prepared[seeds[0]].seed_data
        }
        p0 = prepared[seeds[0]]
        template = scene.allocate(p0.state, p0.packing, params_b)
        layout = shared_layout(scene, template, p0.packing)
        state = _stack([prepared[int(k)].state for k in grid.seed])
        packing = _stack([prepared[int(k)].packing for k in grid.seed])
        rows = book = None

    packing_d = batch.shard(_take(packing, pad), mesh)
    reach = scene.neighbor_reach(_take(packing, pad))  # each point lists with its radii
    state_d = batch.shard(_take(state, pad), mesh)

    def on_layout(fn, status_of, layout, where):
        """``fn(nb)`` on the shared layout, grown and rerun while any point overflows."""

        def attempt(layout):
            result = fn(batch.shard(_layout_nb(template, layout, reach), mesh))
            codes = batch.host(status_of(result))
            return np.bitwise_or.reduce(codes), (result, codes)

        _, (result, codes), layout = disks.with_reallocation(
            attempt, _grow_layout, layout, f"{'' if single else 'sweep '}{where}"
        )
        return result, codes, layout

    saved = [done] if resumed is not None else []

    def save(state_h, layout, done, failure=""):
        if not writer:
            return
        per_point, shared = scene.summarize(rows, done, transient, packing, params_b, setup)
        data = {f"cycles/{k}": v for k, v in rows.items()}
        data.update({f"points/{k}": v for k, v in book.items()})
        data.update({f"state/{k}": getattr(state_h, k)[:points] for k in scene.State._fields})
        data["state/positions"] = np.asarray(
            jax.vmap(scene.positions)(_take(state_h, np.arange(points)), packing)
        )
        data.update({f"packing/{k}": np.asarray(v) for k, v in packing._asdict().items()})
        data.update({f"summary/{k}": v for k, v in per_point.items()})
        per_seed = {f"seeds/{k}": v for k, v in seed_data.items()}
        if single:
            data = {k: v[0] for k, v in {**data, **per_seed}.items()}
        else:
            data.update({f"points/{k}": np.asarray(v) for k, v in grid.params.items()})
            data["points/seed"] = np.asarray(grid.seed)
            data.update(per_seed, **{"seeds/seed": np.asarray(seeds)})
        data.update({f"summary/{k}": v for k, v in shared.items()})
        data["neighbors/max_occupancy"] = np.asarray(layout[0])
        data["neighbors/cell_capacity"] = np.asarray(-1 if layout[1] is None else layout[1])
        status = int(book["status"][0]) if single else 0
        a = dict(attrs, completed_cycles=int(done), status_codes=STATUS_CODES)
        if single:
            a.update(failure=failure, failure_status=status)
        try:
            io.write_atomic(out, a, data)
        except OSError as e:
            last = f"{saved[0]} cycles done" if saved else "none written yet"
            raise io.WriteFailed(
                f"could not write the checkpoint {str(out)!r} ({e}); the file on disk is the last "
                f"good checkpoint ({last}): fix the cause (disk space, permissions) and run the "
                "same command again to resume"
            ) from e
        saved[:] = [done]

    if resumed is not None and any(file_attrs[k] != attrs[k] for k in ("cycles", "transient")):
        save(state, layout, done)  # the new settings (and the summary's new transient) on disk
    if rows is None:
        (loaded, rec0), codes, layout = on_layout(
            lambda nb: batch.load(scene, state_d, nb, packing_d, params_d, mesh),
            lambda result: result[0].status,
            layout,
            "loading",
        )
        state_h, rec0, failed = batch.host((loaded.x, rec0, loaded.failed_stage))
        state_d = loaded.x  # already sharded on the mesh; state_h is the host copy to save
        rows = {}
        for k in _kept(scene, single):
            v = np.asarray(getattr(rec0, k))[:points]
            floating = np.issubdtype(v.dtype, np.floating)
            rows[k] = np.full(
                (points, cycles + 1, *v.shape[1:]),
                np.nan if floating else -1,
                v.dtype if floating else np.int64,
            )
            rows[k][:, 0] = v
        status = codes[:points].astype(np.int64)
        book = dict(
            status=status,
            failed_cycle=np.where(status != 0, 0, -1),
            failed_increment=np.where(status != 0, failed[:points], -1).astype(np.int64),
        )
        failure = scene.load_where(params[0], int(failed[0])) if single and status[0] else ""
        save(state_h, layout, 0, failure)
        if failure:
            raise SimulationError(int(status[0]), failure)

    if isinstance(dynamics, overdamped.Dynamics):
        state_h = batch.host(state_d)
        for i in np.flatnonzero(book["status"] == 0):
            st, pk = _take(state_h, int(i)), _take(packing, int(i))
            nb = scene.allocate(st, pk, params[i])
            overdamped.check_time_step(dynamics.dt, scene.euler_bound(st, nb, pk, params[i]))

    bar = None
    if progress and writer:
        from tqdm.auto import tqdm

        bar = tqdm(total=cycles, initial=done, unit="cycle", desc=f"{scene.name} x{points}")
    t_start, done_before = time.perf_counter(), done  # the rate of this process's cycles
    try:
        while done < cycles:
            active = min(chunk, cycles - done)
            status_d = batch.shard(book["status"][pad].astype(np.int32), mesh)
            active_d = batch.shard(np.full(size, active, np.int32), mesh)
            (st, _, _, recs), _, layout = on_layout(
                lambda nb, state_d=state_d, status_d=status_d, active_d=active_d: batch.run(
                    scene,
                    state_d,
                    nb,
                    packing_d,
                    params_d,
                    dyn_d,
                    status_d,
                    active_d,
                    chunk,
                    mesh,
                ),
                lambda result: result[2],
                layout,
                f"cycles {done + 1}-{done + active}",
            )
            state_h, recs = batch.host((st, recs))
            state_d = st  # already sharded on the mesh; state_h is the host copy to save
            codes = np.asarray(recs.status)[:points, :active]
            last = active
            for p in range(points):
                bad = np.flatnonzero(codes[p])
                if book["status"][p] == 0 and bad.size:
                    book["status"][p] = int(codes[p, bad[0]])
                    book["failed_cycle"][p] = done + 1 + int(bad[0])
                    book["failed_increment"][p] = int(recs.failed_increment[p, bad[0]])
                    if single:
                        last = int(bad[0]) + 1
            sl = slice(done + 1, done + last + 1)
            for k in rows:
                rows[k][:, sl] = np.asarray(getattr(recs, k))[:points, :last]
            done += last
            failure = ""
            if single and book["status"][0]:
                failure = f"cycle {done}, increment {int(book['failed_increment'][0])}"
            save(state_h, layout, done, failure)
            if failure:
                raise SimulationError(int(book["status"][0]), failure)
            if bar is not None:
                bar.update(last)
                failed = int(np.count_nonzero(book["status"]))
                bar.set_postfix_str(
                    (f"failed {failed}/{points}, " if not single else "")
                    + f"{(time.perf_counter() - t_start) / (done - done_before):.1f} s/cycle"
                )
    finally:
        if bar is not None:
            bar.close()
    per_point, shared = scene.summarize(rows, done, transient, packing, params_b, setup)
    result = dict(
        cycles=rows,
        status=book["status"],
        failed_cycle=book["failed_cycle"],
        failed_increment=book["failed_increment"],
        summary={**per_point},
    )
    if single:
        result = jax.tree.map(lambda v: v[0], result)
    result["summary"].update(shared)
    seed_data = {k: v[0] for k, v in seed_data.items()} if single else seed_data
    result.update(
        path=str(out), grid=grid, completed_cycles=done, transient=transient, seeds=seed_data
    )
    return result


def _kernel_checked(out, attrs, file_attrs, done, allow: bool) -> dict:
    """The run's attributes after checking that a resume runs on the kernels that wrote the
    file (or recording the change where allowed). Compiled kernels built from other sources
    (another jaxcreep) go on with a warning, the change recorded.

    Raises:
      ValueError: for a change of kernels without ``allow``.
    """
    old, new = file_attrs.get("kernel"), attrs["kernel"]
    changes = file_attrs.get("kernel_changes", "")
    was, now = file_attrs.get("kernel_sources", "unrecorded"), attrs.get("kernel_sources")
    if old == new == "native" and was != now:
        warnings.warn(
            f"jaxcreep: {str(out)!r} was run with other compiled kernels (sources {was}) than "
            f"this jaxcreep's ({now}); the resume goes on with these: it repeats the "
            "uninterrupted run to round-off, not bit for bit (recorded in kernel_changes)",
            stacklevel=4,
        )
        changes = f"{changes}cycle {done}: native sources {was} -> {now}; "
    if old != new:
        if not allow:
            raise ValueError(
                f"{str(out)!r} was run with the {old} kernels and this process runs the {new} "
                "ones (JAXCREEP_NATIVE, a C++ compiler, the backend): a resume would not repeat "
                "the uninterrupted run bit for bit; pass --allow-kernel-change "
                "(allow_kernel_change=True) to go on anyway"
            )
        changes = f"{changes}cycle {done}: {old} -> {new}; "
    return dict(attrs, kernel_changes=changes) if changes else attrs


def _cycles_checked(out, attrs, file_attrs, done) -> dict:
    """The run's attributes after checking a change of ``cycles`` on resume: a file is
    extended to more cycles (or an unfinished one ended sooner), never cut below the
    cycles it has completed; the change is recorded in ``cycles_changes``. (``transient``
    may change too: it only selects the cycles of the summary.)

    Raises:
      ValueError: for ``cycles`` below the file's completed cycles.
    """
    old, new = int(file_attrs["cycles"]), int(attrs["cycles"])
    changes = file_attrs.get("cycles_changes", "")
    if new < done:
        raise ValueError(
            f"cycles must be at least {done}: {str(out)!r} has completed {done} of its {old} "
            f"cycles (asked {new}); ask {old} to resume it or more to extend it"
        )
    if new != old:
        changes = f"{changes}cycle {done}: {old} -> {new}; "
    return dict(attrs, cycles_changes=changes) if changes else attrs


def _resized(a: np.ndarray, cycles: int) -> np.ndarray:
    """A per-cycle record ``(points, C + 1, ...)`` of a file, copied to ``cycles + 1`` rows:
    rows past the file's end are NaN (integers -1), as in a new run."""
    out = np.full((a.shape[0], cycles + 1, *a.shape[2:]), np.nan if a.dtype.kind == "f" else -1)
    out = out.astype(a.dtype)
    keep = min(a.shape[1], cycles + 1)
    out[:, :keep] = a[:, :keep]
    return out


#: Per-point bookkeeping datasets (``points/<name>``).
_BOOK = ("status", "failed_cycle", "failed_increment")


def _kept(scene, single: bool) -> tuple:
    """The Record fields a run keeps per cycle: all for a single run, the scene's choice for
    a sweep."""
    return scene.Record._fields if single else scene.sweep_records


def run(
    scene,
    out,
    seed: int = 0,
    cycles: int = 10,
    chunk: int = 5,
    transient: int = 0,
    setup=None,
    solver: str | None = None,
    eta=None,
    dt=None,
    period=None,
    hold=None,
    shift_step=None,
    hold_shift_step=None,
    progress: bool = True,
    allow_kernel_change: bool = False,
    **param_values,
) -> dict:
    """Prepare (or resume), load, cycle and checkpoint one run of ``scene`` into ``out``.

    The file is rewritten atomically after the loading and after every chunk
    of ``chunk`` cycles. Started again with the same arguments, the run resumes
    from the last checkpoint; a file from other parameters raises.

    Args:
      scene: the scene (its structure: n, increments, ...).
      out: HDF5 path.
      seed: seed of the packing.
      cycles, chunk: breathing cycles, and cycles per compiled chunk (the
        checkpoint interval).
      transient: cycles left out of the summary.
      setup: the scene's Setup (default: its defaults).
      solver: None (the scene's ``default_solver``: ``"slow-shift"`` in the homogeneous
        scene, ``"fire"`` in the layered one), ``"fire"`` (quasistatic: 2 increments FIRE
        relaxations per cycle),
        ``"overdamped"`` (the paper's dynamics, explicit Euler; ``eta``, ``dt``,
        ``period``, ``hold``, ``hold_shift_step`` as
        :func:`jaxcreep.overdamped.make_dynamics`, dt checked
        against the Euler bound 2/lambda_max before cycling) or ``"slow-shift"`` (the
        paper's shift dynamics with the disks relaxed adiabatically, the homogeneous scene
        only; ``shift_step``, ``eta``, ``period`` as
        :func:`jaxcreep.slow_shift.make_slow_shift`).
      progress: show a tqdm bar.
      allow_kernel_change: resume a file written with the other kernels (native or XLA).
      **param_values: the scene's Params (the rest take its DEFAULTS).

    Returns:
      ``dict(path, cycles, status, summary, seeds, ...)`` (see :func:`execute`):
      ``cycles`` the Record fields (C + 1, ...), ``summary`` the scene's observables.

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      SimulationError: a numerical failure, with where it happened.
    """
    seed = _checks.integer("seed", seed, lo=0)
    setup = setup or scene.Setup()
    solver = scene.default_solver if solver is None else solver
    dynamics = dynamics_for(solver, scene, eta, dt, period, hold, shift_step, hold_shift_step)
    grid = Grid({}, np.array([seed]))
    return execute(
        scene,
        out,
        grid,
        param_values,
        setup,
        cycles,
        chunk,
        transient,
        dynamics,
        progress,
        single=True,
        allow_kernel_change=allow_kernel_change,
    )
