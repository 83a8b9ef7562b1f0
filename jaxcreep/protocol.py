"""The compiled protocols, written once against the scene interface (:mod:`jaxcreep.scene`).

Every entry point takes the scene as its first, static argument: a new value
of a traced parameter (any field of the scene's Params, or of the overdamped
solver's :class:`jaxcreep.overdamped.Dynamics`) compiles nothing, a new
scene structure compiles once. Each one starts by rebuilding the neighbor
list from the state, so its result depends only on the state and the list's
static layout (a run resumed from a checkpoint repeats the uninterrupted one
bit for bit; a batched point repeats its single run).

- :func:`relax_at`: one relaxation at a breathing phase.
- :func:`settle_at`: the same equilibrium reached by the overdamped dynamics.
- :func:`slow_shift_at`: the same by the slow-shift solver's hold.
- :func:`load`: from a prepared packing to the start of the cycles (the
  scene's loading: the stress applied, the slope tilted).
- :func:`run_cycles`: quasistatic breathing cycles, one ``lax.scan``.
- :func:`run_overdamped`: the paper's overdamped dynamics, one ``lax.scan``.
- :func:`relax_state`: :func:`relax_at` (or :func:`settle_at`) on the host with
  neighbor-list reallocation and the precision check.

Shapes: N disks; C cycles of 2 ``scene.increments`` stages.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp

from . import _checks, disks, overdamped, relax, schedules, slow_shift
from .status import SimulationError, Status

if TYPE_CHECKING:
    from .scene import Scene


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
def settle_at(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    dynamics: overdamped.Dynamics,
    phase: float | jax.Array = 0.0,
) -> relax.Relaxed:
    """:func:`relax_at` by the overdamped dynamics: explicit Euler at fixed phase and load
    until nothing moves (:func:`jaxcreep.overdamped.settle`; at most ``dynamics.hold``
    time units, then NOT_CONVERGED). The XLA path (no compiled engine); the caller checks
    ``dynamics.dt`` against :meth:`Scene.euler_bound`.

    Returns:
      :class:`jaxcreep.relax.Relaxed` (``steps``: Euler steps).
    """
    context = scene.context(state, packing, params)
    nb, _ = _rebuilt(scene, state, nb, packing, context)
    phase = jnp.asarray(phase, packing.lengths.dtype)
    system = scene.system(packing, params, context, phase, state, False)
    out = overdamped.settle(
        system, lambda f, info: scene.rate(params, dynamics, f, info), state, nb, dynamics
    )
    x, nb = scene.finish(packing, out.x, out.aux)
    failed = jnp.where(out.status != 0, 0, -1).astype(jnp.int32)
    return relax.Relaxed(x, nb, out.info, out.steps, out.status, failed, x)


@functools.partial(jax.jit, static_argnames=("scene",))
def slow_shift_at(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    slow: slow_shift.SlowShift,
    phase: float | jax.Array = 0.0,
) -> relax.Relaxed:
    """:func:`relax_at` by the slow-shift solver: the disks relaxed at fixed shift, the
    shift moved until sigma_m = sigma (a hold: the time unbounded;
    :meth:`~jaxcreep.scenes.homogeneous.Homogeneous.relax_slow_shift`).

    Returns:
      :class:`jaxcreep.relax.Relaxed` (finished; ``steps``: FIRE steps).
    """
    context = scene.context(state, packing, params)
    nb, compiled = _rebuilt(scene, state, nb, packing, context)
    phase = jnp.asarray(phase, packing.lengths.dtype)
    out, _ = scene.relax_slow_shift(  # type: ignore[attr-defined]  # scenes offering slow-shift
        packing, params, context, phase, state, nb, compiled, slow, jnp.inf
    )
    x, nb = scene.finish(packing, out.x, out.aux)
    return out._replace(x=x, aux=nb, marked=x)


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


def _cycle(scene, carry, index, packing, params, active, slow=None):
    state, nb, status = carry
    context = scene.context(state, packing, params)
    nb = _for_cycle(scene, state, nb, packing, context)
    compiled = disks.native_lists(nb.nbrs)
    phases = schedules.breathing_phases(scene.increments, packing.lengths.dtype)
    skip = jnp.where(index < active, 0, relax.SKIP).astype(jnp.int32)

    def system_at(phase, x_start):
        return scene.system(packing, params, context, phase, x_start, compiled)

    def finish(x, aux):
        return scene.finish(packing, x, aux)

    mark = scene.increments - 1 if scene.keeps_top else None
    if slow is None:
        fire = relax.fire_params(params.dt_max, params.v0)
        out = relax.relax_stages(
            system_at, finish, state, nb, phases, fire, scene.max_steps, status | skip, mark
        )
    else:
        # The feedback for an increment's time; the top and the end are held.
        top = (scene.increments - 1, 2 * scene.increments - 1)

        def relax_one(k, phase, x, aux, st, slope):
            time = slow_shift.increment_time(slow, scene.increments, (k == top[0]) | (k == top[1]))
            return scene.relax_slow_shift(
                packing, params, context, phase, x, aux, compiled, slow, time, slope, st
            )

        slope = slow_shift.first_slope(packing.lengths[1], params.v0)
        out = relax.stage_scan(
            relax_one, finish, state, nb, phases, status | skip, mark, extra=slope
        )
    return _recorded(
        scene,
        packing,
        params,
        context,
        status,
        out.status,
        out.x,
        out.aux,
        out.marked,
        out.info,
        out.steps,
        out.failed_stage,
    )


def _recorded(
    scene, packing, params, context, status_in, status, state, nb, top, info, steps, failed
):
    """The carry and record of a finished cycle; a failure counts only if it is new."""
    status = status & ~relax.SKIP
    failed = jnp.where((status != 0) & (status_in == 0), failed, -1).astype(jnp.int32)
    record = scene.record(packing, params, context, state, nb, top, info, status, steps, failed)
    return (state, nb, status), record


def _run_cycles(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    cycles: int,
    active: int | jax.Array | None = None,
    status: int | jax.Array = 0,
    slow: slow_shift.SlowShift | None = None,
) -> tuple[Any, disks.Neighbors, jax.Array, Any]:
    active = cycles if active is None else active
    nb, _ = _rebuilt(scene, state, nb, packing)
    body = functools.partial(
        _cycle, scene, packing=packing, params=params, active=active, slow=slow
    )
    return relax.scan_cycles(body, state, nb, status, cycles)


#: Breathing cycles at fixed parameters, compiled as one ``lax.scan``:
#: ``run_cycles(scene, state, nb, packing, params, cycles, active=None, status=0,
#: slow=None)``.
#:
#: ``cycles`` (static) is the compiled chunk length; ``active`` (traced, <= cycles,
#: default all) of them are run, so a shorter last chunk reuses the program; a
#: nonzero ``status`` does nothing. ``slow``: a
#: :class:`jaxcreep.slow_shift.SlowShift` relaxes each increment by the
#: slow-shift solver (scenes that offer it, ``"slow-shift" in scene.solvers``) instead
#: of FIRE on disks and shift together. Returns (state, nb, status, records) with the
#: scene's Record stacked along a leading axis ``cycles`` (rows past ``active``
#: meaningless).
run_cycles = jax.jit(_run_cycles, static_argnames=("scene", "cycles"))


def _overdamped_cycle(scene, carry, index, packing, params, dynamics, active):
    state, nb, status = carry
    context = scene.context(state, packing, params)
    nb = _for_cycle(scene, state, nb, packing, context)
    skip = jnp.where(index < active, 0, relax.SKIP).astype(jnp.int32)

    def system_at(phase):
        return scene.system(packing, params, context, phase, state, False)

    def rate(f, info):
        return scene.rate(params, dynamics, f, info)

    settle = None
    if dynamics.hold_shift_step is not None:  # adiabatic holds (the slow-shift solver's)
        time_tol = jnp.asarray(slow_shift.DEFAULTS["time_tol"], dynamics.eta.dtype)
        # A hold's time is unbounded: the period and time_tol of a ramp play no part.
        slow = slow_shift.SlowShift(
            dynamics.hold_shift_step, dynamics.eta, dynamics.period, time_tol
        )
        compiled = disks.native_lists(nb.nbrs)

        def settle(phase, x, aux, st):
            return scene.relax_slow_shift(
                packing, params, context, phase, x, aux, compiled, slow, jnp.inf, None, st
            )[0]

    out = overdamped.cycle(system_at, rate, state, nb, dynamics, status | skip, settle)
    x, nb = scene.finish(packing, out.x, out.aux)
    return _recorded(
        scene,
        packing,
        params,
        context,
        status,
        out.status,
        x,
        nb,
        out.half,
        out.info,
        out.steps,
        out.failed_step,
    )


def _run_overdamped(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    dynamics: overdamped.Dynamics,
    cycles: int,
    active: int | jax.Array | None = None,
    status: int | jax.Array = 0,
) -> tuple[Any, disks.Neighbors, jax.Array, Any]:
    active = cycles if active is None else active
    nb, _ = _rebuilt(scene, state, nb, packing)
    body = functools.partial(
        _overdamped_cycle, scene, packing=packing, params=params, dynamics=dynamics, active=active
    )
    return relax.scan_cycles(body, state, nb, status, cycles)


#: Breathing cycles under the paper's overdamped dynamics (explicit Euler while the
#: scene breathes at constant rate, :func:`jaxcreep.overdamped.cycle`), as one
#: ``lax.scan``: ``run_overdamped(scene, state, nb, packing, params, dynamics, cycles,
#: active=None, status=0)``, the drop-in alternative to :func:`run_cycles`. The caller
#: checks ``dynamics.dt`` against :meth:`Scene.euler_bound`. ``failed_increment`` in
#: the records is the Euler step of a failure, ``steps`` the steps done.
run_overdamped = jax.jit(_run_overdamped, static_argnames=("scene", "cycles"))


def relax_state(
    scene: Scene,
    state: Any,
    packing: Any,
    params: Any,
    nb: disks.Neighbors | None = None,
    phase: float | jax.Array = 0.0,
    where: str = "relaxation",
    dynamics: overdamped.Dynamics | slow_shift.SlowShift | None = None,
) -> tuple[Any, disks.Neighbors, Any, int, int]:
    """:func:`relax_at` on the host side, reallocating the neighbor list on overflow.

    Args:
      scene, state, packing, params: as :func:`relax_at`.
      nb: neighbors (default: :meth:`Scene.allocate` for ``params``).
      phase: breathing phase.
      where: prefix of error messages.
      dynamics: :class:`jaxcreep.overdamped.Dynamics` to reach the equilibrium by the
        overdamped dynamics (:func:`settle_at`, its time step checked against the
        scene's Euler bound), or :class:`jaxcreep.slow_shift.SlowShift` by the slow-shift
        solver (:func:`slow_shift_at`), instead of FIRE.

    Returns:
      (state, nb, info, steps, status): status may carry FLOWING or
      NOT_CONVERGED (and, overdamped, UNSTABLE), which the caller interprets; NaN and
      escapes raise.

    Raises:
      ValueError: if ``params.force_tol`` is below what the dtype resolves
        (:func:`check_precision`).
      SimulationError: on a NaN or an escaped disk, or a list that keeps overflowing.
    """
    check_precision(scene, packing, params)
    nb = scene.allocate(state, packing, params) if nb is None else nb

    euler = isinstance(dynamics, overdamped.Dynamics)
    if euler:
        _checks.positive("hold", float(dynamics.hold))  # type: ignore[union-attr]  # the longest settling time
        overdamped.check_time_step(dynamics.dt, scene.euler_bound(state, nb, packing, params))  # type: ignore[union-attr]

    def run(nb):
        if dynamics is None:
            out = relax_at(scene, state, nb, packing, params, phase)
        elif euler:
            out = settle_at(scene, state, nb, packing, params, dynamics, phase)
        else:
            out = slow_shift_at(scene, state, nb, packing, params, dynamics, phase)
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
