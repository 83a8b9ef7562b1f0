"""Quasistatic relaxation: one FIRE 2.0 loop on a scene's generalized coordinates.

The minimiser knows nothing about disks or boxes. A scene supplies a
:class:`System` of pure functions over its own coordinate pytree ``x`` (the
scene's state) and a neighbor pytree ``aux``; FIRE moves ``x`` by real-space
steps and stops when the scene says the state is converged, when it reports
a failure bit (:mod:`jaxcreep.status`), or after ``max_steps`` force
evaluations.

One step (:func:`fire_step` on the named :class:`FireState`) serves three
drivers, all returning :class:`Relaxed`:

- :func:`relax`: one relaxation, a ``while_loop`` (or the scene's compiled
  engine, :attr:`System.engine`, which runs the same steps in one call);
- :func:`relax_fixed`: exactly ``steps`` steps as a rematerialised
  ``lax.scan``, the relaxation reverse-mode autodiff goes through;
- :func:`relax_stages`: the stages of a breathing cycle, each relaxed from
  rest at the previous one's end.

Reference: J. Guenole et al., "Assessment and optimization of the fast
inertial relaxation engine (FIRE) for energy minimization in atomistic
simulations and its implementation in LAMMPS", Comput. Mater. Sci. 175,
109584 (2020): semi-implicit Euler with the half step back on P <= 0.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .status import Status

# FIRE's algorithmic constants (Bitzek et al. 2006); not physical parameters.
N_DELAY = 5
F_INC = 1.1
F_DEC = 0.5
ALPHA_START = 0.1
F_ALPHA = 0.99
#: The constants above by the names the compiled engine takes them (:mod:`jaxcreep.native`).
FIRE_CONSTANTS = dict(
    n_delay=N_DELAY, f_inc=F_INC, f_dec=F_DEC, alpha_start=ALPHA_START, f_alpha=F_ALPHA
)

#: Status bit meaning "do nothing" (a cycle past a chunk's active length); never reported.
SKIP = 1 << 30


class Fire(NamedTuple):
    """Traced FIRE step sizes (time units of the overdamped model, mass 1)."""

    dt_start: Any
    dt_max: Any


def fire_params(dt_max: float | jax.Array, v0: float | jax.Array) -> Fire:
    """FIRE steps for contact stiffness ~V0: dt_max V0^-1/2, starting at a quarter of it."""
    dt = dt_max / jnp.sqrt(v0)
    return Fire(0.25 * dt, dt)


class Relaxed(NamedTuple):
    """Outcome of a relaxation (one stage or the stages of a cycle).

    Attributes:
      x: the scene's coordinates at the end.
      aux: neighbors at the end.
      info: the scene's info at the last equilibrium (or where it failed).
      steps: FIRE steps taken (int32), summed over the stages.
      status: status bits (0: every stage converged).
      failed_stage: the stage in which a failure appeared (0 for a single
        relaxation), -1 if none.
      marked: the coordinates at the end of the marked stage
        (:func:`relax_stages`); the end coordinates for a single relaxation.
    """

    x: Any
    aux: Any
    info: Any
    steps: jax.Array
    status: jax.Array
    failed_stage: jax.Array
    marked: Any


class System(NamedTuple):
    """What FIRE needs from a scene; every field is a pure function.

    Attributes:
      forces: ``(x, aux, live) -> (f, info)``: generalized forces (a pytree
        shaped like the velocity, real-space units) and a scene-defined info
        pytree. ``live`` (traced bool) is False where the result is discarded
        (a finished replica inside a vmapped loop): the scene may skip its
        work there and return zeros.
      displace: ``(x, dx) -> x``: apply a real-space step ``dx``.
      refresh: ``(x, aux) -> aux``: rebuild the neighbor list if needed.
      converged: ``info -> bool``.
      failure: ``(x, info, aux) -> int32`` status bits (0 = fine).
      velocity_like: ``x -> zeros`` shaped like the forces.
      energy: ``(x, aux) -> scalar``, the function the forces are minus the
        gradient of (in the real-space coordinates ``displace`` steps along), for
        autodiff (Hessian-vector products); or None.
      engine: ``(x, aux, fire, max_steps, status0) -> Relaxed``: the same
        relaxation as :func:`relax`'s loop run to its end in one compiled call,
        or None (then the XLA loop runs).
    """

    forces: Callable
    displace: Callable
    refresh: Callable
    converged: Callable
    failure: Callable
    velocity_like: Callable
    energy: Callable | None = None
    engine: Callable | None = None


class FireState(NamedTuple):
    """FIRE's loop state.

    Attributes:
      x, aux: coordinates and neighbors.
      v, f: velocity and forces (pytrees shaped like the forces).
      info: the scene's info at ``x``.
      dt, alpha: current step and mixing.
      n_pos: steps since the power was last non-positive (int32).
      steps: steps taken (int32).
      status: status bits (int32).
    """

    x: Any
    v: Any
    f: Any
    info: Any
    aux: Any
    dt: jax.Array
    alpha: jax.Array
    n_pos: jax.Array
    steps: jax.Array
    status: jax.Array


def tree_dot(a: Any, b: Any) -> jax.Array | int:
    """Sum of ``vdot`` over the leaves of two pytrees of one structure (a scalar)."""
    return sum(jnp.vdot(u, w) for u, w in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def _axpy(alpha, x, y):
    return jax.tree.map(lambda u, w: alpha * u + w, x, y)


def _where(pred, new, old):
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), new, old)


def _fire_update(f, v, dt, alpha, n_pos, fire: Fire):
    """One FIRE 2.0 velocity update; returns the displacement and the new (v, dt, alpha, n_pos).

    On P <= 0 it steps half a step back and stops (FIRE 2.0); the step back and
    the new step are returned as one displacement.
    """
    power = tree_dot(f, v)
    up = power > 0
    n_pos = jnp.where(up, n_pos + 1, 0)
    grow = up & (n_pos > N_DELAY)
    dt_new = jnp.where(grow, jnp.minimum(dt * F_INC, fire.dt_max), jnp.where(up, dt, dt * F_DEC))
    alpha = jnp.where(grow, alpha * F_ALPHA, jnp.where(up, alpha, ALPHA_START))
    back = jax.tree.map(lambda u: jnp.where(up, 0.0, -0.5 * dt) * u, v)
    v = jax.tree.map(lambda u: jnp.where(up, u, 0.0), v)
    dt = dt_new
    v = _axpy(dt, f, v)
    v_norm = jnp.sqrt(tree_dot(v, v))
    f_norm = jnp.sqrt(tree_dot(f, f))
    mix = alpha * v_norm / jnp.where(f_norm > 0, f_norm, 1.0)
    v = jax.tree.map(lambda u, g: (1.0 - alpha) * u + mix * g, v, f)
    dx = jax.tree.map(lambda b, u: b + dt * u, back, v)
    return dx, v, dt, alpha, n_pos


def fire_init(
    system: System, x: Any, aux: Any, fire: Fire, status0: int | jax.Array = 0
) -> FireState:
    """FIRE at rest at ``x``: the list refreshed, the forces evaluated, the failures checked."""
    aux = system.refresh(x, aux)
    f, info = system.forces(x, aux, True)
    status = jnp.asarray(status0, jnp.int32) | system.failure(x, info, aux)
    dt = jnp.asarray(fire.dt_start, dtype=jnp.result_type(fire.dt_start))
    zero = jnp.zeros((), jnp.int32)
    alpha = jnp.asarray(ALPHA_START, dt.dtype)
    return FireState(x, system.velocity_like(x), f, info, aux, dt, alpha, zero, zero, status)


def fire_step(
    system: System,
    fire: Fire,
    c: FireState,
    live: bool | jax.Array = True,
    move: bool | jax.Array = True,
) -> FireState:
    """One FIRE step: update the velocity, move, refresh the list, evaluate the forces.

    Args:
      system, fire: the scene and the step sizes.
      c: the loop state.
      live: traced bool passed to the forces (False: the step is discarded).
      move: traced bool; where False the step only evaluates the forces at
        ``c.x`` (the first iteration of a new stage) and counts no step.

    Returns:
      The next :class:`FireState`.
    """
    dx, v, dt, alpha, n_pos = _fire_update(c.f, c.v, c.dt, c.alpha, c.n_pos, fire)
    if move is True:
        x = system.displace(c.x, dx)
    else:
        zero = jax.tree.map(jnp.zeros_like, dx)
        x = _where(move, system.displace(c.x, _where(move, dx, zero)), c.x)
        v, dt, alpha, n_pos = _where(move, (v, dt, alpha, n_pos), (c.v, c.dt, c.alpha, c.n_pos))
    aux = system.refresh(x, c.aux)
    f, info = system.forces(x, aux, live)
    status = c.status | system.failure(x, info, aux)
    steps = c.steps + jnp.asarray(move, jnp.int32)
    return FireState(x, v, f, info, aux, dt, alpha, n_pos, steps, status)


def final_status(status: jax.Array, converged: jax.Array) -> jax.Array:
    """A relaxation's status bits with ``NOT_CONVERGED`` where it stopped unconverged and
    without another failure (the step cap)."""
    hit_cap = (status == 0) & ~converged
    return status | jnp.where(hit_cap, Status.NOT_CONVERGED.value, 0).astype(jnp.int32)


def finished(
    x: Any, aux: Any, info: Any, steps: jax.Array, status: jax.Array, converged: jax.Array
) -> Relaxed:
    """The :class:`Relaxed` of one relaxation that stopped at ``x`` with ``status`` (its
    ``NOT_CONVERGED`` added where it stopped unconverged, :func:`final_status`)."""
    status = final_status(status, converged)
    failed = jnp.where(status != 0, 0, -1).astype(jnp.int32)
    return Relaxed(x, aux, info, steps, status, failed, x)


def _relaxed(system: System, c: FireState) -> Relaxed:
    return finished(c.x, c.aux, c.info, c.steps, c.status, system.converged(c.info))


def relax(
    system: System, x: Any, aux: Any, fire: Fire, max_steps: int, status0: int | jax.Array = 0
) -> Relaxed:
    """Relax ``x`` with FIRE until converged, failed, or ``max_steps`` steps.

    With :attr:`System.engine` set, the engine runs the relaxation in one call;
    otherwise a ``while_loop`` of :func:`fire_step`. A nonzero ``status0``
    skips the relaxation (a protocol that already failed keeps its state).

    Args:
      system: the scene's functions.
      x: initial coordinates pytree.
      aux: neighbor pytree.
      fire: traced step sizes.
      max_steps: static cap on force evaluations.
      status0: incoming status bits.

    Returns:
      :class:`Relaxed`; ``status`` has ``NOT_CONVERGED`` if the cap was hit.
    """
    if system.engine is not None:
        return system.engine(x, aux, fire, max_steps, status0)

    def cond(c):
        return (c.steps < max_steps) & (c.status == 0) & ~system.converged(c.info)

    c = fire_init(system, x, aux, fire, status0)
    c = jax.lax.while_loop(cond, lambda c: fire_step(system, fire, c, live=cond(c)), c)
    return _relaxed(system, c)


def relax_fixed(
    system: System, x: Any, aux: Any, fire: Fire, steps: int, status0: int | jax.Array = 0
) -> Relaxed:
    """Exactly ``steps`` FIRE steps as a ``lax.scan``: the relaxation reverse-mode autodiff
    can go through (a ``while_loop`` cannot).

    Each step is rematerialised (``jax.checkpoint``): the backward pass stores
    one carry per step, not the pair terms of every force evaluation. Steps
    after convergence go on (they only move the state by less than the
    tolerance); ``status`` gets ``NOT_CONVERGED`` if the last one is not
    converged, so a truncated relaxation is reported, not differentiated
    silently. The XLA loop always (never the engine).

    Args:
      system, x, aux, fire, status0: as :func:`relax`.
      steps: static number of steps.

    Returns:
      :class:`Relaxed` with ``steps`` steps.
    """
    body = jax.checkpoint(lambda c: fire_step(system, fire, c))
    c = fire_init(system, x, aux, fire, status0)
    c, _ = jax.lax.scan(lambda c, _: (body(c), None), c, length=steps)
    return _relaxed(system, c)


def relax_stages(
    system_at: Callable[..., System],
    finish: Callable[..., tuple[Any, Any]],
    x0: Any,
    aux0: Any,
    stages: jax.Array,
    fire: Fire,
    max_steps: int,
    status0: int | jax.Array = 0,
    mark: int | None = None,
    fixed_steps: int | None = None,
) -> Relaxed:
    """Relax through every stage of a schedule, each stage from rest at the previous one's end.

    The trajectory is that of one :func:`relax` per stage with ``finish``
    (e.g. a remap) after each; after a failure the remaining stages are
    skipped. Three ways to run it:

    - the scene's compiled engine (``system_at(...).engine`` set): a
      ``lax.scan`` of one engine call per stage; under ``vmap`` the engine
      relaxes each replica to its own end;
    - ``fixed_steps``: a ``lax.scan`` of :func:`relax_fixed` per stage, each
      stage rematerialised (for ``jax.grad``);
    - otherwise one ``while_loop`` of :func:`fire_step` in which a converged
      stage hands over to the next (its first iteration only evaluates the
      forces in the new stage): under ``vmap`` the replicas advance through
      their stages independently and a batch waits once for its slowest
      replica instead of once per stage.

    Args:
      system_at: ``(stage, x_start) -> System`` for one entry of ``stages``
        (``x_start``: coordinates at the start of that stage).
      finish: ``(x, aux) -> (x, aux)`` after each stage, also after a failed one.
      x0, aux0: start of the first stage.
      stages: per-stage schedule values, shape (S,).
      fire: traced FIRE step sizes.
      max_steps: static cap on FIRE steps per stage.
      status0: incoming status; nonzero skips everything.
      mark: static stage index whose end (after ``finish``) is returned as
        ``marked`` (default: the last stage).
      fixed_steps: static steps per stage for the differentiable scan.

    Returns:
      :class:`Relaxed`: steps summed over the stages, ``failed_stage`` the stage
      in which a failure appeared.
    """
    n_stages = stages.shape[0]
    mark = n_stages - 1 if mark is None else mark
    first = system_at(stages[0], x0)
    if first.engine is not None or fixed_steps is not None:
        return _stage_scan(
            system_at, finish, x0, aux0, stages, fire, max_steps, status0, mark, fixed_steps
        )
    return _stage_loop(system_at, finish, first, x0, aux0, stages, fire, max_steps, status0, mark)


def _stage_loop(system_at, finish, first, x0, aux0, stages, fire, max_steps, status0, mark):
    """:func:`relax_stages` as one ``while_loop`` of :func:`fire_step` (``first``: the System
    of the first stage), a converged stage handing over to the next."""
    n_stages = stages.shape[0]
    c = fire_init(first, x0, aux0, fire, status0)
    dt0, alpha0, zero = c.dt, c.alpha, c.n_pos
    # The first iteration, like every stage's first, evaluates without moving (the
    # forces above only give the carry its structure and catch a bad start).
    carry = (c, zero, zero, x0, x0, jnp.ones((), bool), jnp.zeros((), bool))

    def cond(carry):
        c, *_, done = carry
        return (c.status == 0) & ~done

    def body(carry):
        c, k, stage_start, x_start, marked, fresh, _ = carry
        system = system_at(stages[k], x_start)
        c = fire_step(system, fire, c, live=cond(carry), move=~fresh)
        converged = system.converged(c.info) & (c.status == 0)
        capped = (c.status == 0) & ~converged & (c.steps - stage_start >= max_steps)
        c = c._replace(
            status=c.status | jnp.where(capped, Status.NOT_CONVERGED.value, 0).astype(jnp.int32)
        )
        # A converged stage hands over: finish it, start the next from rest. (The
        # cond spares a single run the remap at every step; under vmap it is a select.)
        advance = converged & (k < n_stages - 1)
        x, aux = jax.lax.cond(advance, lambda t: finish(*t), lambda t: t, (c.x, c.aux))
        marked = _where(advance & (k == mark), x, marked)
        c = c._replace(x=x, aux=aux)
        rest = c._replace(v=system.velocity_like(x), dt=dt0, alpha=alpha0, n_pos=zero)
        return (
            _where(advance, rest, c),
            k + advance.astype(jnp.int32),
            jnp.where(advance, c.steps, stage_start),
            _where(advance, x, x_start),
            marked,
            advance,
            converged & (k == n_stages - 1),
        )

    c, k, _, _, marked, _, _ = jax.lax.while_loop(cond, body, carry)
    failed = jnp.where(c.status != 0, k, -1).astype(jnp.int32)
    x, aux = finish(c.x, c.aux)
    if mark == n_stages - 1:
        marked = x
    return Relaxed(x, aux, c.info, c.steps, c.status, failed, marked)


def _stage_scan(system_at, finish, x0, aux0, stages, fire, max_steps, status0, mark, fixed_steps):
    """:func:`relax_stages` as :func:`stage_scan` of one whole relaxation per stage (the
    engine's, or ``fixed_steps`` steps of :func:`relax_fixed`, each stage rematerialised)."""

    def relax_one(k, stage, x, aux, status, extra):
        system = system_at(stage, x)
        if fixed_steps is None:
            return system.engine(x, aux, fire, max_steps, status), extra
        return relax_fixed(system, x, aux, fire, fixed_steps, status), extra

    remat = fixed_steps is not None
    return stage_scan(relax_one, finish, x0, aux0, stages, status0, mark, remat)


def stage_scan(
    relax_one: Callable[..., tuple[Relaxed, Any]],
    finish: Callable[..., tuple[Any, Any]],
    x0: Any,
    aux0: Any,
    stages: jax.Array,
    status0: int | jax.Array = 0,
    mark: int | None = None,
    remat: bool = False,
    extra: Any = None,
) -> Relaxed:
    """The stages of a schedule as a ``lax.scan`` of one whole relaxation each, each from the
    previous one's end (finished), the remaining ones skipped after a failure.

    Args:
      relax_one: ``(k, stage, x, aux, status, extra) -> (Relaxed, extra)``: stage ``k``
        (traced int32) of value ``stage`` relaxed from ``x`` (nothing done for a nonzero
        ``status``); ``extra`` a solver's own state carried from stage to stage.
      finish: ``(x, aux) -> (x, aux)`` after each stage.
      x0, aux0: start of the first stage.
      stages: per-stage schedule values, shape (S,).
      status0: incoming status.
      mark: static stage whose end is returned as ``marked`` (default: the last).
      remat: rematerialise each stage (``jax.checkpoint``, for reverse-mode autodiff).
      extra: the first stage's ``extra`` (a pytree, or None).

    Returns:
      :class:`Relaxed` as :func:`relax_stages`.
    """
    mark = stages.shape[0] - 1 if mark is None else mark
    zero = jnp.zeros((), jnp.int32)
    blank = jax.eval_shape(lambda: relax_one(zero, stages[0], x0, aux0, status0, extra)[0].info)
    info0 = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), blank)

    def stage(c, k_stage):
        x, aux, info, steps, status, failed, marked, extra = c
        k, value = k_stage
        out, extra = relax_one(k, value, x, aux, status, extra)
        x, aux = finish(out.x, out.aux)
        ran = status == 0
        info = _where(ran, out.info, info)
        failed = jnp.where(ran & (out.status != 0), k, failed)
        marked = _where(k == mark, x, marked)
        return (x, aux, info, steps + out.steps, out.status, failed, marked, extra), None

    if remat:
        stage = jax.checkpoint(stage)
    init = (x0, aux0, info0, zero, jnp.asarray(status0, jnp.int32), zero - 1, x0, extra)
    ks = jnp.arange(stages.shape[0], dtype=jnp.int32)
    (x, aux, info, steps, status, failed, marked, _), _ = jax.lax.scan(stage, init, (ks, stages))
    return Relaxed(x, aux, info, steps, status, failed, marked)


def scan_cycles(
    cycle: Callable[..., tuple[Any, Any]],
    state: Any,
    aux: Any,
    status: int | jax.Array,
    cycles: int,
) -> tuple[Any, Any, jax.Array, Any]:
    """A protocol's chunk: ``lax.scan`` of ``cycle((state, aux, status), index)`` over
    ``cycles`` cycles (static).

    Returns:
      (state, aux, status, records), records stacked along a leading axis ``cycles``.
    """
    carry = (state, aux, jnp.asarray(status, jnp.int32))
    (state, aux, last), records = jax.lax.scan(cycle, carry, jnp.arange(cycles))
    return state, aux, last, records
