"""Pathwise derivative: ``jax.grad`` through the quasistatic protocol of one trajectory.

The quasistatic solver's ``while_loop`` (stop when converged) has no reverse
mode, so here every increment is exactly ``steps`` FIRE steps
(:func:`jaxcreep.relax.fire_scan`): a ``lax.scan`` over the increments of
``cycles`` cycles whose body is rematerialised (``jax.checkpoint``), with each
FIRE step rematerialised again inside it. The backward pass then stores one
carry per increment and, while it recomputes one increment, one carry per
step: memory grows as (increments + steps) carries, not as their product
times the pair terms of every force evaluation.

What it differentiates is the strain of one trajectory from a fixed start.
Between plastic events the trajectory is smooth and this is exact; a plastic
event is a jump whose position moves with the parameters, and the pathwise
derivative does not see it. On many cycles it is dominated by the elastic
branches and blows up where a branch ends near an instability (see the
README's bias figure).
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import boxes, disks, relax, schedules
from ..scenes import homogeneous as hom
from ..status import Status, describe
from .gradient import Gradient


def _strain_after(theta, state, nb, packing, params, phases, config, steps):
    sigma, delta = theta[0], theta[1]
    params = params._replace(sigma=sigma, delta=delta)
    scales = 1.0 + delta * phases
    fire = relax.fire_params(params.dt_max, params.v0)
    finish = hom._finish(packing)

    @jax.checkpoint
    def stage(carry, scale):
        x, aux, wraps, status = carry
        system = hom._system(packing, params, scale, x[1], config)
        out = relax.fire_scan(system, x, aux, fire, steps)
        x, aux, wraps = finish(out.x, out.aux, wraps)
        return (x, aux, wraps, status | out.status), out.info.max_force

    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    nb = disks.rebuild(state.s, nb, box)
    carry = ((state.s, state.shift), nb, state.wraps, jnp.zeros((), jnp.int32))
    (x, _, wraps, status), max_force = jax.lax.scan(stage, carry, scales)
    return boxes.strain(x[1], wraps, packing.lengths), (status, max_force)


@functools.partial(jax.jit, static_argnames=("config", "steps"))
def strain_and_gradient(theta, state, nb, packing, params, phases, config, steps: int):
    """The strain after relaxing from ``state`` through the breathing ``phases``, its gradient.

    Args:
      theta: (sigma, Delta), shape (2,).
      state, nb, packing, params: the start (held fixed) and the scene.
      phases: breathing phase lambda of each increment, shape (S,) (scale 1 + Delta lambda).
      config: static structure.
      steps: FIRE steps per increment (static).

    Returns:
      (strain, d strain / d theta (2,), status, max |F| at the end of each increment (S,)),
      compiled once per (config, S, steps).
    """
    fn = jax.value_and_grad(_strain_after, has_aux=True)
    (strain, (status, max_force)), grad = fn(
        theta, state, nb, packing, params, phases, config, steps
    )
    return strain, grad, status, max_force


def pathwise(
    state: hom.ShearState,
    nb: hom.Neighbors,
    packing: hom.Packing,
    params: hom.Params,
    config: hom.HomogeneousConfig,
    cycles: int = 1,
    steps: int = 2000,
    phases=None,
) -> Gradient:
    """d(delta eps)/d(sigma, Delta) of one trajectory: ``cycles`` cycles from ``state``.

    delta eps = (strain after the cycles - strain of ``state``) / cycles, the
    start held fixed. Every increment is ``steps`` FIRE steps; if one of them
    ends above the force or stress tolerance, the derivative would be that of
    a truncated relaxation, and this raises instead.

    Args:
      state, nb, packing, params, config: an equilibrium at ``params.sigma``
        and the scene (``config.increments`` increments per half cycle).
      cycles: cycles differentiated through.
      steps: FIRE steps per increment (static).
      phases: instead of cycles, any schedule of breathing phases (shape (S,));
        the observable is then the strain change over it (``cycles`` = 1), e.g.
        ``[1.0]`` for the equilibrium at maximum expansion.

    Returns:
      :class:`Gradient` (names sigma, delta); ``info`` has the strain, the
      largest end-of-increment force, the wall time and the steps taken.

    Raises:
      ArithmeticError: an increment did not converge in ``steps`` steps, or a
        NaN or flow appeared (the message names the reason).
    """
    theta = jnp.stack([params.sigma, params.delta])
    if phases is None:
        phases = jnp.tile(schedules.breathing_phases(config.increments, theta.dtype), cycles)
    else:
        phases, cycles = jnp.asarray(phases, theta.dtype), 1
    t0 = time.perf_counter()
    strain, grad, status, max_force = strain_and_gradient(
        theta, state, nb, packing, params, phases, config, steps
    )
    grad = np.asarray(grad)
    seconds = time.perf_counter() - t0
    status = int(status)
    if status & ~int(Status.NOT_CONVERGED):
        raise ArithmeticError(f"pathwise: the trajectory failed: {describe(status)}")
    if status:
        worst = int(np.argmax(np.asarray(max_force)))
        raise ArithmeticError(
            f"pathwise: increment {worst} ended at max|F| = {float(max_force[worst]):.2g} "
            f"(force_tol = {float(params.force_tol):.2g}) after steps = {steps}: raise steps, "
            "or the derivative is that of a truncated relaxation"
        )
    if not np.all(np.isfinite(grad)):
        raise ArithmeticError("pathwise: the gradient is not finite (NaN or Inf)")
    start = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    return Gradient(
        "pathwise",
        f"strain change per cycle over {cycles} cycle(s) of one trajectory",
        ("sigma", "delta"),
        grad / cycles,
        np.zeros(2),
        dict(
            deps=(float(strain) - start) / cycles,
            max_force=float(np.max(np.asarray(max_force))),
            steps=steps * int(phases.shape[0]),
            seconds=seconds,
        ),
    )
