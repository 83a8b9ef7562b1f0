"""The compiled protocols, written once against the scene interface (:mod:`jaxcreep.scene`).

Every entry point takes the scene as its first, static argument: a new value
of a traced parameter (any field of the scene's Params, or any option of a
solver, :mod:`jaxcreep.solver`) compiles nothing, a new scene structure (or
another solver) compiles once. The protocols call only the solver interface.
Each one starts by rebuilding the neighbor list from the state, so its result
depends only on the state and the list's static layout (a run resumed from a
checkpoint repeats the uninterrupted one bit for bit; a batched point repeats its
single run).

- :func:`relax_at`: one FIRE relaxation at a breathing phase.
- :func:`equilibrate_at`: the equilibrium at a phase reached by a solver (its hold).
- :func:`load`: from a prepared packing to the start of the cycles (the
  scene's loading: the stress applied, the slope tilted).
- :func:`run_cycles`: breathing cycles by a solver, one ``lax.scan``.
- :func:`relax_state`: :func:`equilibrate_at` on the host with neighbor-list
  reallocation and the precision check.

Shapes: N disks; C cycles of 2 ``scene.increments`` stages.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp

from . import disks, relax
from .solver import Frame, Solver
from .solvers import Fire
from .status import SimulationError, Status

if TYPE_CHECKING:
    from .scene import Scene

#: The default solver of the protocols: quasistatic FIRE.
FIRE = Fire()


def _rebuilt(
    scene: Scene, state: Any, nb: disks.Neighbors, packing: Any, context: Any = None
) -> tuple[disks.Neighbors, bool]:
    """The list rebuilt at ``state`` in the undeformed box (with the scene's reach for the
    cycle of ``context``, if it has one), and whether it is native."""
    reach = None if context is None else scene.cycle_reach(packing, context)
    nb = nb if reach is None else nb._replace(reach=reach)
    nb = disks.rebuild(state.s, nb, scene.box(state, packing))
    return nb, disks.native_lists(nb.nbrs)


def _for_cycle(
    scene: Scene, state: Any, nb: disks.Neighbors, packing: Any, context: Any
) -> disks.Neighbors:
    """The list for a cycle of ``context``: rebuilt with the scene's reach for it, if the
    scene has one (a reach that follows the breathing amplitude); otherwise as it is."""
    if scene.cycle_reach(packing, context) is None:
        return nb
    return _rebuilt(scene, state, nb, packing, context)[0]


@functools.partial(jax.jit, static_argnames=("scene",))
def relax_at(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    phase: float | jax.Array = 0.0,
    status0: int | jax.Array = 0,
) -> relax.Relaxed:
    """Relax ``state`` to the equilibrium at breathing phase ``phase`` (context from ``state``).

    Args:
      scene: the scene (static).
      state, nb, packing, params: the scene's State, Neighbors (any content of
        its layout), Packing and Params.
      phase: lambda in [0, 1] (0: undeformed).
      status0: incoming status; nonzero skips the work.

    Returns:
      :class:`jaxcreep.relax.Relaxed` (finished: the homogeneous shift remapped).
    """
    context = scene.context(state, packing, params)
    nb, compiled = _rebuilt(scene, state, nb, packing, context)
    phase = jnp.asarray(phase, packing.lengths.dtype)
    return scene.relax_stage(packing, params, context, state, nb, phase, compiled, status0)


@functools.partial(jax.jit, static_argnames=("scene",))
def equilibrate_at(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    solver: Solver,
    phase: float | jax.Array = 0.0,
) -> relax.Relaxed:
    """The equilibrium at breathing phase ``phase`` and the load of ``params`` reached from
    ``state`` by ``solver`` (:meth:`jaxcreep.solver.Solver.equilibrate`: FIRE's relaxation,
    the overdamped dynamics until nothing moves, the slow-shift hold, ...).

    Returns:
      :class:`jaxcreep.relax.Relaxed` (finished; ``steps``: the solver's).
    """
    context = scene.context(state, packing, params)
    nb, compiled = _rebuilt(scene, state, nb, packing, context)
    phase = jnp.asarray(phase, packing.lengths.dtype)
    frame = Frame(packing, params, context, compiled)
    return solver.equilibrate(scene, frame, phase, state, nb)


def _load(
    scene: Scene, state: Any, nb: disks.Neighbors, packing: Any, params: Any
) -> tuple[relax.Relaxed, Any]:
    nb, compiled = _rebuilt(scene, state, nb, packing, scene.context(state, packing, params))
    out = scene.load(state, nb, packing, params, compiled)
    context = scene.context(out.x, packing, params)
    record = scene.record(
        packing,
        params,
        context,
        out.x,
        out.aux,
        out.x,
        out.info,
        out.status,
        out.steps,
        jnp.full((), -1, jnp.int32),
    )
    return out, record


#: :meth:`Scene.load` from a prepared state, compiled: (Relaxed, the Record of cycle 0).
load = jax.jit(_load, static_argnames=("scene",))


def _cycle(scene, solver, carry, index, packing, params, active):
    state, nb, status = carry
    context = scene.context(state, packing, params)
    nb = _for_cycle(scene, state, nb, packing, context)
    compiled = disks.native_lists(nb.nbrs)
    skip = jnp.where(index < active, 0, relax.SKIP).astype(jnp.int32)
    frame = Frame(packing, params, context, compiled)
    out = solver.cycle(scene, frame, state, nb, status | skip)
    # a failure counts only if it is new
    status_out = out.status & ~relax.SKIP
    failed = jnp.where((status_out != 0) & (status == 0), out.failed_stage, -1)
    failed = failed.astype(jnp.int32)
    record = scene.record(
        packing,
        params,
        context,
        out.x,
        out.aux,
        out.marked,
        out.info,
        status_out,
        out.steps,
        failed,
    )
    return (out.x, out.aux, status_out), record


def _run_cycles(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    cycles: int,
    active: int | jax.Array | None = None,
    status: int | jax.Array = 0,
    solver: Solver = FIRE,
) -> tuple[Any, disks.Neighbors, jax.Array, Any]:
    active = cycles if active is None else active
    nb, _ = _rebuilt(scene, state, nb, packing)
    body = functools.partial(_cycle, scene, solver, packing=packing, params=params, active=active)
    return relax.scan_cycles(body, state, nb, status, cycles)


#: Breathing cycles at fixed parameters by a solver, compiled as one ``lax.scan``:
#: ``run_cycles(scene, state, nb, packing, params, cycles, active=None, status=0,
#: solver=FIRE)``.
#:
#: ``cycles`` (static) is the compiled chunk length; ``active`` (traced, <= cycles,
#: default all) of them are run, so a shorter last chunk reuses the program; a
#: nonzero ``status`` does nothing. ``solver``: any :class:`jaxcreep.solver.Solver` the
#: scene offers (:func:`jaxcreep.solver.offered`; default quasistatic FIRE); its options
#: are traced, its kind static. The caller runs its host checks
#: (:meth:`~jaxcreep.solver.Solver.check`: the overdamped time step against
#: :meth:`Scene.euler_bound`). Returns (state, nb, status, records) with the scene's
#: Record stacked along a leading axis ``cycles`` (rows past ``active`` meaningless;
#: ``failed_increment`` the increment, or Euler step, of a failure new in the cycle).
run_cycles = jax.jit(_run_cycles, static_argnames=("scene", "cycles"))


def relax_state(
    scene: Scene,
    state: Any,
    packing: Any,
    params: Any,
    nb: disks.Neighbors | None = None,
    phase: float | jax.Array = 0.0,
    where: str = "relaxation",
    solver: Solver = FIRE,
) -> tuple[Any, disks.Neighbors, Any, int, int]:
    """:func:`equilibrate_at` on the host side, reallocating the neighbor list on overflow.

    Args:
      scene, state, packing, params: as :func:`relax_at`.
      nb: neighbors (default: :meth:`Scene.allocate` for ``params``).
      phase: breathing phase.
      where: prefix of error messages.
      solver: the solver whose hold reaches the equilibrium (default FIRE; the overdamped
        dynamics with its time step checked against the scene's Euler bound, the slow-shift
        hold, ...).

    Returns:
      (state, nb, info, steps, status): status may carry FLOWING or
      NOT_CONVERGED (and, overdamped, UNSTABLE), which the caller interprets; NaN and
      escapes raise.

    Raises:
      ValueError: if ``params.force_tol`` is below what the dtype resolves
        (:func:`check_precision`), or the solver's checks refuse it.
      SimulationError: on a NaN or an escaped disk, or a list that keeps overflowing.
    """
    check_precision(scene, packing, params)
    nb = scene.allocate(state, packing, params) if nb is None else nb
    solver.check(scene, [(state, nb, packing, params)], settling=True)

    def run(nb):
        out = equilibrate_at(scene, state, nb, packing, params, solver, phase)
        return out.status, out

    status, out, _ = disks.with_reallocation(run, disks.grown, nb, where)
    if status & (Status.NAN | Status.ESCAPED):
        raise SimulationError(status, where)
    return out.x, out.aux, out.info, int(out.steps), status


def check_precision(scene: Scene, packing: Any, params: Any) -> None:
    """Refuse a force tolerance below :meth:`Scene.force_floor` (float32 cannot reach 1e-8).

    Raises:
      ValueError: naming force_tol, the floor, and what to change.
    """
    floor = scene.force_floor(packing, params)
    if float(params.force_tol) < floor:
        name = jnp.dtype(packing.lengths.dtype).name
        raise ValueError(
            f"force_tol must be >= {floor:.2g} in {name} for this box (positions resolve to "
            f"l eps = {floor / (4 * float(params.v0)):.2g}); got {float(params.force_tol):.2g}: "
            "raise force_tol or use float64"
        )
