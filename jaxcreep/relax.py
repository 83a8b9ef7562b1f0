"""Quasistatic relaxation: FIRE 2.0 on generalized coordinates, as one ``while_loop``.

The minimiser knows nothing about disks or boxes. A scene supplies a
:class:`System` of pure functions over its own coordinate pytree ``x`` and a
neighbor pytree ``aux``; FIRE moves ``x`` by real-space steps and stops when
the scene says the state is converged, when it reports a failure bit
(:mod:`jaxcreep.status`), or after ``max_steps`` force evaluations.
:func:`relax_stages` strings together relaxations that run to their end in one
call (a compiled kernel, :mod:`jaxcreep.native`) instead.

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
#: The constants above by the names a compiled FIRE takes them (:mod:`jaxcreep.native`).
FIRE_CONSTANTS = dict(
    n_delay=N_DELAY, f_inc=F_INC, f_dec=F_DEC, alpha_start=ALPHA_START, f_alpha=F_ALPHA
)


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
      failure: ``(x, x0, info, aux) -> int32`` status bits (0 = fine).
      velocity_like: ``x -> zeros`` shaped like the forces.
    """

    forces: Callable
    displace: Callable
    refresh: Callable
    converged: Callable
    failure: Callable
    velocity_like: Callable


class FireParams(NamedTuple):
    """Traced FIRE step sizes (time units of the overdamped model, mass 1)."""

    dt_start: Any
    dt_max: Any


def fire_params(dt_max, v0) -> FireParams:
    """FIRE steps for contact stiffness ~V0: dt_max V0^-1/2, starting at a quarter of it."""
    dt = dt_max / jnp.sqrt(v0)
    return FireParams(0.25 * dt, dt)


class Relaxed(NamedTuple):
    """Outcome of one relaxation: final coordinates, neighbors, info, cost, status."""

    x: Any
    aux: Any
    info: Any
    steps: jax.Array
    status: jax.Array


