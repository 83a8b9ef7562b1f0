"""Implicit differentiation of a homogeneous equilibrium: its elastic response.

At a quasistatic stage the state x = (u, h) (u = s l, the fractional positions
in reference lengths; h the shift) is a stationary point of the enthalpy

    E(x; sigma, scale) = U(s, B(h, scale)) - w(scale) sigma h,   w = l_x a_x / a_y,

whose gradient is minus the solver's generalized forces (``-dE/dh = w (sigma -
sigma_m)``). By the implicit function theorem dx/dtheta = -H^-1 d(grad E)/dtheta
with H the Hessian of E, and d(strain)/dtheta = (dh/dtheta) / l_y. The solve
uses Hessian-vector products (forward over reverse autodiff of jax-md's
energy) and conjugate gradients, never the Hessian itself.

Zero modes: a uniform translation of every disk and each rattler (a disk with
no contact) leave E unchanged. The right-hand side has no component along them
(the forces sum to zero; a rattler feels nothing), translations are projected
out of every iterate, and conjugate gradients started at 0 stay orthogonal to
rattlers; the strain does not depend on either. A direction of negative
curvature (the equilibrium is a saddle, as at the onset of a plastic event)
stops the solve and is reported.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import boxes, disks
from ..relax import tree_dot
from ..scenes import homogeneous as hom
from .gradient import Gradient


class Solve(NamedTuple):
    """Conjugate-gradient outcome: solution, iterations, relative residual, curvature ok."""

    x: tuple
    iterations: jax.Array
    residual: jax.Array
    positive: jax.Array


def _enthalpy(x, sigma, scale, state, packing, nbrs, v0, direction):
    u, h = x
    stretch = boxes.deformation(scale, direction)
    box = boxes.box_matrix(packing.lengths, h, stretch)
    w = packing.lengths[0] * stretch[0] / stretch[1]
    return disks.energy_on(u / packing.lengths, nbrs, box, packing.radii, v0) - w * sigma * h


def _project(v):
    """Remove the uniform translation from the positions part."""
    u, h = v
    return u - jnp.mean(u, axis=0), h


def conjugate_gradients(hvp, b, tol, max_iter) -> Solve:
    """Solve H x = b for a symmetric positive semi-definite H given as ``hvp``.

    Stops at relative residual ``tol``, after ``max_iter`` iterations, or on a
    direction of non-positive curvature (``positive`` False).
    """
    b = _project(b)
    b_norm = jnp.sqrt(tree_dot(b, b))
    zero = jax.tree.map(jnp.zeros_like, b)

    def cond(c):
        _, r, _, rr, k, ok = c
        return (k < max_iter) & ok & (jnp.sqrt(rr) > tol * b_norm)

    def body(c):
        x, r, p, rr, k, ok = c
        hp = _project(hvp(p))
        curv = tree_dot(p, hp)
        ok = curv > 0
        alpha = jnp.where(ok, rr / jnp.where(ok, curv, 1.0), 0.0)
        x = jax.tree.map(lambda a, q: a + alpha * q, x, p)
        r = jax.tree.map(lambda a, q: a - alpha * q, r, hp)
        rr_new = tree_dot(r, r)
        p = jax.tree.map(lambda a, q: a + (rr_new / rr) * q, r, p)
        return x, r, p, rr_new, k + 1, ok

    rr0 = tree_dot(b, b)
    x, r, _, rr, k, ok = jax.lax.while_loop(
        cond, body, (zero, b, b, rr0, jnp.zeros((), jnp.int32), jnp.ones((), bool))
    )
    return Solve(x, k, jnp.sqrt(rr) / jnp.where(b_norm > 0, b_norm, 1.0), ok)


@functools.partial(jax.jit, static_argnames=("direction", "max_iter"))
def _response(state, nbrs, packing, sigma, scale, v0, tol, direction, max_iter):
    x0 = (state.s * packing.lengths, state.shift)
    energy = functools.partial(
        _enthalpy, state=state, packing=packing, nbrs=nbrs, v0=v0, direction=direction
    )
    grad = jax.grad(energy)

    def hvp(v):
        return jax.jvp(lambda x: grad(x, sigma, scale), (x0,), (v,))[1]

    def rhs(dsigma, dscale):
        return jax.jvp(lambda a, c: grad(x0, a, c), (sigma, scale), (dsigma, dscale))[1]

    one, zero = jnp.ones_like(sigma), jnp.zeros_like(sigma)
    solves = [conjugate_gradients(hvp, rhs(*d), tol, max_iter) for d in ((one, zero), (zero, one))]
    # dx/dtheta = -H^-1 b; the strain is h / l_y.
    dstrain = jnp.stack([-s.x[1] / packing.lengths[1] for s in solves])
    return dstrain, jax.tree.map(lambda *a: jnp.stack(a), *solves)


def implicit(
    state: hom.ShearState,
    nb: hom.Neighbors,
    packing: hom.Packing,
    params: hom.Params,
    config: hom.HomogeneousConfig,
    phase=0.0,
    tol=1e-10,
    max_iter=20_000,
) -> Gradient:
    """d(strain)/d(sigma, Delta) of the equilibrium ``state`` at breathing phase ``phase``.

    Args:
      state: an equilibrium at ``params.sigma`` and scale ``1 + Delta phase``
        (relaxed to a tight force tolerance: the theorem holds at a stationary point).
      nb, packing, params, config: as in the scene (nb must hold every contact).
      phase: lambda of the stage (0 at a cycle boundary, where d/dDelta = 0; 1 at
        maximum expansion).
      tol: relative residual of the conjugate-gradient solves.
      max_iter: iterations allowed per solve (static).

    Returns:
      :class:`Gradient` with names ("sigma", "delta") of the strain epsilon =
      (shift + wraps l_x) / l_y; ``info`` has each solve's iterations and residual.

    Raises:
      ArithmeticError: if the Hessian has a direction of negative curvature
        (a saddle: the state is not a stable equilibrium) or the solve does not
        reach ``tol`` within ``max_iter``.
    """
    phase = jnp.asarray(phase, params.sigma.dtype)
    scale = 1.0 + params.delta * phase
    dstrain, solves = _response(
        state, nb.nbrs, packing, params.sigma, scale, params.v0, tol, config.direction, max_iter
    )
    it, res, ok = (np.asarray(a) for a in (solves.iterations, solves.residual, solves.positive))
    if not ok.all():
        raise ArithmeticError(
            "implicit: the Hessian has a direction of negative curvature (a saddle, not a "
            "stable equilibrium: relax the state first, or it sits at a plastic event)"
        )
    if (res > tol).any():
        raise ArithmeticError(
            f"implicit: conjugate gradients reached residual {res.max():.2g} > tol = {tol:.2g} "
            f"in {max_iter} iterations; raise max_iter or tol"
        )
    d = np.asarray(dstrain)
    value = np.array([d[0], d[1] * float(phase)]) + 0.0  # d scale / d Delta = phase; no -0
    return Gradient(
        "implicit",
        f"equilibrium strain at phase {float(phase):g}",
        ("sigma", "delta"),
        value,
        np.zeros(2),
        dict(iterations=it.tolist(), residual=res.tolist()),
    )
