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
``points/failed_cycle``, ``points/failed_increment``, ``points/repeat_cycle``,
``points/repeat_period`` (a point found repeating, :class:`RunSettings`
``stop_repeats``: from the end of which cycle, with which period; -1 and 0: never);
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
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _checks, batch, disks, io, native, preparations
from .scene import plain_attrs
from .settings import RunSettings, split
from .status import STATUS_CODES, SimulationError

if TYPE_CHECKING:
    from .scene import Scene


class Starts(NamedTuple):
    """Explicit starting states of a run's points, in place of their seeds' preparations
    (host arrays, leading axis P, one entry per point of the grid, in its order).

    Attributes:
      packing: the scene's Packing of each point (its seed's, for the records' sake).
      state: the scene's State each point is loaded from (e.g. a state along another run).
    """

    packing: Any
    state: Any


def starts_key(starts: Starts) -> str:
    """A digest of the starting states (a file attribute: a resume from other states is
    refused)."""
    h = hashlib.sha1()
    for a in jax.tree.leaves(starts):
        h.update(np.ascontiguousarray(np.asarray(a)).tobytes())
    return h.hexdigest()[:16]


def last_states(scene: Scene, path) -> Starts:
    """The packing and the state of every point at the last checkpoint of a sweep file.

    Raises:
      FileProblem: the file is damaged, unreadable or of another format.
    """
    _, data = io.read(path)
    return Starts(
        io.fields_read("packing", scene.Packing, data),
        io.fields_read("state", scene.State, data),
    )


class Grid(NamedTuple):
    """The points of a run: parameter values and seeds, one entry each (shape (P,)).

    Attributes:
      params: ``{name: values (P,)}`` for the parameters that vary by point.
      seed: the seed of each point's packing, shape (P,) int.
    """

    params: dict
    seed: np.ndarray


