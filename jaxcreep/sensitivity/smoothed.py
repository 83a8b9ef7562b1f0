"""Smoothed derivative of the ensemble-mean creep rate, with its standard error.

The mean creep rate f(theta) = <delta eps>(theta) is smooth even though every
trajectory is piecewise smooth with jumps; its Gaussian smoothing
f_w(theta) = E_xi f(theta + w xi), xi ~ N(0, I), has the gradient (Stein)

    grad f_w(theta) = E_xi [ (f(theta + w xi) - f(theta - w xi)) xi / (2 w) ],

estimated from M antithetic pairs. Each pair runs both of its points on the
same packing (common random numbers: replica m uses seed m on both sides), so
the difference cancels most of the packing-to-packing scatter. The estimate
is unbiased for grad f_w; the smoothing bias grad f_w - grad f is
O(w^2 f''') and ``width`` sets the trade-off. The standard error is the
scatter of the M per-pair estimates over sqrt(M).

All 2 M runs are one vmapped, sharded sweep (:func:`jaxcreep.sweep.run` with
explicit points), checkpointed to an HDF5 file like any sweep.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks, sweep
from .result import Gradient, require

if TYPE_CHECKING:
    from ..scene import Scene


def smoothed(
    evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
    theta: float | Sequence[float] | np.ndarray,
    width: float | Sequence[float] | np.ndarray,
    pairs: int = 16,
    seed: int = 0,
    names: Sequence[str] = ("sigma", "delta"),
) -> Gradient:
    """Gradient of the Gaussian-smoothed ensemble mean of ``evaluate`` at ``theta``.

    Args:
      evaluate: ``(points (2M, P), replicas (2M,)) -> values (2M,)``: the
        observable of each parameter point on the packing of its replica
        (NaN where it failed or flowed), e.g. :func:`homogeneous_rates`.
      theta: the parameters, shape (P,), in the order of ``names``.
      width: Gaussian width per parameter, shape (P,), > 0.
      pairs: M antithetic pairs (>= 2).
      seed: seed of the directions xi.
      names: parameter names.

    Returns:
      :class:`Gradient` with ``se`` the standard error over pairs; ``info``
      holds ``mean`` and ``mean_se`` (the smoothed f_w(theta) itself, over the
      2 M runs), the points, the values and the directions.

    Raises:
      ValueError: bad widths or pairs, or runs that flowed or failed (a point
        at or above sigma_c: lower the width or move theta away from it).
    """
    theta = np.atleast_1d(np.asarray(theta, np.float64))
    if theta.ndim != 1 or len(names) != theta.size:
        raise ValueError(f"theta must hold one value per name {tuple(names)}; got {theta.tolist()}")
    width = np.broadcast_to(np.asarray(width, np.float64), theta.shape)
    for name, w in zip(names, width, strict=True):
        _checks.positive(f"width of {name}", w)
    pairs = _checks.integer("pairs", pairs, lo=2)
    xi = np.random.default_rng(seed).standard_normal((pairs, theta.size))
    points = np.concatenate([theta + width * xi, theta - width * xi])
    replicas = np.concatenate([np.arange(pairs), np.arange(pairs)])
    values = np.asarray(evaluate(points, replicas), np.float64)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        where = ", ".join(
            "(" + ", ".join(f"{n}={v:.4g}" for n, v in zip(names, points[i], strict=True)) + ")"
            for i in bad[:4]
        )
        raise ValueError(
            f"smoothed: {bad.size} of {values.size} runs flowed or failed, e.g. at {where}: "
            "lower the width or move theta away from sigma_c"
        )
    per_pair = 0.5 * (values[:pairs] - values[pairs:])[:, None] * xi / width
    pair_means = 0.5 * (values[:pairs] + values[pairs:])
    return Gradient(
        "smoothed",
        f"ensemble mean, Gaussian-smoothed over width {tuple(width.tolist())}",
        tuple(names),
        per_pair.mean(axis=0),
        per_pair.std(axis=0, ddof=1) / np.sqrt(pairs),
        dict(
            mean=float(pair_means.mean()),
            mean_se=float(pair_means.std(ddof=1) / np.sqrt(pairs)),
            points=points,
            values=values,
            xi=xi,
            pairs=pairs,
        ),
    )


def _sweep_evaluator(
    directory, scene, cycles, transient, base, names, seed_offset, observable, sweep_kwargs
):
    """An ``evaluate``: one sweep of ``scene`` per call over the points, in ``directory``,
    returning the summary entry ``observable`` (P,), the one the scene declares for the
    smoothed estimator. A file is named after a hash of its points, so the same call
    resumes (and a repeated one is free).

    Raises:
      ValueError: a scene that does not declare the smoothed estimator of ``observable``.
    """
    declared = require(scene, "smoothed")
    if declared != observable:
        raise ValueError(
            f"this evaluator differentiates {observable!r}; the {scene.name} scene's smoothed "
            f"observable is {declared!r} (homogeneous_rates: deps; layered_advances: top_du)"
        )
    for name in names:
        _checks.choice("name", name, scene.grid_names)
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)

    def evaluate(points, replicas):
        points = np.asarray(points, np.float64)
        cols = {
            k: np.full(len(points), float(base.get(k, scene.DEFAULTS[k]))) for k in scene.grid_names
        }
        for j, name in enumerate(names):
            cols[name] = points[:, j]
        grid = sweep.points_grid(scene, np.asarray(replicas) + seed_offset, **cols)
        arrays = [*(grid.params[k] for k in scene.grid_names), grid.seed]
        key = hashlib.sha1(np.concatenate([a.ravel() for a in arrays]).tobytes()).hexdigest()[:12]
        other = {k: v for k, v in base.items() if k not in scene.grid_names}
        res = sweep.run(
            scene,
            directory / f"points_{key}.h5",
            cycles=cycles,
            transient=transient,
            points=grid,
            **other,
            **sweep_kwargs,
        )
        return np.where(res["status"] == 0, res["summary"][observable], np.nan)

    return evaluate


def homogeneous_rates(
    directory: str | os.PathLike[str],
    scene: Scene,
    cycles: int,
    transient: int,
    base: dict,
    names: Sequence[str] = ("sigma", "delta"),
    seed_offset: int = 0,
    **sweep_kwargs,
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """An ``evaluate`` for :func:`smoothed`: delta eps of homogeneous runs, one sweep per call.

    Args:
      directory: folder of the sweep files; a file is named after a hash of its
        points, so the same call resumes (and a repeated one is free).
      scene: the homogeneous scene (:class:`jaxcreep.Homogeneous`).
      cycles, transient: cycles per run, cycles left out of delta eps.
      base: values of ``sigma`` and ``delta`` for those not in ``names``, and of
        any other Params field.
      names: the parameters the columns of ``points`` hold.
      seed_offset: replica m runs on the packing of seed ``seed_offset + m``.
      **sweep_kwargs: passed to :func:`jaxcreep.sweep.run` (setup, progress,
        tolerances).

    Returns:
      ``(points, replicas) -> delta eps`` (NaN where a run flowed or failed).
    """
    return _sweep_evaluator(
        directory,
        scene,
        cycles,
        transient,
        base,
        names,
        seed_offset,
        "deps",
        sweep_kwargs,
    )


def layered_advances(
    directory: str | os.PathLike[str],
    scene: Scene,
    cycles: int,
    base: dict,
    names: Sequence[str] = ("gx",),
    seed_offset: int = 0,
    **sweep_kwargs,
) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """An ``evaluate`` for :func:`smoothed`: surface advance per cycle of layered runs.

    Each point deposits the slope of its replica's seed (common random numbers:
    both sides of a pair start from the same deposit), tilts it to its g_x,
    runs ``cycles`` breathing cycles and returns the mean x advance per cycle of
    the top fifth of the mobile disks (the layered summary's ``top_du``). All
    points are one vmapped sweep.

    Args:
      directory: folder of the sweep files (named after a hash of their points).
      scene: the layered scene (:class:`jaxcreep.Layered`).
      cycles: cycles per run (all counted).
      base: values of ``gx``, ``delta0``, ``y0`` for those not in ``names``, and of
        any other Params field.
      names: the parameters the columns of ``points`` hold (``gx``, ``delta0``, ``y0``).
      seed_offset: replica m deposits seed ``seed_offset + m``.
      **sweep_kwargs: passed to :func:`jaxcreep.sweep.run` (setup: the strip, ...).

    Returns:
      ``(points, replicas) -> advance per cycle`` (NaN where the slope flowed or failed).
    """
    return _sweep_evaluator(
        directory,
        scene,
        cycles,
        0,
        base,
        names,
        seed_offset,
        "top_du",
        sweep_kwargs,
    )
