"""The one call: every requested derivative of the creep rate, with its standard error,
a bias check and its cost (:func:`gradient`), by the finite differences of
:mod:`jaxcreep.sensitivity.differences` in the grid parameters and of
:mod:`jaxcreep.sensitivity.preparation` in the settings of the preparation."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks
from .differences import _over_seeds, central, factorial, restarts
from .preparation import preparation
from .result import Gradient, require

if TYPE_CHECKING:
    from ..scene import Scene


#: The finite-difference estimators :func:`gradient` offers, by name.
ESTIMATORS: dict[str, Callable[..., Gradient]] = {
    "factorial": factorial,
    "central": central,
    "restarts": restarts,
}


def _estimate(estimator, scene, directory, at, steps, seeds, options) -> Gradient:
    """The estimator's derivatives in the grid parameters of ``steps`` and
    :func:`~jaxcreep.sensitivity.preparation.preparation`'s in its Setup fields, as one
    :class:`Gradient` (the grid ones first)."""
    grid = {k: h for k, h in steps.items() if k in scene.grid_names}
    prep = {k: h for k, h in steps.items() if k not in scene.grid_names}
    if prep and estimator == "restarts":
        raise ValueError(
            f"steps: the restarts estimator takes grid parameters only ({list(scene.grid_names)}); "
            f"differentiate {sorted(prep)} with estimator='factorial' or 'central'"
        )
    parts = []
    if grid:
        parts.append(ESTIMATORS[estimator](scene, directory, at, grid, seeds, **options))
    if prep:
        parts.append(preparation(scene, directory, at, prep, seeds, **options))
    if len(parts) == 1:
        return parts[0]
    g, p = parts
    info = dict(g.info, preparation=p.info)
    info["per_seed"] = np.hstack([g.info["per_seed"], p.info["per_seed"]])
    info["runs"] = g.info["runs"] + p.info["runs"]
    info["cycles_run"] = g.info["cycles_run"] + p.info["cycles_run"]
    info["seconds"] = _seconds(g) + p.info["seconds"]
    value, se = np.concatenate([g.value, p.value]), np.concatenate([g.se, p.se])
    observable = f"{g.observable}; {p.observable}"
    return Gradient(g.estimator, observable, g.names + p.names, value, se, info)


def gradient(
    scene: Scene,
    directory: str | os.PathLike[str],
    at: Mapping[str, float] | None = None,
    steps: Mapping[str, float] | None = None,
    estimator: str = "factorial",
    seeds: int | Sequence[int] = 8,
    check: bool = True,
    **options,
) -> Gradient:
    """The derivatives of the scene's creep rate, each with its standard error and a bias check.

    The rate is the scene's (the homogeneous delta eps per cycle, the layered surface advance
    per cycle), by its default dynamics unless ``solver=`` says otherwise. The check runs the
    same estimator with every step halved on the same seeds: the paired difference of the two
    estimates (``info["check"]``) is the finite step's bias (O(h^2) for a smooth mean rate)
    plus noise; a difference within two of its standard errors shows no bias at this
    resolution.

    Args:
      scene: :class:`jaxcreep.Homogeneous` or :class:`jaxcreep.Layered`.
      directory: folder of the sweep files (created; a repeated call reads them back).
      at: the point, ``{name: value}`` of grid parameters (the rest: the scene's DEFAULTS).
      steps: ``{name: h}``, the parameters to differentiate with their half steps (> 0):
        grid parameters, and the Setup fields in the scene's ``materials`` (the homogeneous
        ``packing_fraction``, a property of the material: two sweeps on common seeds,
        :func:`~jaxcreep.sensitivity.preparation.preparation`; not with ``restarts``);
        default every grid parameter at 10 % of its value at ``at``.
      estimator: ``"factorial"`` (:func:`factorial`: every derivative from the 2^P corners
        on common packings; the default: at the same runs 1/P of the central differences'
        variance), ``"central"`` (:func:`central`: a pair of runs per parameter) or
        ``"restarts"`` (:func:`restarts`: the derivative of the rate over the first cycles
        after a change).
      seeds: number of seeds (0 .. S - 1) or a list (>= 2).
      check: also run the halved steps.
      **options: the estimator's arguments (cycles, transient; states for restarts), other Params
        fields as ``base={...}``, and :func:`jaxcreep.sweep.run`'s settings (solver,
        setup, progress, preparations).

    Returns:
      the estimator's :class:`Gradient`; ``info["check"]`` (with ``check``):
      ``dict(steps, value, se, difference, difference_se)``, the halved steps' estimate and
      the paired difference full - halved per name; ``info["cost"]``: ``dict(runs,
      cycles_run, seconds)`` of everything run, the check included.

    Raises:
      ValueError: an estimator the scene does not declare, a name that is neither a grid
        parameter nor one of the scene's ``materials``, a parameter without a step at a value of 0,
        bad arguments, or runs that flowed or failed.
    """
    _checks.choice("estimator", estimator, tuple(ESTIMATORS))
    require(scene, estimator)
    at = {k: float(v) for k, v in (at or {}).items()}
    steps = default_steps(scene, at) if steps is None else dict(steps)
    for name in steps:
        _checks.choice("steps", name, (*scene.grid_names, *scene.materials))
    g = _estimate(estimator, scene, directory, at, steps, seeds, options)
    runs, cycles, seconds = g.info["runs"], g.info["cycles_run"], _seconds(g)
    info = dict(g.info)
    if check:
        halved = {k: 0.5 * h for k, h in steps.items()}
        c = _estimate(estimator, scene, directory, at, halved, seeds, options)
        difference, difference_se = _over_seeds(g.info["per_seed"] - c.info["per_seed"])
        info["check"] = dict(
            steps=halved, value=c.value, se=c.se, difference=difference,
            difference_se=difference_se,
        )  # fmt: skip
        if estimator == "restarts":  # the halved steps' pairs start from the same base runs
            runs += c.info["runs"] - len(c.info["per_seed"])
            cycles += 2 * c.info["pairs"].size
        else:
            runs += c.info["runs"]
            cycles += c.info["cycles_run"]
        seconds += _seconds(c)
    info["cost"] = dict(runs=runs, cycles_run=cycles, seconds=seconds)
    return g._replace(info=info)


def default_steps(
    scene: Scene, at: Mapping[str, float], names: Sequence[str] | None = None
) -> dict:
    """The half step of each of ``names`` (default: every grid parameter) at 10 % of its
    value at ``at`` (else its default).

    Raises:
      ValueError: naming the parameters whose value is 0.
    """
    names = scene.grid_names if names is None else names
    point = {k: at.get(k, float(scene.DEFAULTS[k])) for k in names}
    zero = [k for k, v in point.items() if v == 0.0]
    if zero:
        raise ValueError(
            f"steps: give the half step of {zero} (the default, 10 % of the value, is 0 at "
            f"{', '.join(f'{k}=0' for k in zero)}), or leave them out of steps"
        )
    return {k: 0.1 * abs(v) for k, v in point.items()}


def steps_of(scene: Scene, at: Mapping[str, float], given: Mapping[str, float | None]) -> dict:
    """The half steps of the names in ``given``, in its order: a value given as is, None at
    :func:`default_steps` (10 % of the value at ``at``)."""
    steps = default_steps(scene, at, [k for k, h in given.items() if h is None])
    steps.update({k: h for k, h in given.items() if h is not None})
    return {k: steps[k] for k in given}


def report(g: Gradient) -> list[str]:
    """What a command prints of a finite-difference :func:`gradient`: the mean rate, the
    cost, the check of every name (with its step), and the estimate."""
    cost = g.info["cost"]
    lines = [
        f"mean rate = {g.info['mean']:.5g} +- {g.info['mean_se']:.2g}",
        f"{cost['runs']} runs, {cost['cycles_run']} cycles, {cost['seconds']:.1f} s",
    ]
    c = g.info.get("check", {})
    for k, name in enumerate(g.names if c else ()):
        lines.append(
            f"check d/d{name} at h = {c['steps'][name]:.3g}: {c['value'][k]:.5g} +- "
            f"{c['se'][k]:.2g}; minus the full step's: {-c['difference'][k]:+.3g} +- "
            f"{c['difference_se'][k]:.2g}"
        )
    return [*lines, str(g)]


def pooled(*parts: Gradient) -> Gradient:
    """One finite-difference estimate from calls on disjoint seeds (more seeds for an earlier
    call), as one call on all their seeds gives it when the calls differ in their seeds only.

    Args:
      *parts: two or more :func:`gradient` (or :func:`factorial`, :func:`central`,
        :func:`preparation`) results.

    Returns:
      a :class:`Gradient`: ``value`` and ``se`` the mean and standard error of every part's
      ``per_seed`` rows together; ``info``: ``per_seed`` (S, P), ``mean``/``mean_se`` (the
      rate over all the seeds, from each part's mean, standard error and seed count),
      ``runs``, ``cycles_run``, ``seconds`` (summed over the parts, their checks included)
      and ``parts`` (each part's info, its check there).

    Raises:
      ValueError: fewer than two parts, or parts of different estimators, names or
        observables (the observable names the steps and the counted cycles; the point is
        the caller's to keep).
    """
    if len(parts) < 2:
        raise ValueError(f"parts: two or more gradients to pool; got {len(parts)}")
    first = parts[0]
    for g in parts[1:]:
        if (g.estimator, g.names, g.observable) != (first.estimator, first.names, first.observable):
            raise ValueError(
                "parts: every part of the same estimator, names, steps and cycles; got "
                f"{first.estimator} {first.names} ({first.observable}) and {g.estimator} "
                f"{g.names} ({g.observable})"
            )
    per_seed = np.vstack([g.info["per_seed"] for g in parts])
    value, se = _over_seeds(per_seed)
    n = np.array([g.info["per_seed"].shape[0] for g in parts])
    means = np.array([g.info["mean"] for g in parts])
    var = np.array([g.info["mean_se"] for g in parts]) ** 2 * n  # each part's seed variance
    mean = float(n @ means / n.sum())
    spread = ((n - 1) @ var + n @ (means - mean) ** 2) / (n.sum() - 1)
    costs = [g.info.get("cost", dict(runs=g.info["runs"], cycles_run=g.info["cycles_run"],
                                     seconds=_seconds(g))) for g in parts]  # fmt: skip
    info = dict(
        per_seed=per_seed, mean=mean, mean_se=float(np.sqrt(spread / n.sum())),
        **{k: sum(c[k] for c in costs) for k in ("runs", "cycles_run", "seconds")},
        parts=[g.info for g in parts],
    )  # fmt: skip
    info["cost"] = {k: info[k] for k in ("runs", "cycles_run", "seconds")}
    return Gradient(first.estimator, first.observable, first.names, value, se, info)


def _seconds(g: Gradient) -> float:
    """The wall seconds an estimate's sweeps took (the restart's base and pairs together)."""
    s = g.info["seconds"]
    return float(sum(s.values()) if isinstance(s, dict) else s)
