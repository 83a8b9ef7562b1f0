"""The slow-shift relaxation: the paper's shift feedback with the disks relaxed adiabatically
(the algorithm of the solvers :class:`jaxcreep.solvers.SlowShift` and
:class:`jaxcreep.solvers.Quasistatic`).

The paper moves the Lees-Edwards shift by ``d(shift)/dt = eta (sigma - sigma_m)``
while the disks relax by gradient flow with unit mobility. The shift relaxes on
the time ``tau = l_y / (eta G)`` (G the shear modulus, about 0.3 here:
``benchmarks/results/shear_modulus.txt``; tau = 3e3 to 1.6e4 at eta = 0.03 for
N = 200 to 2000), far longer than the disks' slowest modes, so a plastic event
runs at fixed strain and the feedback reloads the stress afterwards; FIRE instead
lets the shift slide with the event, with inertia and a mobility ``l_x`` times the
disks'. This solver keeps the paper's shift dynamics and takes the disks to be
infinitely fast, on the quasistatic increments of the breathing schedule:

- at each increment the box jumps to the new phase and the disks are relaxed at
  fixed shift (FIRE on the disks alone: the homogeneous System with
  ``fixed_shift``);
- then the shift moves along its feedback for the increment's time,
  ``period / (2 increments)``, the disks relaxed at the fixed shift after every
  move. On an elastic branch of slope ``k = d sigma_m / d shift`` the feedback
  moves the shift by ``(r / k) (1 - exp(-eta k t))`` in a time t (r = sigma -
  sigma_m); each move goes there (the first of an increment, on a guessed slope, half
  as far), at most ``shift_step`` in strain, and is charged the time that it takes on the
  branch of the slope measured by it (all the time left where it went past the
  end, which a measured slope makes rare). So an elastic
  branch is crossed in a few moves, and a plastic event happens within one move of
  the strain where the adiabatic dynamics meets it;
- the two extremes of the cycle are held until nothing moves, as the paper's
  holds: there the time is unbounded and the moves go on until ``|sigma_m - sigma|
  < stress_tol`` with ``max |F| < force_tol``.

Its two limits: ``period = inf``, the feedback to equilibrium at every increment
(the limit of the paper's protocol as its period grows, at any eta: the quasistatic
solver), and ``period = 0``, the strain held through the ramps and the stress restored
at the extremes only. The paper gives eta = 0.03 and no period; at eta = 0.03 and the
period 1e4 (this package's choice) tau is comparable to the half period 5e3, so the
result sits between the two limits, closer to the second the larger the box.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from . import relax
from .status import Status

if TYPE_CHECKING:
    from .scene import ShiftFeedback

#: The secant's first slope d sigma_m / d strain, this model's shear modulus at the paper's
#: packing fraction (0.25 to 0.44, benchmarks/results/shear_modulus.txt); only the first
#: move of a relaxation uses it, every later one the slope measured by the moves before.
MODULUS_GUESS = 0.3

#: A move's measured slope is taken as the elastic slope only within this factor of the
#: guess (G from 0.3 / 8 to 0.3 x 8 V0 / r_min^2): a smaller or negative one is a stress drop
#: (a plastic event) in a move forward, a much larger one a stress drop in a move back.
SLOPE_RANGE = 8.0

#: Moves allowed beyond the flow limit's ``flow_strain / shift_step`` (the secant's own).
EXTRA_MOVES = 200


def increment_time(period, increments: int, hold):
    """The feedback's time in an increment: ``period / (2 increments)``, unbounded where
    ``hold`` (traced bool: an extreme of the cycle, held until nothing moves)."""
    return jnp.where(hold, jnp.inf, period / (2 * increments))


def max_moves(flow_strain, shift_step):
    """Moves one relaxation may take: enough to reach the flow limit, and EXTRA_MOVES more."""
    return (jnp.ceil(flow_strain / shift_step) + EXTRA_MOVES).astype(jnp.int32)


class Slope(NamedTuple):
    """The secant's slope d sigma_m / d shift, carried from one increment to the next.

    Attributes:
      value: the slope (> 0).
      measured: False while it is the guess (:data:`MODULUS_GUESS` / l_y).
    """

    value: Any
    measured: Any


def guessed_slope(ly, v0):
    """The guess of d sigma_m / d shift: :data:`MODULUS_GUESS` V0 / l_y."""
    return MODULUS_GUESS * v0 / ly


def first_slope(ly, v0) -> Slope:
    """The slope a cycle starts from: :func:`guessed_slope`, unmeasured."""
    return Slope(jnp.asarray(guessed_slope(ly, v0)), jnp.zeros((), bool))


class _Carry(NamedTuple):
    out: Any  # the Relaxed of the last fixed-shift relaxation
    tight: Any  # whether it went to force_tol
    residual: Any  # sigma - sigma_m there
    slope: Any  # d sigma_m / d shift, > 0
    time: Any  # the feedback's time left (inf in a hold)
    moves: Any
    measured: Any  # whether a move has measured the slope yet


def _time_spent(d, slope, residual, time_left, rate):
    """The time a move ``d`` of the shift takes on the elastic branch of ``slope`` from the
    stress ``residual`` (the branch's r -> r exp(-rate slope t)): all the time left where the
    move went as far as the branch allows, or past it; none where the time is unbounded."""
    part = d * slope / residual
    on_branch = (part > 0) & (part < 1)
    spent = jnp.where(on_branch, -jnp.log1p(-jnp.where(on_branch, part, 0.0)), jnp.inf)
    return jnp.where(jnp.isinf(time_left), 0.0, jnp.minimum(spent / (rate * slope), time_left))


def _secant(before, after, d, moving, guess, slope):
    """The slope ``d sigma_m / d shift`` a move ``d`` measured (the residual ``before`` ->
    ``after``) where it was a move and elastic (within :data:`SLOPE_RANGE` of ``guess``),
    else ``slope``; and whether it was."""
    measured = (before - after) / jnp.where(moving, d, 1.0)
    elastic = moving & (measured > guess / SLOPE_RANGE) & (measured < guess * SLOPE_RANGE)
    return jnp.where(elastic, measured, slope), elastic


class Moves(Protocol):
    """What :func:`settle` reads of its solver (:class:`jaxcreep.solvers.SlowShift`): the
    largest strain ``shift_step`` of one move, the feedback rate ``eta`` and ``time_tol``,
    the fraction of a finite time that may be left at the end, and ``move_tol``: the
    disks relaxed after a move only to max |F| < move_tol |sigma - sigma_m| (the stress
    still to restore before the move), never below force_tol; 0: to force_tol."""

    @property
    def shift_step(self) -> jax.Array: ...

    @property
    def eta(self) -> jax.Array: ...

    @property
    def time_tol(self) -> jax.Array: ...

    @property
    def move_tol(self) -> jax.Array: ...


def settle(
    relax_fixed: Callable[..., relax.Relaxed],
    x0: Any,
    aux0: Any,
    feedback: ShiftFeedback,
    moves: Moves,
    time: jax.Array,
    slope: Slope,
    status0: int | jax.Array = 0,
) -> tuple[relax.Relaxed, Slope]:
    """Relax the disks at the shift of ``x0``, then move the shift along its feedback for
    ``time``.

    Args:
      relax_fixed: ``(x, aux, status, force_tol) -> relax.Relaxed``: the disks relaxed at
        the shift of ``x`` (held there) until max |F| < force_tol (None: the scene's).
      x0, aux0: the start (a state with a ``shift`` field) and its neighbors.
      feedback: the scene's :class:`jaxcreep.scene.ShiftFeedback` (the stress to hold, its
        tolerance, l_y, the flow limit).
      moves: the solver's move settings (:class:`Moves`).
      time: the feedback's time (``inf``: until |sigma_m - sigma| < stress_tol).
      slope: the :class:`Slope` to start from (the last increment's, or the guess); a
        measured slope is taken only within :data:`SLOPE_RANGE` of :func:`guessed_slope`.
      status0: incoming status; nonzero does nothing.

    Returns:
      (:class:`jaxcreep.relax.Relaxed`, the :class:`Slope` at the end): ``steps`` the FIRE
      steps of every relaxation; ``NOT_CONVERGED`` if the moves (:func:`max_moves`) ran
      out first, FLOWING past the flow limit.
    """
    sigma, stress_tol, force_tol = feedback.sigma, feedback.stress_tol, feedback.force_tol
    rate, time_tol = moves.eta, moves.time_tol
    step = moves.shift_step * feedback.length
    most = max_moves(feedback.flow_strain, moves.shift_step)
    guess = guessed_slope(feedback.length, feedback.v0)
    flow = feedback.flow_strain * feedback.length
    first = relax_fixed(x0, aux0, status0, None)
    time, value = jnp.asarray(time, step.dtype), jnp.asarray(slope.value, step.dtype)
    residual, tight = sigma - first.info.sigma_m, jnp.ones((), bool)
    c = _Carry(first, tight, residual, value, time, 0 * most, slope.measured)

    def reach(c):
        """The part of the way to sigma_m = sigma the time left covers on the branch."""
        return -jnp.expm1(-rate * c.slope * c.time)

    def aim(c):
        """The part of that way the next move goes: all of it once the slope is measured;
        before, half (the guessed slope must not carry the move past where the time ends)."""
        return jnp.where(c.measured, 1.0, 0.5) * reach(c)

    def left(c):  # the stress the feedback would still restore, and time for it
        enough = (c.time > time_tol * time) | jnp.isinf(time)
        return (jnp.abs(c.residual) * reach(c) >= stress_tol) & enough

    def cond(c):
        return (c.out.status == 0) & (left(c) | ~c.tight) & (c.moves < most)

    def body(c):
        # A move while stress is left to restore; else (a loose last relaxation) the disks
        # relaxed to force_tol where they are.
        moving = left(c)
        d = jnp.where(moving, jnp.clip(c.residual / c.slope * aim(c), -step, step), 0.0)
        loose = jnp.maximum(force_tol, moves.move_tol * jnp.abs(c.residual))
        tol = jnp.where(moving, loose, force_tol)
        x = c.out.x._replace(shift=c.out.x.shift + d)
        out = relax_fixed(x, c.out.aux, c.out.status, tol)
        residual = sigma - out.info.sigma_m
        slope, elastic = _secant(c.residual, residual, d, moving, guess, c.slope)
        spent = jnp.where(moving, _time_spent(d, slope, c.residual, c.time, rate), 0.0)
        flowing = jnp.abs(out.x.shift - x0.shift) > flow
        status = out.status | jnp.where(flowing, Status.FLOWING.value, 0).astype(jnp.int32)
        out = out._replace(steps=c.out.steps + out.steps, status=status)
        left_time, known = c.time - spent, c.measured | elastic
        return _Carry(out, tol <= force_tol, residual, slope, left_time, c.moves + 1, known)

    c = jax.lax.while_loop(cond, body, c)
    status = relax.final_status(c.out.status, ~left(c))
    failed = jnp.where(status != 0, 0, -1).astype(jnp.int32)
    out = c.out._replace(status=status, failed_stage=failed, marked=c.out.x)
    return out, Slope(c.slope, c.measured)
