"""Finite differences of the creep rate in a setting of the preparation: a property of the
material (the homogeneous ``packing_fraction``), fixed when the packing is made.

A grid parameter (sigma, Delta, ...) varies point by point inside one sweep; a field of the
scene's Setup is one value for a whole sweep, so its two sides are two sweeps. The
coupling is the seed: the homogeneous packing of a seed draws the same radii and the same
fractional positions at any packing fraction (:meth:`jaxcreep.Homogeneous.random_packing`),
so the two sides of a seed's difference are the same placement in boxes of two sides,
relaxed, loaded and cycled: common random numbers, as in
:func:`jaxcreep.sensitivity.central`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks
from .differences import _checked, _over_seeds, _per_cycle, _steps_text, _swept
from .result import Gradient

if TYPE_CHECKING:
    from ..scene import Scene


def preparation(
    scene: Scene,
    directory: str | os.PathLike[str],
    at: Mapping[str, float],
    steps: Mapping[str, float],
    seeds: int | Sequence[int] = 8,
    cycles: int = 8,
    transient: int = 2,
    base: Mapping | None = None,
    setup=None,
    **sweep_kwargs,
) -> Gradient:
    """Central differences of the mean rate in fields of the scene's Setup, on common seeds.

    For each name, every seed's packing is prepared with the field at value + h and at
    value - h (two sweeps, the rest of ``setup`` unchanged), loaded at ``at`` and cycled
    ``transient + cycles`` cycles; a seed's difference is of its two rates after the
    transient, over 2 h.

    Args:
      scene: the scene (:class:`jaxcreep.Homogeneous`: ``packing_fraction``, the nominal
        N pi <R^2> / l^2 of the placement).
      directory: folder of the sweep files.
      at: the point, ``{name: value}`` of grid parameters (the rest: the scene's DEFAULTS).
      steps: ``{field: h}``, Setup fields (the scene's ``materials``) with their half steps
        (> 0); value +- h must be a valid setting.
      seeds: number of seeds (0 .. S - 1) or a list (>= 2).
      cycles, transient: as :func:`jaxcreep.sensitivity.central`.
      base: any other Params field.
      setup: the scene's Setup the values are taken from (default ``scene.Setup()``).
      **sweep_kwargs: :func:`jaxcreep.sweep.run`'s settings (solver, progress,
        preparations, ...).

    Returns:
      :class:`Gradient` (``estimator="central"``): value and se per field (rate units per
      field unit); ``info``: ``mean``/``mean_se`` (the rate at the setting, the mean of
      the two sides), ``per_seed`` (S, P), ``runs``, ``cycles_run``, ``seconds``.

    Raises:
      ValueError: a name not in the scene's ``materials``, a step that is not > 0 or takes
        the field out of its range (the Setup's message), or runs that flowed or failed.
    """
    setup = scene.Setup() if setup is None else setup
    for name in steps:
        _checks.choice("preparation setting", name, scene.materials)
        _checks.positive(f"step of {name}", steps[name])
    at, seed_list = _checked(scene, at, {}, seeds, need_steps=False)
    cycles = _checks.integer("cycles", cycles, lo=1)
    transient = _checks.integer("transient", transient, lo=0)
    S = len(seed_list)
    cols = {k: np.full(S, v) for k, v in at.items()}
    seed = np.array(seed_list, np.int64)
    rates, seconds = [], 0.0
    for name, step in steps.items():
        value = getattr(setup, name)
        for sign in (1.0, -1.0):
            side = dataclasses.replace(setup, **{name: value + sign * step})
            res, t = _swept(
                directory, f"setting_{name}", scene, cols, seed, dict(base or {}),
                setup=side, cycles=transient + cycles, transient=transient, **sweep_kwargs,
            )  # fmt: skip
            rates.append(_per_cycle(scene, res, transient).mean(axis=1))
            seconds += t
    rate = np.array(rates).reshape(len(steps), 2, S)  # (P, side, S)
    h = np.array(list(steps.values()))
    per_seed = ((rate[:, 0] - rate[:, 1]) / (2 * h[:, None])).T
    value, se = _over_seeds(per_seed)
    mean, mean_se = _over_seeds(rate.mean(axis=(0, 1)))
    info = dict(mean=float(mean), mean_se=float(mean_se), per_seed=per_seed)
    info.update(runs=2 * len(steps) * S, cycles_run=2 * len(steps) * S * (transient + cycles))
    info["seconds"] = seconds
    description = (
        f"mean rate over cycles {transient + 1}-{transient + cycles}, central differences in "
        f"the preparation ({_steps_text(steps)}) on common seeds"
    )
    return Gradient("central", description, tuple(steps), value, se, info)
