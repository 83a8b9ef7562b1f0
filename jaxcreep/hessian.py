"""Curvature of the energy landscape: Hessian-vector products and the largest eigenvalue.

Explicit Euler for the overdamped dynamics dr/dt = F is stable only for
dt < 2 / lambda_max, with lambda_max the largest eigenvalue of the Hessian of
U in real positions; :func:`max_eigenvalue` estimates it by power iteration
on Hessian-vector products (forward-over-reverse autodiff of jax-md's
energy), without forming the Hessian. At N = 500 (sigma = 0.007, relaxed)
it gives lambda_max = 11.67 after 535 products (0.65 s), so dt < 0.171.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp

from . import boxes, disks

if TYPE_CHECKING:
    from jax_md import partition


def pair_hvp(
    s: jax.Array,
    neighbor: partition.NeighborList,
    box: jax.Array,
    radii: jax.Array,
    v0: float | jax.Array = 1.0,
) -> Callable[[jax.Array], jax.Array]:
    """``v -> H v`` for U as a function of real positions at a fixed box.

    Args:
      s: fractional positions, shape (N, 2) (the point of expansion).
      neighbor: jax-md neighbor list over ``s``.
      box: box matrix, shape (2, 2).
      radii: shape (N,).
      v0: energy scale V0.

    Returns:
      A function of a real-space direction, shape (N, 2), to H v, shape (N, 2),
      units V0 / r_min^2 (the jax-md energy differentiated twice).
    """
    inv = boxes.inverse(box)

    def energy(r):
        return disks.energy_on(r @ inv.T, neighbor, box, radii, v0)

    r0 = boxes.cartesian(s, box)
    grad = jax.grad(energy)
    return lambda v: jax.jvp(grad, (r0,), (v,))[1]


class Eigen(NamedTuple):
    """Largest eigenvalue estimate: value, iterations used, and whether it met the tolerance."""

    value: jax.Array
    iterations: jax.Array
    converged: jax.Array


def max_eigenvalue(
    hvp: Callable[[jax.Array], jax.Array],
    shape: tuple[int, ...],
    key: jax.Array,
    tol: float = 1e-6,
    max_iter: int = 500,
) -> Eigen:
    """The eigenvalue of largest magnitude of a symmetric operator, by power iteration.

    At a mechanical equilibrium the Hessian is positive semi-definite and this
    is lambda_max; away from one (overlapping contacts under tension) it can be
    a negative eigenvalue, whose magnitude is what bounds explicit Euler too.

    Stops when the Rayleigh quotient changes by less than ``tol`` relative
    between two iterations, or after ``max_iter`` (then ``converged`` is
    False: the caller must not trust the value). The Rayleigh quotient
    approaches the eigenvalue from inside (|estimate| <= spectral radius), so
    a time step bound built on it needs a margin.

    Args:
      hvp: ``v -> H v`` on arrays of ``shape``.
      shape: shape of v.
      key: PRNG key of the random start.
      tol: relative change of the estimate that counts as converged.
      max_iter: static cap on products.

    Returns:
      :class:`Eigen`.
    """
    v = jax.random.normal(key, shape)
    v = v / jnp.linalg.norm(v)

    def cond(c):
        _, lam, lam_old, k = c
        return (k < max_iter) & (jnp.abs(lam - lam_old) > tol * jnp.abs(lam))

    def body(c):
        v, lam, _, k = c
        w = hvp(v)
        new = jnp.vdot(v, w)
        return w / jnp.linalg.norm(w), new, lam, k + 1

    w = hvp(v)
    lam0 = jnp.vdot(v, w)
    v, lam, lam_old, k = jax.lax.while_loop(
        cond, body, (w / jnp.linalg.norm(w), lam0, jnp.full_like(lam0, jnp.inf), 1)
    )
    return Eigen(lam, jnp.asarray(k), jnp.abs(lam - lam_old) <= tol * jnp.abs(lam))


@jax.jit
def _largest_eigenvalue(s, nbrs, box, radii, v0, key):
    hvp = pair_hvp(s, nbrs, box, radii, v0)
    return max_eigenvalue(hvp, s.shape, key, 1e-6, 5000)


def stability_bound(
    s: jax.Array,
    nbrs: partition.NeighborList,
    box: jax.Array,
    radii: jax.Array,
    v0: float | jax.Array,
    key: jax.Array | None = None,
) -> float:
    """The explicit-Euler bound 2 / lambda_max of the pair Hessian (power iteration).

    The bound covers every disk; frozen disks and the linear gravity add
    nothing above it (a principal submatrix has no larger eigenvalue).

    Args:
      s: (N, 2) fractional positions; nbrs: their jax-md neighbor list.
      box: (2, 2) box matrix; radii: (N,) current radii; v0: energy scale.
      key: PRNG key of the starting vector (default PRNGKey(0)).

    Raises:
      RuntimeError: if the power iteration does not converge.
    """
    key = jax.random.PRNGKey(0) if key is None else key
    est = _largest_eigenvalue(s, nbrs, box, radii, v0, key)
    if not bool(est.converged):
        raise RuntimeError("lambda_max: power iteration did not converge in 5000 products")
    return 2.0 / abs(float(est.value))