def run_attrs(scene, params, solver, setup, **extra) -> dict:
    """Root attributes of a run file: the scene, every traced parameter and static setting.

    Args:
      scene: the scene (its structure becomes attributes).
      params: the Params shared by every point (varying ones are left out by the caller).
      solver: the run's :class:`jaxcreep.solver.Solver` (its name and options become
        attributes, :meth:`~jaxcreep.solver.Solver.attrs`).
      setup: the scene's Setup.
      **extra: the run's settings (seed, cycles, chunk, ...).
    """
    attrs = dict(scene=scene.name, solver=solver.name)
    attrs["dtype"] = str(jnp.result_type(params[0]))
    attrs.update({k: float(v) for k, v in params._asdict().items()})
    attrs.update(solver.attrs(scene))
    attrs.update(scene.attrs())
    attrs.update(plain_attrs(setup))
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
    settings: RunSettings,
    single: bool = False,
    extra_attrs: dict | None = None,
    starts: Starts | None = None,
) -> dict:
    """Run (or resume) the points of ``grid`` into one HDF5 file: the one driver.

    The file is locked for the length of the run (:func:`jaxcreep.io.exclusive`):
    a second run on it is refused. The kernels that ran (``"native"``: the
    compiled engine; ``"xla"``: the XLA path) are a file attribute; a resume on
    the other kernels would not repeat the uninterrupted run bit for bit and is
    refused unless ``settings.allow_kernel_change`` (recorded in ``kernel_changes``).

    The steps: open the file or resume it (:func:`_open`), load every new point
    (:func:`_load`), the chunk loop (:func:`_chunks`), each chunk saved
    (:func:`_save`); the result (:func:`_result`).

    Args:
      scene: the scene.
      out: HDF5 path.
      grid: the points (parameters varying by point, seeds).
      base: the other Params values, shared by every point.
      setup: the scene's Setup.
      settings: the run's settings (cycles, chunk, transient, solver, progress, ...).
      single: one point stored without the point axis; a failure raises.
      extra_attrs: more root attributes (checked on resume like the rest).
      starts: the points' starting states instead of their seeds' preparations
        (:class:`Starts`; its digest, ``starts_key``, a file attribute).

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
    solver = settings.solver_for(scene)
    params = [
        scene.make_params(**base, **{k: v[i] for k, v in grid.params.items()})
        for i in range(len(grid.seed))
    ]
    for p in params:
        scene.validate(p, setup)
    if starts is not None:
        extra_attrs = dict(extra_attrs or {}, starts_key=starts_key(starts))
    attrs = _file_attrs(scene, grid, params[0], solver, setup, settings, single, extra_attrs)
    out = Path(out)
    with io.exclusive(out, jax.process_index() == 0):
        run = _open(scene, out, grid, params, setup, settings, solver, single, attrs, starts)
        if not run.rows:
            _load(run)
        run.solver.check(scene, _held_points(run))
        _chunks(run)
        return _result(run)


def _file_attrs(scene, grid, common, solver, setup, settings, single, extra) -> dict:
    """The root attributes of the run's file: the physics, the settings, the points and the
    kernels."""
    attrs = run_attrs(
        scene,
        common,
        solver,
        setup,
        cycles=settings.cycles,
        chunk=settings.chunk,
        transient=settings.transient,
        **(extra or {}),
    )
    if single:
        attrs.update(kind="run", seed=int(grid.seed[0]))
    else:
        for k in grid.params:
            attrs.pop(k)
            attrs[f"{k}_values"] = ",".join(repr(float(v)) for v in dict.fromkeys(grid.params[k]))
        seeds = ",".join(str(int(k)) for k in dict.fromkeys(grid.seed))
        points = len(grid.seed)
        attrs.update(kind="sweep", points=points, seed_values=seeds, grid_key=_grid_key(grid))
    attrs.update(native.kernel_attrs(jnp.result_type(common[0])))
    return attrs


@dataclasses.dataclass
class _Run:
    """One run while its file is locked: what stays fixed (the scene, the points, the
    device batch) and what each chunk advances (the state, the records, the checkpoint)."""

    scene: Scene
    out: Path
    grid: Grid
    params: list
    setup: Any
    settings: RunSettings
    solver: Any
    single: bool
    attrs: dict
    mesh: Any
    pad: np.ndarray
    params_b: Any
    params_d: Any
    solver_d: Any
    seeds: list
    template: disks.Neighbors
    packing: Any
    packing_d: Any = None
    reach: Any = None
    state: Any = None  # host state (P, ...): what the next checkpoint saves
    state_d: Any = None  # the same on the mesh (padded): what the next chunk starts from
    layout: tuple = ()
    rows: dict = dataclasses.field(default_factory=dict)  # empty until loaded
    book: dict = dataclasses.field(default_factory=dict)
    seed_data: dict = dataclasses.field(default_factory=dict)
    done: int = 0
    saved: list = dataclasses.field(default_factory=list)
    summarized: tuple = ()  # ((done, transient), (per_point, shared)) of the last summary

    @property
    def points(self) -> int:
        return len(self.grid.seed)

    def summary(self) -> tuple:
        """The scene's summary of the records so far, (per_point, shared), computed once
        per completed cycle count and transient."""
        key = (self.done, self.settings.transient)
        if not self.summarized or self.summarized[0] != key:
            value = self.scene.summarize(
                self.rows, self.done, key[1], self.packing, self.params_b, self.setup
            )
            self.summarized = (key, value)
        return self.summarized[1]


def _open(scene, out, grid, params, setup, settings, solver, single, attrs, starts) -> _Run:
    """The run resumed from ``out`` (checked against ``attrs``), or prepared from the seeds
    (or taken from ``starts``), its batch placed on the device mesh."""
    mesh = batch.make_mesh(len(grid.seed))
    size = batch.padded(len(grid.seed), mesh)
    pad = np.concatenate([np.arange(len(grid.seed)), np.zeros(size - len(grid.seed), np.int64)])
    params_b = _stack(params)
    solver_d = batch.shard(jax.tree.map(lambda a: np.full(size, np.asarray(a)), solver), mesh)
    fixed: dict[str, Any] = dict(
        scene=scene,
        out=out,
        grid=grid,
        params=params,
        setup=setup,
        settings=settings,
        solver=solver,
        single=single,
        mesh=mesh,
        pad=pad,
        params_b=params_b,
        params_d=batch.shard(_take(params_b, pad), mesh),
        solver_d=solver_d,
        seeds=list(dict.fromkeys(int(k) for k in grid.seed)),
    )
    run = _resume(fixed, attrs)
    if run is None:
        run = _prepare(fixed, attrs) if starts is None else _started(fixed, attrs, starts)
    run.packing_d = batch.shard(_take(run.packing, pad), mesh)
    run.reach = scene.neighbor_reach(_take(run.packing, pad))  # each point, its own radii
    run.state_d = batch.shard(_take(run.state, pad), mesh)
    return run


def _resume(fixed: dict, attrs: dict) -> _Run | None:
    """The run read back from its file's last checkpoint, or None where there is no file.
    A changed ``cycles`` or ``transient`` is saved at once."""
    scene, single, out = fixed["scene"], fixed["single"], fixed["out"]
    required = io.fields_names("state", scene.State) + io.fields_names("packing", scene.Packing)
    required += [f"cycles/{k}" for k in _kept(scene, single)] + [f"points/{k}" for k in _BOOK]
    required += ["neighbors/max_occupancy", "neighbors/cell_capacity"]
    ignore = ("kernel", "kernel_sources", "kernel_changes", "cycles", "cycles_changes")
    resumed = io.resume(out, attrs, required, ignore=(*ignore, "transient"))
    if resumed is None:
        return None
    file_attrs, data = resumed
    done = int(file_attrs["completed_cycles"])
    allow = fixed["settings"].allow_kernel_change
    attrs = _kernel_checked(out, attrs, file_attrs, done, allow)
    attrs = _cycles_checked(out, attrs, file_attrs, done)
    lift = (lambda a: np.asarray(a)[None]) if single else np.asarray

    def on_device(a):
        return jnp.asarray(lift(a))

    state = io.fields_read("state", scene.State, data, on_device)
    packing = io.fields_read("packing", scene.Packing, data, on_device)
    cell = int(data["neighbors/cell_capacity"])
    seed_data = {k[6:]: np.atleast_1d(v) for k, v in data.items() if k.startswith("seeds/")}
    seed_data.pop("seed", None)
    cycles = fixed["settings"].cycles
    run = _Run(
        **fixed,
        attrs=attrs,
        template=scene.allocate(_take(state, 0), _take(packing, 0), fixed["params_b"]),
        packing=packing,
        state=state,
        layout=(int(data["neighbors/max_occupancy"]), None if cell < 0 else cell),
        rows={k: _resized(lift(data[f"cycles/{k}"]), cycles) for k in _kept(scene, single)},
        book=_book_read(data, lift, len(fixed["grid"].seed)),
        seed_data=seed_data,
        done=done,
        saved=[done],
    )
    if any(file_attrs[k] != attrs[k] for k in ("cycles", "transient")):
        _save(run)  # the new settings (and the summary's new transient) on disk
    return run


def _book_read(data: dict, lift, points: int) -> dict:
    """The per-point book of a file; the repeat entries where it has none (older files)."""
    book = {k: lift(data[f"points/{k}"]).copy() for k in _BOOK}
    for k, v in _never_repeated(points).items():
        key = f"points/{k}"
        book[k] = lift(data[key]).copy() if key in data else v
    return book


def _never_repeated(points: int) -> dict:
    """The repeat entries of ``points`` points that never repeated."""
    return {k: np.full(points, never, np.int64) for k, never in _REPEAT.items()}


def _prepare(fixed: dict, attrs: dict) -> _Run:
    """A new run: every seed's packing prepared once (or read from the run's store of
    preparations), shared by its points; the neighbor layout set from the geometry."""
    scene, grid, params = fixed["scene"], fixed["grid"], fixed["params"]
    prepared, store = {}, fixed["settings"].preparations
    for k in fixed["seeds"]:
        first = int(np.flatnonzero(grid.seed == k)[0])
        prepared[k] = preparations.prepare(scene, k, params[first], fixed["setup"], store)
    p0 = prepared[fixed["seeds"][0]]
    template = scene.allocate(p0.state, p0.packing, fixed["params_b"])
    return _Run(
        **fixed,
        attrs=attrs,
        template=template,
        packing=_stack([prepared[int(k)].packing for k in grid.seed]),
        state=_stack([prepared[int(k)].state for k in grid.seed]),
        layout=shared_layout(scene, template, p0.packing),
        seed_data={
            name: np.array([prepared[k].seed_data[name] for k in fixed["seeds"]])
            for name in p0.seed_data
        },
    )


def _started(fixed: dict, attrs: dict, starts: Starts) -> _Run:
    """A new run from explicit starting states (no preparation, no per-seed data)."""
    scene, points = fixed["scene"], len(fixed["grid"].seed)
    sizes = {np.shape(a)[0] for a in jax.tree.leaves(starts)}
    if sizes != {points}:
        raise ValueError(f"starts must hold one state per point ({points}); got {sorted(sizes)}")
    packing, state = (jax.tree.map(np.asarray, t) for t in starts)
    p0, s0 = _take(packing, 0), _take(state, 0)
    template = scene.allocate(
        jax.tree.map(jnp.asarray, s0), jax.tree.map(jnp.asarray, p0), fixed["params_b"]
    )
    return _Run(
        **fixed,
        attrs=attrs,
        template=template,
        packing=packing,
        state=state,
        layout=shared_layout(scene, template, p0),
    )


def _on_layout(run: _Run, fn, status_of, where: str):
    """``fn(nb)`` on the run's shared neighbor layout, grown and rerun while any point
    overflows; the layout kept grown."""

    def attempt(layout):
        result = fn(batch.shard(_layout_nb(run.template, layout, run.reach), run.mesh))
        codes = batch.host(status_of(result))
        return np.bitwise_or.reduce(codes), (result, codes)

    _, (result, codes), run.layout = disks.with_reallocation(
        attempt, _grow_layout, run.layout, f"{'' if run.single else 'sweep '}{where}"
    )
    return result, codes


def _load(run: _Run) -> None:
    """Every point loaded (:meth:`Scene.load`), cycle 0 of its records written and saved.

    Raises:
      SimulationError: a single run whose loading failed (after saving it).
    """
    scene, points, cycles = run.scene, run.points, run.settings.cycles
    (loaded, rec0), codes = _on_layout(
        run,
        lambda nb: batch.load(scene, run.state_d, nb, run.packing_d, run.params_d, run.mesh),
        lambda result: result[0].status,
        "loading",
    )
    run.state, rec0, failed = batch.host((loaded.x, rec0, loaded.failed_stage))
    run.state_d = loaded.x  # already sharded on the mesh
    run.rows = {}
    for k in _kept(scene, run.single):
        v = np.asarray(getattr(rec0, k))[:points]
        floating = np.issubdtype(v.dtype, np.floating)
        shape, fill = (points, cycles + 1, *v.shape[1:]), np.nan if floating else -1
        run.rows[k] = np.full(shape, fill, v.dtype if floating else np.int64)
        run.rows[k][:, 0] = v
    status = codes[:points].astype(np.int64)
    run.book = dict(
        status=status,
        failed_cycle=np.where(status != 0, 0, -1),
        failed_increment=np.where(status != 0, failed[:points], -1).astype(np.int64),
        **_never_repeated(points),
    )
    failure = ""
    if run.single and status[0]:
        failure = scene.load_where(run.params[0], int(failed[0]))
    _save(run, failure)
    if failure:
        raise SimulationError(int(status[0]), failure)


def _held_points(run: _Run):
    """Each held point's (state, nb, packing, params), made as it is read (for
    :meth:`jaxcreep.solver.Solver.check`)."""
    for i in np.flatnonzero(run.book["status"] == 0):
        # device arrays: the host state of a new run is numpy, and a scene's context may
        # update arrays functionally (jax's .at)
        st = jax.tree.map(jnp.asarray, _take(run.state, int(i)))
        pk = jax.tree.map(jnp.asarray, _take(run.packing, int(i)))
        yield st, run.scene.allocate(st, pk, run.params[i]), pk, run.params[i]


def _chunks(run: _Run) -> None:
    """The chunk loop: each chunk of cycles run as one compiled batch, its failures booked,
    saved; a progress bar where asked."""
    bar = None
    if run.settings.progress and jax.process_index() == 0:
        from tqdm.auto import tqdm

        desc = f"{run.scene.name} x{run.points}"
        bar = tqdm(total=run.settings.cycles, initial=run.done, unit="cycle", desc=desc)
    t_start, done_before = time.perf_counter(), run.done  # the rate of this process's cycles
    try:
        while run.done < run.settings.cycles:
            t_chunk = time.perf_counter()
            last = _chunk(run)
            if bar is not None:
                bar.update(last)
                now = time.perf_counter()
                failed = int(np.count_nonzero(run.book["status"]))
                mean = (now - t_start) / (run.done - done_before)
                head = "" if run.single else f"failed {failed}/{run.points}, "
                bar.set_postfix_str(
                    f"{head}chunk of {last} cycles {now - t_chunk:.1f} s, "
                    f"{mean:.1f} s/cycle over this process"
                )
    finally:
        if bar is not None:
            bar.close()


def _chunk(run: _Run) -> int:
    """One chunk of cycles from the run's state, booked and saved; the cycles it kept.
    Points that repeat (:func:`_repeats`) take no step: their records are copied.

    Raises:
      SimulationError: a single run's failure in it (after saving the cycles before it).
    """
    settings, book = run.settings, run.book
    active = min(settings.chunk, settings.cycles - run.done)
    repeating = (book["repeat_cycle"] >= 0) & (book["repeat_period"] == settings.chunk)
    status_d = batch.shard(book["status"][run.pad].astype(np.int32), run.mesh)
    active_d = batch.shard(np.where(repeating, 0, active)[run.pad].astype(np.int32), run.mesh)
    (st, _, _, recs), _ = _on_layout(
        run,
        lambda nb: batch.run(
            run.scene,
            run.state_d,
            nb,
            run.packing_d,
            run.params_d,
            run.solver_d,
            status_d,
            active_d,
            settings.chunk,
            run.mesh,
        ),
        lambda result: result[2],
        f"cycles {run.done + 1}-{run.done + active}",
    )
    before = run.state
    run.state, recs = batch.host((st, recs))
    run.state_d = st  # already sharded on the mesh
    codes = np.where(repeating[:, None], 0, np.asarray(recs.status)[: run.points, :active])
    last = active
    for p in range(run.points):
        bad = np.flatnonzero(codes[p])
        if book["status"][p] == 0 and bad.size:
            book["status"][p] = int(codes[p, bad[0]])
            book["failed_cycle"][p] = run.done + 1 + int(bad[0])
            book["failed_increment"][p] = int(recs.failed_increment[p, bad[0]])
            if run.single:
                last = int(bad[0]) + 1
    sl = slice(run.done + 1, run.done + last + 1)
    for k in run.rows:
        run.rows[k][:, sl] = np.asarray(getattr(recs, k))[: run.points, :last]
    _copy_repeats(run, repeating, last)
    run.done += last
    if settings.stop_repeats and active == settings.chunk:
        _repeats(run, before, ~repeating)
    failure = ""
    if run.single and book["status"][0]:
        failure = f"cycle {run.done}, increment {int(book['failed_increment'][0])}"
    _save(run, failure)
    if failure:
        raise SimulationError(int(book["status"][0]), failure)
    return last


def _copy_repeats(run: _Run, repeating: np.ndarray, count: int) -> None:
    """The records of the next ``count`` cycles of each repeating point, copied from the
    chunk it repeats: cycle t > L (L its ``repeat_cycle``, c its period) has the record of
    cycle L - c + 1 + ((t - L - 1) mod c)."""
    for p in np.flatnonzero(repeating):
        last, period = int(run.book["repeat_cycle"][p]), int(run.book["repeat_period"][p])
        cycles = np.arange(run.done + 1, run.done + count + 1)
        source = last - period + 1 + (cycles - last - 1) % period
        for rows in run.rows.values():
            rows[p, cycles] = rows[p, source]


def _repeats(run: _Run, before, candidates: np.ndarray) -> None:
    """Book the held points among ``candidates`` whose state after the chunk just run is
    the state ``before`` it (:func:`repeated`): they repeat that chunk from now on."""
    points = np.arange(run.points)  # the host states carry the mesh's padding
    before, after = _take(before, points), _take(run.state, points)
    same = repeated(run.scene, before, after, run.packing, run.settings.repeat_tol)
    found = same & candidates & (run.book["status"] == 0)
    run.book["repeat_cycle"][found] = run.done
    run.book["repeat_period"][found] = run.settings.chunk


def repeated(scene: Scene, before, after, packing, tol: float) -> np.ndarray:
    """Which points of a batch are back where they were: every disk's position
    (:meth:`Scene.positions`, length units) within ``tol`` of its position ``before``, the
    other float State fields (lengths, such as the Lees-Edwards shift) within ``tol``, the
    integer ones (wrap and image counts) equal. Shape (P,) bool.

    A periodic state of the quasistatic protocol comes back to round-off (about 1e-14 r_min
    at N = 100, l = 28), not bit for bit: each relaxation stops at its force tolerance.
    """
    positions = jax.vmap(scene.positions)
    gap = np.abs(np.asarray(positions(after, packing)) - np.asarray(positions(before, packing)))
    same = np.all(gap.reshape(gap.shape[0], -1) <= tol, axis=1)
    for name in (k for k in scene.State._fields if k != "s"):  # s: by the positions above
        a, b = np.asarray(getattr(before, name)), np.asarray(getattr(after, name))
        close = (a == b) if np.issubdtype(a.dtype, np.integer) else (np.abs(a - b) <= tol)
        same &= np.all(close.reshape(close.shape[0], -1), axis=1)
    return same


def _checkpoint(run: _Run) -> dict:
    """The datasets of the run's checkpoint (:mod:`jaxcreep.runner`'s file layout)."""
    scene, points, packing = run.scene, run.points, run.packing
    per_point, shared = run.summary()
    data = {f"cycles/{k}": v for k, v in run.rows.items()}
    data.update({f"points/{k}": v for k, v in run.book.items()})
    state = _take(run.state, slice(points))  # the points, not the padding
    data.update(io.fields_datasets("state", state))
    data["state/positions"] = np.asarray(jax.vmap(scene.positions)(state, packing))
    data.update(io.fields_datasets("packing", packing))
    data.update({f"summary/{k}": v for k, v in per_point.items()})
    per_seed = {f"seeds/{k}": v for k, v in run.seed_data.items()}
    if run.single:
        data = {k: v[0] for k, v in {**data, **per_seed}.items()}
    else:
        data.update({f"points/{k}": np.asarray(v) for k, v in run.grid.params.items()})
        data["points/seed"] = np.asarray(run.grid.seed)
        data.update(per_seed, **{"seeds/seed": np.asarray(run.seeds)})
    data.update({f"summary/{k}": v for k, v in shared.items()})
    data["neighbors/max_occupancy"] = np.asarray(run.layout[0])
    cell = run.layout[1]
    data["neighbors/cell_capacity"] = np.asarray(-1 if cell is None else cell)
    return data


def _save(run: _Run, failure: str = "") -> None:
    """The checkpoint written atomically (process 0 only).

    Raises:
      WriteFailed: naming the last good checkpoint on disk.
    """
    if jax.process_index() != 0:
        return
    a = dict(run.attrs, completed_cycles=int(run.done), status_codes=STATUS_CODES)
    if run.single:
        a.update(failure=failure, failure_status=int(run.book["status"][0]))
    try:
        io.write_atomic(run.out, a, _checkpoint(run))
    except OSError as e:
        last = f"{run.saved[0]} cycles done" if run.saved else "none written yet"
        raise io.WriteFailed(
            f"could not write the checkpoint {str(run.out)!r} ({e}); the file on disk is the "
            f"last good checkpoint ({last}): fix the cause (disk space, permissions) and run "
            "the same command again to resume"
        ) from e
    run.saved[:] = [run.done]


def _result(run: _Run) -> dict:
    """What :func:`execute` returns (single runs without the point axis)."""
    per_point, shared = run.summary()
    result = dict(
        cycles=run.rows,
        status=run.book["status"],
        failed_cycle=run.book["failed_cycle"],
        failed_increment=run.book["failed_increment"],
        repeat_cycle=run.book["repeat_cycle"],
        repeat_period=run.book["repeat_period"],
        summary={**per_point},
    )
    seed_data = run.seed_data
    if run.single:
        result = jax.tree.map(lambda v: v[0], result)
        seed_data = {k: v[0] for k, v in seed_data.items()}
    result["summary"].update(shared)
    result.update(
        path=str(run.out),
        grid=run.grid,
        completed_cycles=run.done,
        transient=run.settings.transient,
        seeds=seed_data,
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
            stacklevel=5,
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
#: The book entries of a point found repeating, with their values for one that never did
#: (a file written before them resumes with these).
_REPEAT = dict(repeat_cycle=-1, repeat_period=0)


def _kept(scene, single: bool) -> tuple:
    """The Record fields a run keeps per cycle: all for a single run, the scene's choice for
    a sweep."""
    return scene.Record._fields if single else scene.sweep_records


def run(
    scene,
    out,
    seed: int = 0,
    setup=None,
    settings: RunSettings | None = None,
    **values,
) -> dict:
    """Prepare (or resume), load, cycle and checkpoint one run of ``scene`` into ``out``.

    The file is rewritten atomically after the loading and after every chunk
    of ``settings.chunk`` cycles. Started again with the same arguments, the run
    resumes from the last checkpoint; a file from other parameters raises.

    Args:
      scene: the scene (its structure: n, increments, ...).
      out: HDF5 path.
      seed: seed of the packing.
      setup: the scene's Setup (default: its defaults).
      settings: the run's settings (:class:`jaxcreep.settings.RunSettings`: cycles, chunk,
        transient, solver and its options, progress, allow_kernel_change); default its
        defaults with the scene's default solver.
      **values: the scene's Params (the rest take its DEFAULTS), and any
        :class:`~jaxcreep.settings.RunSettings` field by name (``cycles=12``,
        ``solver="fire"``, ...), which replaces that field of ``settings``.

    Returns:
      ``dict(path, cycles, status, summary, seeds, ...)`` (see :func:`execute`):
      ``cycles`` the Record fields (C + 1, ...), ``summary`` the scene's observables.

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      SimulationError: a numerical failure, with where it happened.
    """
    seed = _checks.integer("seed", seed, lo=0)
    settings, param_values = split(values, settings, scene)
    grid = Grid({}, np.array([seed]))
    return execute(scene, out, grid, param_values, setup or scene.Setup(), settings, single=True)