def tree_dot(a, b):
    """Sum of ``vdot`` over the leaves of two pytrees of one structure (a scalar)."""
    return sum(jnp.vdot(u, w) for u, w in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def _axpy(alpha, x, y):
    return jax.tree.map(lambda u, w: alpha * u + w, x, y)


def _fire_update(f, v, dt, alpha, n_pos, params: FireParams):
    """One FIRE 2.0 velocity update; returns the displacement and the new (v, dt, alpha, n_pos).

    On P <= 0 it steps half a step back and stops (FIRE 2.0); the step back and
    the new step are returned as one displacement.
    """
    power = tree_dot(f, v)
    up = power > 0
    n_pos = jnp.where(up, n_pos + 1, 0)
    grow = up & (n_pos > N_DELAY)
    dt_new = jnp.where(grow, jnp.minimum(dt * F_INC, params.dt_max), jnp.where(up, dt, dt * F_DEC))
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


def _fire_start(system: System, x0, aux0, params: FireParams, status0):
    aux = system.refresh(x0, aux0)
    f, info = system.forces(x0, aux, True)
    status = jnp.asarray(status0, jnp.int32) | system.failure(x0, x0, info, aux)
    v = system.velocity_like(x0)
    dt0 = jnp.asarray(params.dt_start, dtype=jnp.result_type(params.dt_start))
    return (x0, v, f, info, aux, dt0, jnp.asarray(ALPHA_START, dt0.dtype), 0, 0, status)


def _fire_step(system: System, params: FireParams, x0, running=None):
    """One FIRE step on the carry (x, v, f, info, aux, dt, alpha, n_pos, steps, status).

    ``running`` (the loop's condition on the carry) tells the forces where the
    step is discarded; without it every step is live.
    """

    def body(c):
        live = True if running is None else running(c)
        x, v, f, info, aux, dt, alpha, n_pos, steps, status = c
        dx, v, dt, alpha, n_pos = _fire_update(f, v, dt, alpha, n_pos, params)
        x = system.displace(x, dx)
        aux = system.refresh(x, aux)
        f, info = system.forces(x, aux, live)
        status = status | system.failure(x, x0, info, aux)
        return (x, v, f, info, aux, dt, alpha, n_pos, steps + 1, status)

    return body


def final_status(status, converged):
    """A relaxation's status bits with ``NOT_CONVERGED`` where it stopped unconverged and
    without another failure (the step cap)."""
    hit_cap = (status == 0) & ~converged
    return status | jnp.where(hit_cap, Status.NOT_CONVERGED.value, 0).astype(jnp.int32)


def _fire_result(system: System, c) -> Relaxed:
    x, _, _, info, aux, _, _, _, steps, status = c
    return Relaxed(x, aux, info, steps, final_status(status, system.converged(info)))


def fire_relax(system: System, x0, aux0, params: FireParams, max_steps: int, status0=0) -> Relaxed:
    """Relax ``x0`` with FIRE until converged, failed, or ``max_steps`` steps.

    A nonzero ``status0`` skips the relaxation (a protocol that already failed
    keeps its state).

    Args:
      system: the scene's functions.
      x0: initial coordinates pytree.
      aux0: neighbor pytree.
      params: traced step sizes.
      max_steps: static cap on force evaluations.
      status0: incoming status bits.

    Returns:
      :class:`Relaxed`; ``status`` has ``NOT_CONVERGED`` if the cap was hit.
    """

    def cond(c):
        info, steps, status = c[3], c[8], c[9]
        return (steps < max_steps) & (status == 0) & ~system.converged(info)

    carry = _fire_start(system, x0, aux0, params, status0)
    body = _fire_step(system, params, x0, cond)
    return _fire_result(system, jax.lax.while_loop(cond, body, carry))


def fire_scan(system: System, x0, aux0, params: FireParams, steps: int, status0=0) -> Relaxed:
    """Exactly ``steps`` FIRE steps as a ``lax.scan``: the relaxation reverse-mode autodiff
    can go through (a ``while_loop`` cannot).

    Each step is rematerialised (``jax.checkpoint``): the backward pass stores
    one carry per step, not the pair terms of every force evaluation. Steps
    after convergence go on (they only move the state by less than the
    tolerance); ``status`` gets ``NOT_CONVERGED`` if the last one is not
    converged, so a truncated relaxation is reported, not differentiated
    silently.

    Args:
      system, x0, aux0, params, status0: as :func:`fire_relax`.
      steps: static number of steps.

    Returns:
      :class:`Relaxed` with ``steps`` steps.
    """
    body = jax.checkpoint(_fire_step(system, params, x0))
    carry = _fire_start(system, x0, aux0, params, status0)
    carry, _ = jax.lax.scan(lambda c, _: (body(c), None), carry, length=steps)
    return _fire_result(system, carry)


class Staged(NamedTuple):
    """Outcome of :func:`fire_stages`: the state after the last stage and what it cost.

    Attributes:
      x, aux, extra: coordinates, neighbors and the scene's extra state at the end.
      info: the scene's info at the final equilibrium (last stage).
      steps: FIRE steps summed over the stages.
      status: status bits (0: every stage converged).
      failed_stage: the stage that failed, or -1.
    """

    x: Any
    aux: Any
    extra: Any
    info: Any
    steps: jax.Array
    status: jax.Array
    failed_stage: jax.Array


def fire_stages(
    system_at: Callable,
    finish: Callable,
    x0,
    aux0,
    extra0,
    stages,
    params: FireParams,
    max_steps: int,
    status0=0,
) -> Staged:
    """Relax through every stage of a schedule in one ``while_loop`` of FIRE steps.

    The same trajectory as one :func:`fire_relax` per stage, written as a
    single loop in which a stage that converges hands over to the next one
    (its first iteration only evaluates the forces in the new stage, as
    :func:`fire_relax` does before its loop). Under ``vmap`` the replicas
    then advance through their stages independently, and a batch waits once
    for its slowest replica instead of once per stage.

    Args:
      system_at: ``(stage, x_start) -> System`` for one entry of ``stages``
        (``x_start``: coordinates at the start of that stage).
      finish: ``(x, aux, extra) -> (x, aux, extra)`` applied after each stage
        (e.g. a remap), also after a failed one.
      x0, aux0, extra0: start of the first stage.
      stages: per-stage schedule values, shape (S,).
      params: traced FIRE step sizes.
      max_steps: static cap on FIRE steps per stage.
      status0: incoming status; nonzero skips everything.

    Returns:
      :class:`Staged`.
    """
    n_stages = stages.shape[0]
    system = system_at(stages[0], x0)
    aux = system.refresh(x0, aux0)
    f, info = system.forces(x0, aux, True)
    status = jnp.asarray(status0, jnp.int32) | system.failure(x0, x0, info, aux)
    dt0 = jnp.asarray(params.dt_start, dtype=jnp.result_type(params.dt_start))
    alpha0 = jnp.asarray(ALPHA_START, dt0.dtype)
    zero = jnp.zeros((), jnp.int32)
    v0 = system.velocity_like(x0)
    carry = dict(
        k=zero, x=x0, v=v0, f=f, info=info, aux=aux, extra=extra0, dt=dt0, alpha=alpha0,
        n_pos=zero, stage_steps=zero, steps=zero, status=status, x_start=x0,
        fresh=jnp.ones((), bool), done=jnp.zeros((), bool),
    )  # fmt: skip
    # The first iteration, like every stage's first, evaluates without moving (the
    # forces above only give the carry its structure and catch a bad start).

    def cond(c):
        return (c["status"] == 0) & ~c["done"]

    def body(c):
        system = system_at(stages[c["k"]], c["x_start"])
        fresh = c["fresh"]
        dx, v, dt, alpha, n_pos = _fire_update(
            c["f"], c["v"], c["dt"], c["alpha"], c["n_pos"], params
        )
        keep = lambda old, new: jax.tree.map(lambda a, b: jnp.where(fresh, a, b), old, new)  # noqa: E731
        dx = keep(jax.tree.map(jnp.zeros_like, dx), dx)
        v, dt, alpha, n_pos = keep((c["v"], c["dt"], c["alpha"], c["n_pos"]), (v, dt, alpha, n_pos))
        x = system.displace(c["x"], dx)
        x = keep(c["x"], x)
        aux = system.refresh(x, c["aux"])
        f, info = system.forces(x, aux, cond(c))
        status = c["status"] | system.failure(x, c["x_start"], info, aux)
        moved = jnp.where(fresh, 0, 1).astype(jnp.int32)
        stage_steps = c["stage_steps"] + moved
        converged = system.converged(info) & (status == 0)
        capped = (status == 0) & ~converged & (stage_steps >= max_steps)
        status = status | jnp.where(capped, Status.NOT_CONVERGED.value, 0).astype(jnp.int32)
        last = c["k"] == n_stages - 1
        # A converged stage hands over: finish it, start the next from rest. (The
        # cond spares a single run the remap at every step; under vmap it is a select.)
        advance = converged & ~last
        x, aux, extra = jax.lax.cond(
            advance, lambda t: finish(*t), lambda t: t, (x, aux, c["extra"])
        )
        pick = lambda old, new: jax.tree.map(lambda a, b: jnp.where(advance, b, a), old, new)  # noqa: E731
        return dict(
            k=c["k"] + advance.astype(jnp.int32),
            x=x,
            v=pick(v, system.velocity_like(x)),
            f=f,
            info=info,
            aux=aux,
            extra=extra,
            dt=pick(dt, dt0),
            alpha=pick(alpha, alpha0),
            n_pos=pick(n_pos, zero),
            stage_steps=pick(stage_steps, zero),
            steps=c["steps"] + moved,
            status=status,
            x_start=pick(c["x_start"], x),
            fresh=advance,
            done=converged & last,
        )

    c = jax.lax.while_loop(cond, body, carry)
    failed = jnp.where(c["status"] != 0, c["k"], -1).astype(jnp.int32)
    x, aux, extra = finish(c["x"], c["aux"], c["extra"])
    return Staged(x, aux, extra, c["info"], c["steps"], c["status"], failed)


def relax_stages(relax_one: Callable, finish: Callable, x0, aux0, extra0, stages, status0=0):
    """Relax through every stage of a schedule, one whole relaxation per stage (a ``lax.scan``).

    What :func:`fire_stages` computes, for a relaxation that runs to the end in
    one call (a compiled kernel, :mod:`jaxcreep.native`): each stage starts
    from rest at the previous stage's end, ``finish`` follows every stage, and
    after a failure the remaining stages are skipped. Under ``vmap`` such a
    kernel relaxes each replica to its own end, so nothing waits for the
    slowest replica.

    Args:
      relax_one: ``(stage, x, aux, status_in) -> Relaxed`` for one entry of
        ``stages`` from ``x`` (a nonzero ``status_in`` takes no step).
      finish, x0, aux0, extra0, stages, status0: as :func:`fire_stages`.

    Returns:
      :class:`Staged`; ``info`` is that of the last stage run.
    """
    blank = jax.eval_shape(lambda: relax_one(stages[0], x0, aux0, status0).info)
    info0 = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), blank)

    def stage(c, k_stage):
        x, aux, extra, info, steps, status, failed = c
        k, value = k_stage
        out = relax_one(value, x, aux, status)
        x, aux, extra = finish(out.x, out.aux, extra)
        ran = status == 0
        info = jax.tree.map(lambda new, old: jnp.where(ran, new, old), out.info, info)
        failed = jnp.where(ran & (out.status != 0), k, failed)
        return (x, aux, extra, info, steps + out.steps, out.status, failed), None

    zero = jnp.zeros((), jnp.int32)
    init = (x0, aux0, extra0, info0, zero, jnp.asarray(status0, jnp.int32), zero - 1)
    ks = jnp.arange(stages.shape[0], dtype=jnp.int32)
    (x, aux, extra, info, steps, status, failed), _ = jax.lax.scan(stage, init, (ks, stages))
    return Staged(x, aux, extra, info, steps, status, failed)


