"""Inverse design: the breathing amplitude that gives a target creep rate, with optax.

The loss (f(Delta) - target)^2 of the mean creep rate f has the gradient
2 (f - target) df/dDelta; one call of a gradient estimator (such as
:func:`jaxcreep.sensitivity.gradient`, from the same runs) estimates both factors, and an
optax optimiser takes the step. Every evaluation is a sweep file, so an interrupted
design resumes from the files already written.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .. import _checks
from .result import Gradient

if TYPE_CHECKING:
    import optax


class Design(NamedTuple):
    """History of a design run, one entry per iteration (shape (I,) each).

    Attributes:
      delta: the amplitude evaluated at each iteration.
      rate, rate_se: the estimator's mean creep rate there and its standard error.
      grad, grad_se: d rate / d Delta and its standard error.
    """

    delta: np.ndarray
    rate: np.ndarray
    rate_se: np.ndarray
    grad: np.ndarray
    grad_se: np.ndarray


def find_delta(
    gradient: Callable[[np.ndarray], Gradient],
    target: float,
    delta0: float,
    iterations: int = 8,
    optimizer: optax.GradientTransformation | None = None,
    bounds: tuple[float, float] = (0.005, 0.15),
) -> Design:
    """Minimise (rate(Delta) - target)^2 at fixed sigma by a gradient estimator.

    Args:
      gradient: ``Delta (1,) -> Gradient`` of the creep rate in Delta, with the rate
        itself and its standard error in ``info["mean"]`` and ``info["mean_se"]``, e.g.
        ``lambda d: gradient(scene, folder, {"sigma": s, "delta": float(d[0])},
        {"delta": h}, check=False)`` (the same seeds every iteration: common packings
        along the path).
      target: creep rate delta eps per cycle to reach.
      delta0: starting amplitude.
      iterations: optimiser steps.
      optimizer: an ``optax.GradientTransformation`` (default ``optax.adam(0.01)``).
      bounds: Delta is kept in [lo, hi] (the cell list is sized for Delta <= 0.15).

    Returns:
      :class:`Design`; the last entry is the final estimate.
    """
    import jax.numpy as jnp
    import optax

    _checks.finite("target", target)
    lo, hi = bounds
    _checks.in_range("delta0", delta0, lo, hi)
    iterations = _checks.integer("iterations", iterations, lo=1)
    opt = optimizer or optax.adam(0.01)
    delta = jnp.asarray([float(delta0)])
    state = opt.init(delta)
    rows = []
    for _ in range(iterations):
        g = gradient(np.asarray(delta))
        rate, rate_se = g.info["mean"], g.info["mean_se"]
        rows.append((float(delta[0]), rate, rate_se, float(g.value[0]), float(g.se[0])))
        loss_grad = jnp.asarray([2.0 * (rate - target) * g.value[0]])
        updates, state = opt.update(loss_grad, state, delta)
        delta = jnp.clip(optax.apply_updates(delta, updates), lo, hi)
    return Design(*(np.array(c) for c in zip(*rows, strict=True)))
