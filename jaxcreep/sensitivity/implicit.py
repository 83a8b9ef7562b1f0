"""Implicit differentiation of a homogeneous equilibrium: its elastic response.

At a quasistatic stage the state x = (u, h) (u = s l, the fractional positions
in reference lengths; h the shift) is a stationary point of the enthalpy

    E(x; sigma, Delta) = U(s, B(h, 1 + Delta lambda)) - w sigma h,   w = l_x a_x / a_y,

the scene's own :attr:`jaxcreep.relax.System.energy` (its gradient is minus the
solver's generalized forces, ``-dE/dh = w (sigma - sigma_m)``). By the implicit
function theorem dx/dtheta = -H^-1 d(grad E)/dtheta with H the Hessian of E,
and d(strain)/dtheta = (dh/dtheta) / l_y. The solve uses Hessian-vector
products (forward over reverse autodiff of jax-md's energy) and conjugate
gradients, never the Hessian itself.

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
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import disks
from ..relax import tree_dot
from .result import Gradient, require

if TYPE_CHECKING:
    from ..scene import Scene


class Solve(NamedTuple):
    """Conjugate-gradient outcome: solution, iterations, relative residual, curvature ok."""

    x: tuple
    iterations: jax.Array
    residual: jax.Array
    positive: jax.Array


def _enthalpy(x, theta, scene, state, nb, packing, params, phase):
    """E(u, h) of the scene's System at (sigma, Delta) = theta, u = s l the positions."""
    u, h = x
    params = params._replace(sigma=theta[0], delta=theta[1])
    context = scene.context(state, packing, params)
    system = scene.system(packing, params, context, phase, state, False)
    return system.energy(state._replace(s=u / packing.lengths, shift=h), nb)


def _project(v):
    """Remove the uniform translation from the positions part."""
    u, h = v
    return u - jnp.mean(u, axis=0), h


def conjugate_gradients(
    hvp: Callable[[Any], Any], b: Any, tol: float | jax.Array, max_iter: int
) -> Solve:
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


@functools.partial(jax.jit, static_argnames=("scene", "max_iter"))
def _response(scene, state, nb, packing, params, phase, tol, max_iter):
    x0 = (state.s * packing.lengths, state.shift)
    theta = jnp.stack([params.sigma, params.delta])
    energy = functools.partial(
        _enthalpy, scene=scene, state=state, nb=nb, packing=packing, params=params, phase=phase
    )
    grad = jax.grad(energy)

    def hvp(v):
        return jax.jvp(lambda x: grad(x, theta), (x0,), (v,))[1]

    def rhs(direction):
        return jax.jvp(lambda t: grad(x0, t), (theta,), (direction,))[1]

    unit = jnp.eye(2, dtype=theta.dtype)
    solves = [conjugate_gradients(hvp, rhs(d), tol, max_iter) for d in unit]
    # dx/dtheta = -H^-1 b; the strain is h / l_y.
    dstrain = jnp.stack([-s.x[1] / packing.lengths[1] for s in solves])
    return dstrain, jax.tree.map(lambda *a: jnp.stack(a), *solves)


def implicit(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    phase: float | jax.Array = 0.0,
    tol: float = 1e-10,
    max_iter: int = 20_000,
) -> Gradient:
    """d(strain)/d(sigma, Delta) of the equilibrium ``state`` at breathing phase ``phase``.

    Args:
      scene: the homogeneous scene (:class:`jaxcreep.Homogeneous`).
      state: an equilibrium at ``params.sigma`` and scale ``1 + Delta phase``
        (relaxed to a tight force tolerance: the theorem holds at a stationary point).
      nb, packing, params: as in the scene (nb must hold every contact).
      phase: lambda of the stage (0 at a cycle boundary, where d/dDelta = 0; 1 at
        maximum expansion).
      tol: relative residual of the conjugate-gradient solves.
      max_iter: iterations allowed per solve (static).

    Returns:
      :class:`Gradient` with names ("sigma", "delta") of the strain epsilon =
      (shift + wraps l_x) / l_y; ``info`` has each solve's iterations and residual.

    Raises:
      ValueError: a scene that does not declare the implicit estimator (``scene.gradients``).
      ArithmeticError: if the Hessian has a direction of negative curvature
        (a saddle: the state is not a stable equilibrium) or the solve does not
        reach ``tol`` within ``max_iter``.
    """
    require(scene, "implicit")
    phase = jnp.asarray(phase, params.sigma.dtype)
    dstrain, solves = _response(scene, state, nb, packing, params, phase, tol, max_iter)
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
    value = np.asarray(dstrain) + 0.0  # no -0
    return Gradient(
        "implicit",
        f"equilibrium strain at phase {float(phase):g}",
        ("sigma", "delta"),
        value,
        np.zeros(2),
        dict(iterations=it.tolist(), residual=res.tolist()),
    )
