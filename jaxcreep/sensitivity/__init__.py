"""Gradients of the creep observables with respect to the protocol parameters.

Three estimators, named for what they differentiate:

- :func:`implicit`: the elastic response of one equilibrium, d(strain)/d(sigma, Delta),
  by the implicit function theorem (Hessian-vector products and conjugate gradients);
  exact on an elastic branch, blind to plastic events.
- :func:`pathwise`: ``jax.grad`` through a fixed number of rematerialised FIRE steps
  per quasistatic increment: the derivative of one trajectory, which also sees only
  the elastic branches between its plastic events.
- :func:`smoothed`: the derivative of the ensemble-mean creep rate, smoothed over a
  Gaussian of given width in parameter space, from antithetic pairs of runs with
  common random numbers, with its standard error. This is the one that measures how
  the rate of plastic events, which is what creep is made of, changes.

All three return a :class:`Gradient`. ``benchmarks/sensitivity.py`` compares them
with finite differences along the creep-rate curve. :func:`find_delta` uses the
smoothed one with an optax optimiser for inverse design.
"""

from __future__ import annotations

from .design import Design, find_delta
from .differences import ESTIMATORS, central, factorial, gradient, restarts
from .implicit import implicit
from .pathwise import pathwise
from .result import Gradient
from .smoothed import homogeneous_rates, layered_advances, smoothed

__all__ = [
    "Design",
    "ESTIMATORS",
    "central",
    "factorial",
    "Gradient",
    "find_delta",
    "gradient",
    "homogeneous_rates",
    "implicit",
    "layered_advances",
    "pathwise",
    "restarts",
    "smoothed",
]
