"""Sweeps: every (sigma, Delta, seed) point of a grid as one vmapped, sharded batch.

A sweep is the homogeneous protocol run for P points at once. Parameters are
traced, so one compiled program serves every grid of the same shape (P, N and
the static config); the batch axis is sharded over all JAX devices with
``jax.sharding`` (and over processes started with ``jax.distributed``), so the
same call runs on one CPU, on a multi-GPU machine or on a cluster.

Each point carries its own status: a point that flows or fails stops (its
state is kept) and the others go on. All points share one neighbor-list
layout; an overflow anywhere grows it and reruns the chunk for all, which
changes nothing but the capacity (each chunk starts from a fresh build).

Within a batch a neighbor rebuild is computed whenever any replica needs one
and taken only by those that do (:func:`jaxcreep.disks.refresh`), so a point's
trajectory does not depend on the other points beyond round-off of vectorised
reductions.

Shapes: P points, K seeds, N disks, C cycles.
"""

from __future__ import annotations

import functools
import itertools
import time
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding
from jax.sharding import PartitionSpec as P

from . import _checks, boxes, disks, io, runner
from .scenes import homogeneous as hom
from .status import STATUS_CODES

#: Name of the vmapped (and sharded) batch axis.
AXIS = "points"


class Grid(NamedTuple):
    """The points of a sweep, one entry each (shape (P,)); seed-major, then Delta, then sigma."""

    sigma: np.ndarray
    delta: np.ndarray
    seed: np.ndarray


def make_grid(sigmas, deltas, seeds) -> Grid:
    """Cartesian product of the stresses, amplitudes and seeds.

    Raises:
      ValueError: for an empty list, a non-finite sigma, Delta outside (-1, 1)
        or a negative seed.
    """
    sigmas = [_checks.finite("sigma", s) for s in sigmas]
    deltas = [_checks.in_range("delta", d, -1.0, 1.0, lo_open=True) for d in deltas]
    seeds = [_checks.integer("seed", k, lo=0) for k in seeds]
    for name, values in (("sigma", sigmas), ("delta", deltas), ("seeds", seeds)):
        if not values:
            raise ValueError(f"{name} must hold at least one value")
    pts = list(itertools.product(seeds, deltas, sigmas))
    return Grid(
        np.array([p[2] for p in pts], np.float64),
        np.array([p[1] for p in pts], np.float64),
        np.array([p[0] for p in pts], np.int64),
    )


def _checked(points: Grid) -> Grid:
    """An explicit grid, validated like :func:`make_grid` (the same lengths, finite sigma,
    Delta in (-1, 1), seeds >= 0)."""
    sigma, delta, seed = (np.atleast_1d(np.asarray(a)) for a in points)
    if not (sigma.shape == delta.shape == seed.shape and sigma.ndim == 1 and sigma.size):
        raise ValueError("points must hold sigma, delta and seed arrays of one common length")
    for s, d, k in zip(sigma, delta, seed, strict=True):
        _checks.finite("sigma", s)
        _checks.in_range("delta", d, -1.0, 1.0, lo_open=True)
        _checks.integer("seed", k, lo=0)
    return Grid(sigma.astype(np.float64), delta.astype(np.float64), seed.astype(np.int64))


def parse_values(text: str, name: str) -> list[float]:
    """Values from ``"a,b,c"`` or ``"start:stop:count"`` (inclusive, like ``np.linspace``).

    Raises:
      ValueError: naming ``name`` and the two accepted forms.
    """
    form = f"{name} must be comma-separated numbers or start:stop:count; got {text!r}"
    try:
        if ":" in text:
            start, stop, count = text.split(":")
            count = _checks.integer(f"{name} count", float(count), lo=1)
            return [float(v) for v in np.linspace(float(start), float(stop), count)]
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as e:
        raise ValueError(f"{form} ({e})") from None


def _stack(trees):
    return jax.tree.map(lambda *a: jnp.stack(a), *trees)


def _take(tree, i):
    return jax.tree.map(lambda a: a[i], tree)


# ----------------------------------------------------------------------------- compiled


def _per_device(fn, mesh):
    """``fn`` vmapped over each device's share of the batch (``shard_map``).

    Every device runs its own loops on its own points; nothing is exchanged
    while they run, so a point's result does not depend on the device count.
    """
    spec = P(AXIS)
    return jax.shard_map(jax.vmap(fn), mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)


