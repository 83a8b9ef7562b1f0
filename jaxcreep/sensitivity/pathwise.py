"""Pathwise derivative: ``jax.grad`` through the quasistatic protocol of one trajectory.

The quasistatic solver's ``while_loop`` (stop when converged) has no reverse
mode, so here every increment is exactly ``steps`` FIRE steps
(:func:`jaxcreep.relax.relax_fixed`): a ``lax.scan`` over the increments of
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
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import boxes, disks, relax, schedules
from ..status import Status, describe
from .result import Gradient, require

if TYPE_CHECKING:
    from ..scene import Scene


def _strain_after(theta, scene, state, nb, packing, params, phases, steps):
    params = params._replace(sigma=theta[0], delta=theta[1])
    nb = disks.rebuild(state.s, nb, scene.box(state, packing))
    context = scene.context(state, packing, params)

    def system_at(phase, x_start):
        return scene.system(packing, params, context, phase, x_start, False)

    def finish(x, aux):
        return scene.finish(packing, x, aux)

    fire = relax.fire_params(params.dt_max, params.v0)
    out = relax.relax_stages(
        system_at, finish, state, nb, phases, fire, scene.max_steps, fixed_steps=steps
    )
    strain = boxes.strain(out.x.shift, out.x.wraps, packing.lengths)
    return strain, (out.status, out.failed_stage, out.info.max_force)


@functools.partial(jax.jit, static_argnames=("scene", "steps"))
def strain_and_gradient(
    theta: jax.Array,
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    phases: jax.Array,
    steps: int,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array, jax.Array]:
    """The strain after relaxing from ``state`` through the breathing ``phases``, its gradient.

    Args:
      theta: (sigma, Delta), shape (2,).
      scene: the homogeneous scene (static).
      state, nb, packing, params: the start (held fixed) and the scene's arrays.
      phases: breathing phase lambda of each increment, shape (S,) (scale 1 + Delta lambda).
      steps: FIRE steps per increment (static).

    Returns:
      (strain, d strain / d theta (2,), status, the first increment that failed or -1,
      max |F| at the end), compiled once per (scene, S, steps).
    """
    fn = jax.value_and_grad(_strain_after, has_aux=True)
    (strain, (status, failed, max_force)), grad = fn(
        theta, scene, state, nb, packing, params, phases, steps
    )
    return strain, grad, status, failed, max_force


def pathwise(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    cycles: int = 1,
    steps: int = 2000,
    phases: Sequence[float] | np.ndarray | jax.Array | None = None,
) -> Gradient:
    """d(delta eps)/d(sigma, Delta) of one trajectory: ``cycles`` cycles from ``state``.

    delta eps = (strain after the cycles - strain of ``state``) / cycles, the
    start held fixed. Every increment is ``steps`` FIRE steps
    (:func:`jaxcreep.relax.relax_stages` with ``fixed_steps``); if one of them
    ends above the force or stress tolerance, the derivative would be that of
    a truncated relaxation, and this raises instead.

    Args:
      scene: the homogeneous scene (``scene.increments`` increments per half cycle).
      state, nb, packing, params: an equilibrium at ``params.sigma`` and its arrays.
      cycles: cycles differentiated through.
      steps: FIRE steps per increment (static).
      phases: instead of cycles, any schedule of breathing phases (shape (S,));
        the observable is then the strain change over it (``cycles`` = 1), e.g.
        ``[1.0]`` for the equilibrium at maximum expansion.

    Returns:
      :class:`Gradient` (names sigma, delta); ``info`` has the strain, the
      final max |F|, the wall time and the steps taken.

    Raises:
      ValueError: a scene that does not declare the pathwise estimator (``scene.gradients``).
      ArithmeticError: an increment did not converge in ``steps`` steps, or a
        NaN or flow appeared (the message names the reason).
    """
    require(scene, "pathwise")
    theta = jnp.stack([params.sigma, params.delta])
    if phases is None:
        phases = jnp.tile(schedules.breathing_phases(scene.increments, theta.dtype), cycles)
    else:
        phases, cycles = jnp.asarray(phases, theta.dtype), 1
    t0 = time.perf_counter()
    strain, grad, status, failed, max_force = strain_and_gradient(
        theta, scene, state, nb, packing, params, phases, steps
    )
    grad = np.asarray(grad)
    seconds = time.perf_counter() - t0
    status = int(status)
    if status & ~int(Status.NOT_CONVERGED):
        raise ArithmeticError(f"pathwise: the trajectory failed: {describe(status)}")
    if status:
        raise ArithmeticError(
            f"pathwise: increment {int(failed)} did not reach force_tol = "
            f"{float(params.force_tol):.2g} (and stress_tol) in steps = {steps}: raise steps, "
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
            max_force=float(max_force),
            steps=steps * int(phases.shape[0]),
            seconds=seconds,
        ),
    )
