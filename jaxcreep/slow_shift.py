"""The slow-shift solver: the paper's dynamics with the disks relaxed adiabatically.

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
(the limit of the paper's protocol as its period grows, at any eta), and
``period = 0``, the strain held through the ramps and the stress restored at the
extremes only. The paper's own parameters (eta = 0.03, period = 1e4) sit between
the two (tau against the half period 5e3), closer to the second the larger the box.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import _checks, overdamped, relax
from .status import Status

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


class SlowShift(NamedTuple):
    """Traced parameters of the slow-shift solver.

    Attributes:
      shift_step: the largest strain change of one move of the shift (strain units).
      eta: the shift's feedback rate (the paper: 0.03).
      period: the duration of the two ramps of a cycle (time units at V0 = 1); each
        increment lasts ``period / (2 increments)``. ``inf``: the feedback to equilibrium
        at every increment; 0: the strain held through the ramps.
      time_tol: an increment of a ramp ends when the feedback's time left is below this
        fraction of the increment's time (an error of that order in how far the shift
        follows the feedback in one increment; the holds end on stress_tol alone).
      gradient_dt: None (the default): the disks relax at fixed shift by FIRE; a time step:
        by the paper's gradient flow instead (explicit Euler, unit mobility, until max |F|
        < force_tol, :func:`jaxcreep.overdamped.settle`; the XLA loop, for measuring what
        FIRE's inertia changes). Whether it is None is static.
    """

    shift_step: jax.Array
    eta: jax.Array
    period: jax.Array
    time_tol: jax.Array
    gradient_dt: jax.Array | None = None


#: The paper's eta and period, shared with the overdamped solver.
DEFAULTS = dict(
    shift_step=1e-3,
    eta=overdamped.DEFAULTS["eta"],
    period=overdamped.DEFAULTS["period"],
    time_tol=0.05,
)


def make_slow_shift(dtype=jnp.float64, **values) -> SlowShift:
    """Validated :class:`SlowShift`; unspecified fields take DEFAULTS (``gradient_dt``:
    None).

    Raises:
      ValueError: naming the parameter and its allowed range.
    """
    values = dict(values)
    gradient_dt = values.pop("gradient_dt", None)
    v = _checks.with_defaults(DEFAULTS, values)
    _checks.in_range("shift_step", v["shift_step"], 0.0, 0.1, lo_open=True)
    _checks.positive("eta", v["eta"])
    if not float(v["period"]) >= 0.0:  # inf is allowed; in_range names a negative or NaN
        _checks.in_range("period", v["period"], 0.0)
    if gradient_dt is not None:
        _checks.positive("gradient_dt", gradient_dt)
        gradient_dt = jnp.asarray(gradient_dt, dtype)
    _checks.in_range("time_tol", v["time_tol"], 0.0, 1.0, hi_open=True)
    return SlowShift(**{k: jnp.asarray(v[k], dtype) for k in DEFAULTS}, gradient_dt=gradient_dt)


def increment_time(slow: SlowShift, increments: int, hold):
    """The feedback's time in an increment: ``period / (2 increments)``, unbounded where
    ``hold`` (traced bool: an extreme of the cycle, held until nothing moves)."""
    return jnp.where(hold, jnp.inf, slow.period / (2 * increments))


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


def settle(
    relax_fixed,
    x0,
    aux0,
    sigma,
    stress_tol,
    step,
    rate,
    time,
    time_tol,
    moves,
    slope,
    guess,
    flow,
    status0,
):
    """Relax the disks at the shift of ``x0``, then move the shift along its feedback for
    ``time``.

    Args:
      relax_fixed: ``(x, aux, status) -> relax.Relaxed``: the disks relaxed at the shift
        of ``x`` (held there).
      x0, aux0: the start (a state with a ``shift`` field) and its neighbors.
      sigma, stress_tol: the stress to hold and the tolerance on it.
      step: the largest |change of the shift| of one move (length units).
      rate: eta, d(shift)/dt per unit of sigma - sigma_m.
      time: the feedback's time (``inf``: until |sigma_m - sigma| < stress_tol).
      time_tol: the fraction of a finite ``time`` that may be left at the end.
      moves: the moves allowed (traced int32).
      slope: the :class:`Slope` to start from (the last increment's, or the guess).
      guess: :func:`guessed_slope`: a measured slope is taken only within
        :data:`SLOPE_RANGE` of it.
      flow: the largest total |change of the shift| (length units); past it FLOWING.
      status0: incoming status; nonzero does nothing.

    Returns:
      (:class:`jaxcreep.relax.Relaxed`, the :class:`Slope` at the end): ``steps`` the FIRE
      steps of every relaxation; ``NOT_CONVERGED`` if the moves ran out first.
    """
    first = relax_fixed(x0, aux0, status0)
    time = jnp.asarray(time, step.dtype)
    value = jnp.asarray(slope.value, step.dtype)
    c = _Carry(first, sigma - first.info.sigma_m, value, time, 0 * moves, slope.measured)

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
        return (c.out.status == 0) & left(c) & (c.moves < moves)

    def body(c):
        d = jnp.clip(c.residual / c.slope * aim(c), -step, step)
        x = c.out.x._replace(shift=c.out.x.shift + d)
        out = relax_fixed(x, c.out.aux, c.out.status)
        residual = sigma - out.info.sigma_m
        measured = (c.residual - residual) / d
        elastic = (measured > guess / SLOPE_RANGE) & (measured < guess * SLOPE_RANGE)
        slope = jnp.where(elastic, measured, c.slope)
        spent = _time_spent(d, slope, c.residual, c.time, rate)
        flowing = jnp.abs(out.x.shift - x0.shift) > flow
        status = out.status | jnp.where(flowing, Status.FLOWING.value, 0).astype(jnp.int32)
        out = out._replace(steps=c.out.steps + out.steps, status=status)
        return _Carry(out, residual, slope, c.time - spent, c.moves + 1, c.measured | elastic)

    c = jax.lax.while_loop(cond, body, c)
    status = relax.final_status(c.out.status, ~left(c))
    failed = jnp.where(status != 0, 0, -1).astype(jnp.int32)
    out = c.out._replace(status=status, failed_stage=failed, marked=c.out.x)
    return out, Slope(c.slope, c.measured)