@functools.partial(jax.jit, static_argnames=("config", "mesh"))
def relax_batch(state, nb, packing, params, config, mesh):
    """Relax every point at its sigma in the square box (vmapped :func:`relax_at`).

    Args:
      state, nb, packing, params: batched (leading axis P, sharded on ``mesh``);
        nb with any content of the shared layout (rebuilt here).
      config: the scene's static config.
      mesh: one-axis device mesh (axis ``"points"``).

    Returns:
      (state, nb, info, steps, status), each with leading axis P.
    """

    def one(st, nb, pk, pr):
        box = boxes.box_matrix(pk.lengths, st.shift, jnp.ones(2, st.s.dtype))
        nb = disks.rebuild(st.s, nb, box)
        return hom.relax_at(st, nb, pk, pr, jnp.ones((), st.s.dtype), config)

    return _per_device(one, mesh)(state, nb, packing, params)


@functools.partial(jax.jit, static_argnames=("config", "cycles", "mesh"))
def run_batch(state, nb, packing, params, status, active, config, cycles: int, mesh):
    """``cycles`` breathing cycles of every point (vmapped :func:`run_cycles`).

    Args:
      state, nb, packing, params: batched (leading axis P, sharded on ``mesh``).
      status: incoming status per point, shape (P,); a nonzero entry skips it.
      active: traced number of cycles actually run, shape (P,) (all equal).
      config: the scene's static config.
      cycles: compiled cycles per chunk (static).
      mesh: one-axis device mesh.

    Returns:
      (state, nb, status, records) with records of shape (P, cycles, ...).
    """

    def one(st, nb, pk, pr, code, act):
        return hom.run_cycles(st, nb, pk, pr, config, cycles, act, code)

    return _per_device(one, mesh)(state, nb, packing, params, status, active)


# ----------------------------------------------------------------------------- host side


def _mesh():
    # Auto axes: the partitioner propagates the batch sharding through the program.
    return jax.make_mesh((jax.device_count(),), (AXIS,), axis_types=(jax.sharding.AxisType.Auto,))


def _shard(tree, mesh):
    """Place host arrays (leading axis P, divisible by the device count) on the mesh."""
    sharding = NamedSharding(mesh, P(AXIS))

    def put(a):
        a = np.asarray(a)
        return jax.make_array_from_callback(a.shape, sharding, lambda index: a[index])

    return jax.tree.map(put, tree)