#: Status bit meaning "do nothing" (a cycle past a chunk's active length); never reported.
SKIP = 1 << 30


def scan_cycles(cycle: Callable, state, aux, status, cycles: int):
    """A protocol's chunk: ``lax.scan`` of ``cycle((state, aux, status), index)`` over
    ``cycles`` cycles (static).

    Returns:
      (state, aux, status, records), records stacked along a leading axis ``cycles``.
    """
    carry = (state, aux, jnp.asarray(status, jnp.int32))
    (state, aux, status), records = jax.lax.scan(cycle, carry, jnp.arange(cycles))
    return state, aux, status, records


class Stages(NamedTuple):
    """Outcome of one cycle of quasistatic stages.

    Attributes:
      state, aux: after the last stage.
      status: OR of the stages' status bits.
      steps: FIRE steps summed over the stages.
      failed_stage: first stage with a nonzero status, or -1.
      per_stage: what ``relax_stage`` reported for each stage (leading axis).
    """

    state: Any
    aux: Any
    status: jax.Array
    steps: jax.Array
    failed_stage: jax.Array
    per_stage: Any


def run_stages(relax_stage: Callable, state, aux, stages, status, active) -> Stages:
    """Relax through the stages of one cycle (a ``lax.scan``), tracking failures.

    Args:
      relax_stage: ``(state, aux, stage, status_in) -> (state, aux, report,
        steps, status)``; a nonzero ``status_in`` must skip the work.
      state, aux: at the start of the cycle.
      stages: per-stage schedule values, leading axis = stages.
      status: incoming status (nonzero: the protocol already failed).
      active: whether this cycle runs at all (False: a padding cycle of a
        chunk, skipped with the internal SKIP bit).

    Returns:
      :class:`Stages`.
    """
    skip = jnp.where(active, 0, SKIP).astype(jnp.int32)

    def body(c, k_stage):
        state, aux, status, steps, failed_at = c
        k, stage = k_stage
        state, aux, report, n_steps, new_status = relax_stage(state, aux, stage, status | skip)
        new_status = new_status & ~SKIP
        failed_at = jnp.where((failed_at < 0) & (new_status != 0) & (status == 0), k, failed_at)
        return (state, aux, new_status, steps + n_steps, failed_at), report

    n = jax.tree.leaves(stages)[0].shape[0]
    init = (state, aux, status, jnp.zeros((), jnp.int32), jnp.full((), -1, jnp.int32))
    (state, aux, status, steps, failed_at), per_stage = jax.lax.scan(
        body, init, (jnp.arange(n, dtype=jnp.int32), stages)
    )
    return Stages(state, aux, status, steps, failed_at, per_stage)
