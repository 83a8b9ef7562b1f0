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
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import _checks, sweep
from .gradient import Gradient


def smoothed(
    evaluate: Callable,
    theta,
    width,
    pairs: int = 16,
    seed: int = 0,
    names=("sigma", "delta"),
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


def homogeneous_rates(
    directory,
    n: int,
    cycles: int,
    transient: int,
    base: dict,
    names=("sigma", "delta"),
    seed_offset: int = 0,
    **sweep_kwargs,
) -> Callable:
    """An ``evaluate`` for :func:`smoothed`: delta eps of homogeneous runs, one sweep per call.

    Args:
      directory: folder of the sweep files; a file is named after a hash of its
        points, so the same call resumes (and a repeated one is free).
      n, cycles, transient: disks, cycles per run, cycles left out of delta eps.
      base: values of ``sigma`` and ``delta`` for those not in ``names``.
      names: the parameters the columns of ``points`` hold.
      seed_offset: replica m runs on the packing of seed ``seed_offset + m``.
      **sweep_kwargs: passed to :func:`jaxcreep.sweep.run` (config, progress,
        tolerances).

    Returns:
      ``(points, replicas) -> delta eps`` (NaN where a run flowed or failed).
    """
    for name in names:
        _checks.choice("name", name, ("sigma", "delta"))
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)

    def evaluate(points, replicas):
        points = np.asarray(points, np.float64)
        cols = {k: np.full(len(points), float(base.get(k, 0.0))) for k in ("sigma", "delta")}
        for j, name in enumerate(names):
            cols[name] = points[:, j]
        grid = sweep.Grid(cols["sigma"], cols["delta"], np.asarray(replicas) + seed_offset)
        key = hashlib.sha1(np.concatenate([a.ravel() for a in grid]).tobytes()).hexdigest()[:12]
        res = sweep.run(
            directory / f"points_{key}.h5",
            n=n,
            cycles=cycles,
            transient=transient,
            points=grid,
            **sweep_kwargs,
        )
        return np.where(res["status"] == 0, res["deps"], np.nan)

    return evaluate


def layered_advances(
    n: int,
    lx: float,
    cycles: int,
    base: dict,
    names=("gx",),
    yb: float = 10.0,
    config=None,
    top_fraction: float = 0.2,
) -> Callable:
    """An ``evaluate`` for :func:`smoothed`: surface advance per cycle of layered runs.

    Each point deposits the slope of its replica's seed (common random numbers:
    both sides of a pair start from the same deposit), applies its g_x by the
    quasistatic ramp, runs ``cycles`` breathing cycles and returns the mean x
    advance per cycle of the top ``top_fraction`` of the mobile disks (by
    height at the start). The runs are sequential: the layered scene has no
    vmapped sweep.

    Args:
      n, lx, yb: disks, strip width and buffer height.
      cycles: cycles per run.
      base: values of ``gx``, ``gy``, ``delta0``, ``y0`` for those not in ``names``
        (the scene's defaults otherwise).
      names: the parameters the columns of ``points`` hold (``gx``, ``delta0``, ``y0``).
      config: static :class:`jaxcreep.scenes.layered.LayeredConfig`.
      top_fraction: fraction of the mobile disks that counts as the surface.

    Returns:
      ``(points, replicas) -> advance per cycle`` (NaN where the slope flowed or failed).
    """
    from ..scenes import layered as lay

    for name in names:
        _checks.choice("name", name, ("gx", "delta0", "y0"))
    _checks.in_range("top_fraction", top_fraction, 0.0, 1.0, lo_open=True)
    config = config or lay.LayeredConfig(n=n)

    def evaluate(points, replicas):
        out = []
        for row, seed in zip(np.asarray(points, np.float64), replicas, strict=True):
            values = {**base, **dict(zip(names, row.tolist(), strict=True))}
            params = lay.make_params(max_delta=config.max_delta, **values)
            packing, state, nb, _ = lay.deposit(int(seed), n, lx, yb, config, params)
            state, nb, _, _, status, _ = lay.tilt(state, packing, config, params, nb)
            if status:
                out.append(np.nan)
                continue
            r0 = np.asarray(lay.unwrapped(state, packing))
            _, _, status, rec = lay.run_cycles(state, nb, packing, params, config, cycles)
            mobile = ~np.asarray(packing.frozen)
            top = mobile & (r0[:, 1] >= np.quantile(r0[mobile, 1], 1.0 - top_fraction))
            advance = (np.asarray(rec.x[-1]) - r0[:, 0])[top].mean() / cycles
            out.append(advance if int(status) == 0 else np.nan)
        return np.array(out)

    return evaluate
