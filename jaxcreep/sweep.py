"""Sweeps: every point of a parameter grid, for any scene, as one vmapped, sharded batch.

A sweep is the run driver (:func:`jaxcreep.runner.execute`) over many
points: the product of value lists of the scene's ``grid_names`` (sigma and
Delta in the homogeneous scene; g_x, Delta_0 and y_0 in the layered one)
and seeds, or an explicit list of points. Parameters are traced, so one
compiled program serves every grid of the same shape (P, N and the scene's
structure); the batch axis is sharded over all JAX devices (and processes
started with ``jax.distributed``).

Each point carries its own status: a point that flows or fails stops (its
state is kept) and the others go on. All points share one neighbor-list
layout, set from the geometry; an overflow anywhere grows it and reruns the
chunk for all, which changes nothing but the capacity (each chunk starts
from a fresh build). Within a batch a neighbor rebuild is computed only for
the replicas that need one and each replica lists its pairs with its own
radii, so a point's trajectory is its single run's up to round-off of
vectorised reductions.

Shapes: P points, K seeds, N disks, C cycles.
"""

from __future__ import annotations

import itertools

import numpy as np

from . import _checks, runner
from .runner import Grid
from .settings import RunSettings, split


def make_grid(scene, seeds, **values) -> Grid:
    """Cartesian product of value lists of the scene's grid parameters and seeds.

    Points are seed-major, then the grid names in reverse order (the first
    name varies fastest).

    Args:
      scene: the scene.
      seeds: the seeds, a list of ints.
      **values: a list of values for each of ``scene.grid_names`` (a missing
        name takes its default).

    Raises:
      ValueError: for an unknown name, an empty list or a negative seed.
    """
    unknown = set(values) - set(scene.grid_names)
    if unknown:
        raise ValueError(
            f"unknown grid parameter(s) {sorted(unknown)}; allowed: {list(scene.grid_names)}"
        )
    lists = {}
    for name in scene.grid_names:
        given = values.get(name, [scene.DEFAULTS[name]])
        lists[name] = [_checks.finite(name, v) for v in np.atleast_1d(given)]
        if not lists[name]:
            raise ValueError(f"{name} must hold at least one value")
    seeds = [_checks.integer("seed", k, lo=0) for k in np.atleast_1d(seeds)]
    if not seeds:
        raise ValueError("seeds must hold at least one value")
    names = scene.grid_names[::-1]
    pts = list(itertools.product(seeds, *(lists[k] for k in names)))
    params = {k: np.array([p[1 + j] for p in pts], np.float64) for j, k in enumerate(names)}
    return Grid({k: params[k] for k in scene.grid_names}, np.array([p[0] for p in pts], np.int64))


def points_grid(scene, seed, **values) -> Grid:
    """An explicit grid: one point per entry of equally long arrays (seed and the values).

    Raises:
      ValueError: for arrays of different lengths, an unknown name or a bad seed.
    """
    seed = np.atleast_1d(np.asarray(seed))
    arrays = {k: np.atleast_1d(np.asarray(v, np.float64)) for k, v in values.items()}
    unknown = set(arrays) - set(scene.grid_names)
    if unknown:
        raise ValueError(
            f"unknown grid parameter(s) {sorted(unknown)}; allowed: {list(scene.grid_names)}"
        )
    if seed.ndim != 1 or not seed.size or any(a.shape != seed.shape for a in arrays.values()):
        raise ValueError("points must hold seed and value arrays of one common length")
    for k, a in arrays.items():
        for v in a:
            _checks.finite(k, v)
    for k in seed:
        _checks.integer("seed", k, lo=0)
    return Grid(arrays, seed.astype(np.int64))


def parse_values(text: str, name: str) -> list[float]:
    """Values from ``"a,b,c"`` or ``"start:stop:count"`` (inclusive, like ``np.linspace``).

    Raises:
      ValueError: naming ``name`` and the two accepted forms.
    """
    form = f"{name} must be comma-separated numbers or start:stop:count; got {text!r}"
    try:
        if ":" in text:
            start, stop, count_text = text.split(":")
            count = _checks.integer(f"{name} count", float(count_text), lo=1)
            return [float(v) for v in np.linspace(float(start), float(stop), count)]
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError as e:
        raise ValueError(f"{form} ({e})") from None
    if not values:
        raise ValueError(form)
    return values


def run(
    scene,
    out,
    seeds=1,
    setup=None,
    settings: RunSettings | None = None,
    points: Grid | None = None,
    starts: runner.Starts | None = None,
    **values,
) -> dict:
    """Run (or resume) a sweep of ``scene`` into one HDF5 file.

    Every point is prepared from its seed's packing, loaded at its parameters
    and cycled; the file is rewritten atomically after the loading and after
    every chunk of ``settings.chunk`` cycles, and the same call resumes from the
    last checkpoint. Only process 0 writes (all processes read, so the file must
    be on a shared filesystem).

    Args:
      scene: the scene.
      out: HDF5 path.
      seeds: number of seeds (0 .. seeds - 1) or a list of seeds.
      setup: the scene's Setup (homogeneous ``critical=True`` also measures
        sigma_c of every seed into ``seeds/sigma_c``).
      settings: the run's settings (:class:`jaxcreep.settings.RunSettings`), as
        :func:`jaxcreep.runner.run`.
      points: an explicit :class:`Grid` (:func:`points_grid`) instead of the
        product of the lists in ``values`` and ``seeds``.
      starts: each point's starting state (:class:`jaxcreep.runner.Starts`, in the order
        of ``points``) instead of its seed's preparation: the point is loaded at its
        parameters from there (e.g. from a state along another run).
      **values: a list for each grid parameter to vary (:func:`make_grid`), a
        single value for any other Params field, and any ``RunSettings`` field by
        name (``cycles=12``, ...), which replaces that field of ``settings``.

    Returns:
      ``dict(path, grid, cycles, status, failed_cycle, failed_increment, summary,
      seeds, ...)``, per point (leading axis P): see :func:`jaxcreep.runner.execute`.

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      SimulationError: if the neighbor list keeps overflowing (points that flow
        or fail are reported in ``status``, never raised).
    """
    settings, values = split(values, settings, scene)
    lists = {k: v for k, v in values.items() if k in scene.grid_names}
    base = {k: v for k, v in values.items() if k not in scene.grid_names}
    if points is None:
        if np.isscalar(seeds):
            seeds = list(range(_checks.integer("seeds", seeds, lo=1)))
        grid = make_grid(scene, seeds, **lists)
    else:
        if lists:
            raise ValueError(f"give either points or lists of {sorted(lists)}, not both")
        grid = points
    return runner.execute(scene, out, grid, base, setup or scene.Setup(), settings, starts=starts)
