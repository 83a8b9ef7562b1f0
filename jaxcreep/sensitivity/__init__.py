"""Gradients of the creep observables with respect to the protocol parameters.

The creep rate (the homogeneous delta eps per cycle, the layered surface advance per cycle)
is an ensemble mean over trajectories that are smooth between plastic events and jump at
them; its derivatives are finite differences of ensemble means on common packings
(:mod:`jaxcreep.sensitivity.differences`, :mod:`jaxcreep.sensitivity.preparation`;
:func:`gradient` in :mod:`jaxcreep.sensitivity.estimate`):

- :func:`gradient`: the one call, every requested derivative with its standard error and
  the step halved as a bias check, by the scene's default dynamics; by default from
- :func:`factorial`: the 2^P corners theta +- h of the P parameters on each seed's
  packing, every run in every derivative;
- :func:`central`: a pair of runs theta +- h e_k per parameter and seed;
- :func:`restarts`: pairs started from states along one run per seed at theta: the rate's
  response over the first cycles after a change;
- :func:`preparation`: central differences in a setting of the preparation, a property
  of the material (the homogeneous ``packing_fraction``), on common seeds.

Two estimators answer another question, the elastic response, exactly:

- :func:`implicit`: of one equilibrium, d(strain)/d(sigma, Delta), by the implicit function
  theorem (Hessian-vector products and conjugate gradients); blind to plastic events.
- :func:`pathwise`: ``jax.grad`` through a fixed number of rematerialised FIRE steps per
  quasistatic increment: the derivative of one trajectory, which also sees only the elastic
  branches between its plastic events.

:func:`pooled` makes one estimate of calls on disjoint seeds (more seeds for an earlier
call). All return a :class:`Gradient`. ``benchmarks/gradients.py`` measures the finite
differences' variance against their cost. :func:`find_delta` runs an optax optimiser on
:func:`gradient` for inverse design.
"""

from __future__ import annotations

from .design import Design, find_delta
from .differences import central, factorial, restarts
from .estimate import ESTIMATORS, default_steps, gradient, pooled, report, steps_of
from .implicit import implicit
from .pathwise import pathwise
from .preparation import preparation
from .result import Gradient

__all__ = [
    "Design",
    "ESTIMATORS",
    "central",
    "default_steps",
    "factorial",
    "Gradient",
    "find_delta",
    "gradient",
    "implicit",
    "pathwise",
    "pooled",
    "preparation",
    "report",
    "restarts",
    "steps_of",
]