def _host(tree):
    """Every process's full copy of (possibly multi-process) global arrays, as numpy."""
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def _shared_layout(template: disks.Neighbors, lengths, config) -> tuple[int, int | None]:
    """Pair and cell capacity from the geometry alone (N, box, cutoff), not from a packing.

    So that every grid of the same N and box compiles to the same program: the
    pair capacity is ``capacity_multiplier`` x 0.9 x the number of pairs within
    the listing distance (:func:`jaxcreep.disks.listing_area`) of N uniformly
    placed disks (allocated lists hold 0.85 of it);
    the cell capacity is the mean count per cell plus 3 standard deviations
    plus 2. An overflow grows both and reruns (:func:`_grow_layout`).
    """
    n, (lx, ly) = config.n, (float(v) for v in lengths)
    pairs = 0.5 * n * (n - 1) * disks.listing_area(template, config.cutoff) / (lx * ly)
    occupancy = int(np.ceil(config.capacity_multiplier * 0.9 * pairs / 64.0)) * 64
    occupancy = min(occupancy, n * (n - 1) // 2)
    size = template.nbrs.cell_size
    if template.nbrs.cell_list_capacity is None:
        return occupancy, None
    mean = n * float(np.prod(np.broadcast_to(np.asarray(size), (2,))))
    return occupancy, int(np.ceil(mean + 3.0 * np.sqrt(mean) + 2.0))


def _grow_layout(layout) -> tuple[int, int | None]:
    occ, cap = layout
    return 2 * occ, None if cap is None else cap + max(2, cap // 2)


def _broadcast_nb(template: disks.Neighbors, layout, reach) -> disks.Neighbors:
    """The template's list in the shared layout for every point, with each point's own reach."""
    nb = disks.with_layout(template, *layout)
    nb = jax.tree.map(lambda a: jnp.broadcast_to(a, (reach.shape[0], *a.shape)), nb)
    return nb._replace(reach=reach)


def _summary(strain, status, done: int, transient: int):
    """Mean strain increase per cycle after ``transient`` cycles, its standard error.

    Points with a nonzero status, or with fewer than two cycles after the
    transient, get NaN (a flowing point has no creep rate).
    """
    deps = np.diff(strain[:, : done + 1], axis=1)[:, transient:]
    n = deps.shape[1]
    mean = np.full(strain.shape[0], np.nan)
    err = np.full(strain.shape[0], np.nan)
    if n >= 1:
        ok = status == 0
        mean[ok] = deps[ok].mean(axis=1)
        if n >= 2:
            err[ok] = deps[ok].std(axis=1, ddof=1) / np.sqrt(n)
    return mean, err


def run(
    out,
    n=500,
    sigma=(0.004, 0.006),
    delta=(0.06,),
    seeds=1,
    cycles=10,
    chunk=5,
    transient=2,
    packing_fraction=disks.PAPER_PACKING_FRACTION,
    critical=False,
    config=None,
    progress=True,
    points: Grid | None = None,
    **param_values,
) -> dict:
    """Run (or resume) a sweep of the homogeneous protocol into one HDF5 file.

    Every (sigma, Delta, seed) point is prepared from its seed's stress-free
    packing, relaxed at its sigma, and cycled; the file is rewritten
    atomically after the preparation and after every chunk of ``chunk``
    cycles, and the same call resumes from the last checkpoint. Only process 0
    writes (all processes read, so the file must be on a shared filesystem).

    Args:
      out: HDF5 path.
      n: disks per point.
      sigma, delta: lists of stresses and amplitudes (every combination).
      seeds: number of seeds (0 .. seeds - 1) or a list of seeds.
      cycles, chunk: breathing cycles, and cycles per checkpoint.
      transient: cycles left out of ``grid/deps``.
      packing_fraction: nominal packing fraction of the random placement.
      critical: also find sigma_c of every seed (``seeds/sigma_c``).
      config: static :class:`HomogeneousConfig` (default: ``n`` and defaults).
      progress: show a tqdm bar (points, cycles, time left).
      points: an explicit :class:`Grid` of (sigma, Delta, seed) points instead of
        the product of ``sigma``, ``delta`` and ``seeds`` (which are then ignored),
        e.g. the perturbed parameters of :func:`jaxcreep.sensitivity.smoothed`.
      **param_values: other :class:`Params` fields (tolerances, dt_max, ...).

    Returns:
      Summary dict: ``grid`` (:class:`Grid`), ``strain`` (P, C + 1), ``deps``
      and ``deps_err`` (P,), ``status`` (P,), ``sigma_c`` (K,) or None, ``path``.

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      SimulationError: if the neighbor list keeps overflowing (points that
        flow or fail are reported in ``grid/status``, never raised).
    """
    n = _checks.integer("n", n, lo=2)
    cycles = _checks.integer("cycles", cycles, lo=1)
    chunk = _checks.integer("chunk", chunk, lo=1)
    transient = _checks.integer("transient", transient, lo=0, hi=cycles - 1)
    if points is None:
        if np.isscalar(seeds):
            seeds = list(range(_checks.integer("seeds", seeds, lo=1)))
        grid = make_grid(np.atleast_1d(sigma), np.atleast_1d(delta), seeds)
    else:
        grid = _checked(points)
        sigma, delta = grid.sigma, grid.delta
    config = config or hom.HomogeneousConfig(n=n)
    if config.n != n:
        raise ValueError(f"config.n ({config.n}) must equal n ({n})")
    params = [
        hom.make_params(sigma=s, delta=d, **param_values)
        for s, d in zip(grid.sigma, grid.delta, strict=True)
    ]
    attrs = runner.run_attrs(
        "sweep",
        params[0],
        config,
        cycles=cycles,
        chunk=chunk,
        transient=transient,
        packing_fraction=float(packing_fraction),
        critical=bool(critical),
        sigma_list=",".join(repr(float(v)) for v in np.atleast_1d(sigma)),
        delta_list=",".join(repr(float(v)) for v in np.atleast_1d(delta)),
        seed_list=",".join(str(int(k)) for k in dict.fromkeys(grid.seed)),
        points=len(grid.sigma),
    )
    for k in ("sigma", "delta"):
        attrs.pop(k)
    out = Path(out)
    points = len(grid.sigma)
    devices = jax.device_count()
    padded = -(-points // devices) * devices
    pad = np.concatenate([np.arange(points), np.zeros(padded - points, np.int64)])
    delta_max = float(np.max(np.abs(grid.delta)))
    flow = float(params[0].flow_strain)
    writer = jax.process_index() == 0

    resumed = runner._resume(out, "sweep", attrs)
    if resumed is not None:
        _, data, done = resumed
        state = hom.ShearState(
            jnp.asarray(data["state/fractional"]),
            jnp.asarray(data["state/shift"]),
            jnp.asarray(data["state/wraps"], jnp.int32),
        )
        packing = hom.Packing(jnp.asarray(data["state/radii"]), jnp.asarray(data["state/lengths"]))
        template = hom.allocate(_take(state, 0), _take(packing, 0), config, delta_max, flow)
        cell = int(data["neighbors/cell_capacity"])
        layout = (int(data["neighbors/max_occupancy"]), None if cell < 0 else cell)
        rows = {k: np.array(data[f"grid/{k}"]) for k in _ROWS}
        sigma_c = data.get("seeds/sigma_c")
        point_status = np.array(data["grid/status"])
    else:
        done = 0
        prepared, sigma_c = {}, []
        for k in dict.fromkeys(grid.seed):
            packing_k, state_k, _, _ = hom.prepare(
                int(k), n, config, packing_fraction, config.radius_ratio, params[0]
            )
            nb_k = hom.allocate(state_k, packing_k, config, delta_max, flow)
            prepared[int(k)] = (packing_k, state_k, nb_k)
            if critical:
                sigma_c.append(
                    hom.critical_stress(packing_k, state_k, config, nb_k, params=params[0]).sigma_c
                )
        sigma_c = np.array(sigma_c) if critical else None
        template = prepared[int(grid.seed[0])][2]
        layout = _shared_layout(template, packing_k.lengths, config)
        state = _stack([prepared[int(k)][1] for k in grid.seed])
        packing = _stack([prepared[int(k)][0] for k in grid.seed])
        rows = None
        point_status = None

    batch_params = _stack([params[i] for i in pad])
    mesh = _mesh()
    packing_d = _shard(_take(packing, pad), mesh)
    reach = hom.neighbor_reach(_take(packing, pad), config)  # each point lists with its radii
    params_d = _shard(batch_params, mesh)
    state_d = _shard(_take(state, pad), mesh)

    def save(state_h, layout, done):
        if not writer:
            return
        strain = rows["strain"]
        deps, deps_err = _summary(strain, point_status, done, transient)
        datasets = {f"grid/{k}": v for k, v in rows.items()}
        datasets.update(
            {
                "grid/sigma": grid.sigma,
                "grid/delta": grid.delta,
                "grid/seed": grid.seed,
                "grid/status": point_status,
                "grid/deps": deps,
                "grid/deps_err": deps_err,
                "state/fractional": state_h.s[:points],
                "state/shift": state_h.shift[:points],
                "state/wraps": state_h.wraps[:points],
                "state/radii": np.asarray(packing.radii)[:points],
                "state/lengths": np.asarray(packing.lengths)[:points],
                "neighbors/max_occupancy": np.asarray(layout[0]),
                "neighbors/cell_capacity": np.asarray(-1 if layout[1] is None else layout[1]),
            }
        )
        if sigma_c is not None:
            datasets["seeds/seed"] = np.array(list(dict.fromkeys(grid.seed)))
            datasets["seeds/sigma_c"] = np.asarray(sigma_c)
        a = dict(
            attrs,
            completed_cycles=int(done),
            status_codes=STATUS_CODES,
        )
        io.write_atomic(out, a, datasets)

    def rerun_on_overflow(fn, status_of, layout, where):
        """``fn(nb)`` on the shared layout, doubled and rerun while any point overflows."""

        def run(layout):
            result = fn(_shard(_broadcast_nb(template, layout, reach), mesh))
            codes = _host(status_of(result))
            return np.bitwise_or.reduce(codes), (result, codes)

        _, (result, codes), layout = disks.with_reallocation(
            run, _grow_layout, layout, f"sweep {where}"
        )
        return result, codes, layout

    if rows is None:
        (st, _, info, steps, _), codes, layout = rerun_on_overflow(
            lambda nb: relax_batch(state_d, nb, packing_d, params_d, config, mesh),
            lambda result: result[4],
            layout,
            "relaxation",
        )
        state_h, info_h, steps_h = _host((st, info, steps))
        state_d = st  # already sharded on the mesh; state_h is the host copy to save
        rows = {
            "strain": np.full((points, cycles + 1), np.nan),
            "stress": np.full((points, cycles + 1), np.nan),
            "energy": np.full((points, cycles + 1), np.nan),
            "steps": np.full((points, cycles + 1), -1, np.int64),
            "cycle_status": np.full((points, cycles + 1), -1, np.int64),
            "failed_cycle": np.full(points, -1, np.int64),
            "failed_increment": np.full(points, -1, np.int64),
        }
        lengths = np.asarray(packing.lengths)[:points]
        rows["strain"][:, 0] = boxes.strain(
            state_h.shift[:points], state_h.wraps[:points], lengths.T
        )
        rows["stress"][:, 0] = info_h.sigma_m[:points]
        rows["energy"][:, 0] = info_h.energy[:points]
        rows["steps"][:, 0] = steps_h[:points]
        rows["cycle_status"][:, 0] = codes[:points]
        point_status = codes[:points].astype(np.int64)
        rows["failed_cycle"][point_status != 0] = 0
        save(state_h, layout, 0)

    bar = None
    if progress and writer:
        from tqdm.auto import tqdm

        bar = tqdm(total=cycles, initial=done, unit="cycle", desc=f"{points} points")
    t_start = time.perf_counter()
    try:
        while done < cycles:
            active = min(chunk, cycles - done)
            status_d = _shard(np.concatenate([point_status, point_status[pad[points:]]]), mesh)
            (st, _, _, recs), _, layout = rerun_on_overflow(
                lambda nb, state_d=state_d, status_d=status_d, active=active: run_batch(
                    state_d,
                    nb,
                    packing_d,
                    params_d,
                    status_d,
                    _shard(np.full(padded, active, np.int32), mesh),
                    config,
                    chunk,
                    mesh,
                ),
                lambda result: result[2],
                layout,
                f"cycles {done + 1}-{done + active}",
            )
            state_h, recs = _host((st, recs))
            state_d = st  # already sharded on the mesh; state_h is the host copy to save
            sl = slice(done + 1, done + active + 1)
            for row, field in _RECORDED:
                rows[row][:, sl] = getattr(recs, field)[:points, :active]
            for p in range(points):
                if point_status[p]:
                    continue
                bad = np.flatnonzero(recs.status[p, :active])
                if bad.size:
                    point_status[p] = int(recs.status[p, bad[0]])
                    rows["failed_cycle"][p] = done + 1 + int(bad[0])
                    rows["failed_increment"][p] = int(recs.failed_increment[p, bad[0]])
            done += active
            save(state_h, layout, done)
            if bar is not None:
                bar.update(active)
                bar.set_postfix_str(
                    f"flowing/failed {int(np.count_nonzero(point_status))}/{points}, "
                    f"{(time.perf_counter() - t_start) / max(done, 1):.1f} s/cycle"
                )
    finally:
        if bar is not None:
            bar.close()
    deps, deps_err = _summary(rows["strain"], point_status, done, transient)
    return dict(
        grid=grid,
        strain=rows["strain"],
        deps=deps,
        deps_err=deps_err,
        status=point_status,
        sigma_c=sigma_c,
        path=str(out),
    )


_ROWS = ("strain", "stress", "energy", "steps", "cycle_status", "failed_cycle", "failed_increment")
#: (file row, CycleRecord field) copied after every chunk.
_RECORDED = (
    ("strain", "strain"),
    ("stress", "stress"),
    ("energy", "energy"),
    ("steps", "steps"),
    ("cycle_status", "status"),
)
