"""The layered scene's measurements and analysis: the creep profile, the surface advance and
the pressure profile of a slope's records (numpy), the rest angle of a deposited slope (a host
protocol over the scene's tilt relaxations) and the height at which a slope gave way, beside
the scene (:mod:`.layered`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import jax.numpy as jnp
import numpy as np

from .. import _checks, protocol

if TYPE_CHECKING:
    from ..scene import Scene
    from ..solver import Solver


def creep_profile(x, y, frozen, transient=0, bin_width=5.0):
    """Creep advance per cycle binned by height, averaged over cycles.

    For every cycle c after ``transient``, each mobile disk's advance
    ``x[c + 1] - x[c]`` is binned by its height at the start of the cycle
    ``y[c]``; the bin means are averaged over cycles. With a leading point
    axis the bins are common to every point: a bin is kept if some point has
    a disk in it in every cycle, and is NaN for the points that do not.

    Args:
      x, y: unwrapped positions at cycle boundaries, shape ([P,] C + 1, N).
      frozen: shape ([P,] N) bool.
      transient: cycles left out at the start.
      bin_width: bin width in r_min.

    Returns:
      (centers (B,), du ([P,] B), du_err ([P,] B)): bin centers, mean advance per
      cycle, and its standard error over cycles (NaN where fewer than two cycles).

    Raises:
      ValueError: if no cycle is left after the transient.
    """
    x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
    single = x.ndim == 2
    x, y, frozen = (np.asarray(a)[None] if single else np.asarray(a) for a in (x, y, frozen))
    adv = np.diff(x, axis=1)[:, transient:]
    heights = y[:, :-1][:, transient:]
    cycles = adv.shape[1]
    if cycles == 0:
        raise ValueError(
            f"transient must be below the number of cycles ({x.shape[1] - 1}); got {transient}"
        )
    mobile = ~frozen.astype(bool)
    top = max(float(heights[p][:, mobile[p]].max()) for p in range(x.shape[0]))
    edges = np.arange(0.0, top + bin_width, bin_width)
    nb = len(edges) - 1
    per_cycle = np.full((x.shape[0], cycles, nb), np.nan)
    for p in range(x.shape[0]):
        idx = np.digitize(heights[p][:, mobile[p]], edges) - 1
        for c in range(cycles):
            sums = np.zeros(nb)
            counts = np.zeros(nb)
            np.add.at(sums, idx[c], adv[p, c][mobile[p]])
            np.add.at(counts, idx[c], 1)
            with np.errstate(invalid="ignore", divide="ignore"):
                per_cycle[p, c] = np.where(counts > 0, sums / counts, np.nan)
    full = np.asarray(np.isfinite(per_cycle).all(axis=1))  # (P, B): populated in every cycle
    keep = full.any(axis=0)
    per_cycle = np.where(full[:, None, :], per_cycle, np.nan)[:, :, keep]
    centers = 0.5 * (edges[:-1] + edges[1:])[keep]
    du = per_cycle.mean(axis=1)
    if cycles > 1:
        err = per_cycle.std(axis=1, ddof=1) / np.sqrt(cycles)
    else:
        err = np.full_like(du, np.nan)
    return (centers, du[0], err[0]) if single else (centers, du, err)


def pressure_profile(y, virial, lx, transient, centers, bin_width):
    """The pair virial pressure p(y) in height bins, averaged over the cycle ends after
    ``transient``.

    In each bin, p = sum over the disks whose centre lies in it of their virial share
    w_i = -(1/4) sum_j V'(d_ij) d_ij (:func:`jaxcreep.disks.pair_virials`), over the bin's
    area l_x w.

    Args:
      y: heights at the cycle boundaries, shape (P, C + 1, N).
      virial: the disks' virial shares at those instants, shape (P, C + 1, N).
      lx: strip widths, shape (P,).
      transient: cycles left out (their ends are not counted).
      centers: bin centres, shape (B,), ``bin_width`` apart.
      bin_width: bin width w.

    Returns:
      Shape (P, B).
    """
    y, virial = np.asarray(y)[:, transient + 1 :], np.asarray(virial)[:, transient + 1 :]
    # The bins of creep_profile: [k w, (k + 1) w) with centre (k + 1/2) w.
    bins = np.rint(np.asarray(centers) / bin_width - 0.5).astype(np.int64)
    out = np.zeros((y.shape[0], len(bins)))
    for p in range(y.shape[0]):
        for c in range(y.shape[1]):
            k = np.floor(y[p, c] / bin_width).astype(np.int64)
            inside = (k >= 0) & (k <= bins.max())
            sums = np.bincount(k[inside], weights=virial[p, c][inside], minlength=bins.max() + 1)
            out[p] += sums[bins] / (lx[p] * bin_width)
    return out / y.shape[1]


def top_advances(x, y, frozen, fraction=0.2):
    """The x advance in each cycle of the top ``fraction`` of the mobile disks, per point.

    In every cycle the disks counted are the mobile ones in the top ``fraction`` by
    height at the cycle's start.

    Args:
      x, y: unwrapped positions at cycle boundaries, shape (P, C + 1, N).
      frozen: shape (P, N) bool.
      fraction: share of the mobile disks that counts as the surface.

    Returns:
      shape (P, C), r_min per cycle.
    """
    x, y, frozen = np.asarray(x), np.asarray(y), np.asarray(frozen, bool)
    per_cycle = np.full((x.shape[0], x.shape[1] - 1), np.nan)
    for p in range(x.shape[0]):
        mobile = ~frozen[p]
        for c in range(x.shape[1] - 1):
            heights = y[p, c, mobile]
            top = heights >= np.quantile(heights, 1.0 - fraction)
            per_cycle[p, c] = (x[p, c + 1, mobile] - x[p, c, mobile])[top].mean()
    return per_cycle


def top_advance(x, y, frozen, transient=0, fraction=0.2):
    """Mean x advance per cycle of the top ``fraction`` of the mobile disks, per point
    (:func:`top_advances` over the cycles after ``transient``).

    Args:
      x, y: unwrapped positions at cycle boundaries, shape (P, C + 1, N).
      frozen: shape (P, N) bool.
      transient: cycles left out.
      fraction: share of the mobile disks that counts as the surface.

    Returns:
      (mean (P,), its standard error over cycles (P,), NaN with one cycle).
    """
    per_cycle = top_advances(
        np.asarray(x)[:, transient:], np.asarray(y)[:, transient:], frozen, fraction
    )
    count = per_cycle.shape[1]
    err = per_cycle.std(axis=1, ddof=1) / np.sqrt(count) if count > 1 else np.nan * per_cycle[:, 0]
    return per_cycle.mean(axis=1), err


class RestAngle(NamedTuple):
    """Result of raising g_x.

    Attributes:
      gx_over_gy: the last stable ratio (a lower bound only where ``flowed`` is False).
      ratios: the ratios tried.
      stable: whether the slope held at each.
      flowed: whether the slope flowed at all (False: stable up to ``max_ratio``).
      state, nb: the last stable state and its neighbors.
      failed: the end of the relaxation that flowed (None if none did).
    """

    gx_over_gy: float
    ratios: np.ndarray
    stable: np.ndarray
    flowed: bool
    state: Any
    nb: Any
    failed: Any


def rest_angle(
    scene: Scene,
    packing,
    state,
    nb=None,
    gy=0.01,
    step=0.005,
    max_ratio=0.5,
    params: Any = None,
    progress=None,
    solver: Solver = protocol.FIRE,
) -> RestAngle:
    """Raise g_x / g_y in steps of ``step`` until no stable configuration exists.

    At each ratio FIRE relaxes from the previous equilibrium; the slope is
    unstable when the mobile disks move more than ``flow_distance`` on average
    or the relaxation does not converge within ``max_steps``. With ``solver`` the
    :class:`jaxcreep.solvers.Overdamped` each ratio is instead held under the
    overdamped dynamics until nothing moves (the paper's progressive tilt; no inertia),
    at most ``solver.hold`` time units (then NOT_CONVERGED, counted as unstable).

    Returns:
      :class:`RestAngle`; ``gx_over_gy`` is the last stable ratio, and ``flowed`` says
      whether the slope flowed at all below ``max_ratio``.
    """
    _checks.in_range("step", step, 0.0, 1.0, lo_open=True)
    _checks.positive("max_ratio", max_ratio)
    params = params if params is not None else scene.make_params()
    params = params._replace(
        gy=jnp.asarray(gy, params.gy.dtype), delta0=jnp.zeros_like(params.delta0)
    )
    ratios, stable, failed = [], [], None
    ratio = 0.0
    while ratio <= max_ratio + 1e-12:
        p = params._replace(gx=jnp.asarray(ratio * gy, params.gy.dtype))
        new_state, new_nb, info, steps, status = protocol.relax_state(
            scene, state, packing, p, nb, where=f"rest angle at gx/gy={ratio}", solver=solver
        )
        ratios.append(ratio)
        stable.append(status == 0)
        if progress is not None:
            progress(ratio, status, steps)
        if status:
            failed = new_state
            break
        state, nb = new_state, new_nb
        ratio = round(ratio + step, 12)
    ok = [r for r, s in zip(ratios, stable, strict=True) if s]
    best = max(ok) if ok else float("nan")
    return RestAngle(
        best, np.array(ratios), np.array(stable), failed is not None, state, nb, failed
    )


def failure_height(y, dx, bin_width=5.0, fraction=0.5):
    """The height at which a slope gave way, from its disks' x displacements in a relaxation
    that flowed.

    The mean displacement in height bins (``bin_width``) rises from about zero below the
    failure to the sliding layer's above it; the failure height is where it first reaches
    ``fraction`` of its largest bin value, interpolated linearly between bin centres.

    Args:
      y: heights of the mobile disks (at the start of the relaxation), shape (N,).
      dx: their x displacements over it, shape (N,).
      bin_width: bin width (r_min).
      fraction: share of the largest binned displacement that marks the failure.

    Returns:
      The failure height (r_min).

    Raises:
      ValueError: if nothing moved (no failure to locate).
    """
    y, dx = np.asarray(y, np.float64), np.asarray(dx, np.float64)
    edges = np.arange(y.min(), y.max() + bin_width, bin_width)
    k = np.clip(np.digitize(y, edges) - 1, 0, len(edges) - 2)
    counts = np.bincount(k, minlength=len(edges) - 1)
    full = counts > 0
    mean = np.bincount(k, weights=dx, minlength=len(edges) - 1)[full] / counts[full]
    centers = (0.5 * (edges[:-1] + edges[1:]))[full]
    top = mean.max()
    if not top > 0:
        raise ValueError("dx must hold a displacement downslope (> 0) to locate a failure")
    level = fraction * top
    j = int(np.argmax(mean >= level))
    if j == 0:
        return float(centers[0])
    t = (level - mean[j - 1]) / (mean[j] - mean[j - 1])
    return float(centers[j - 1] + t * (centers[j] - centers[j - 1]))
