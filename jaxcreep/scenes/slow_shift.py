"""The slow-shift solver: the paper's dynamics in the limit of a shift slow against the disks.

The paper moves the Lees-Edwards shift by ``d(shift)/dt = eta (sigma - sigma_m)``
while the disks relax by gradient flow with unit mobility. When the shift's
relaxation time (about ``l_y / (eta G)``, G the shear modulus) is long against
the disks', a plastic event runs at fixed strain and the feedback reloads the
stress afterwards; FIRE instead lets the shift slide with the event, under the
full stress imbalance and with inertia. This solver takes the slow-shift limit
exactly, on the quasistatic increments of the breathing schedule:

- the disks are relaxed at fixed shift (FIRE on the disks alone: the
  homogeneous System with ``fixed_shift``);
- the shift then moves toward ``sigma_m = sigma`` in the direction of the
  feedback, one move at a time, each at most ``shift_step`` in strain, the disks
  relaxed at the fixed new shift after each; the moves follow a safeguarded
  secant on ``sigma_m(shift)``, so an elastic branch is crossed in a few moves
  and a plastic event happens within one move of the strain where the
  slow-shift dynamics meets it;
- it stops at ``|sigma_m - sigma| < stress_tol`` with ``max |F| < force_tol``.

The limit does not depend on eta, which only sets its time scale. Which limit of
the paper's protocol is taken where is ``extremes``: 0 runs the feedback at every
increment (the period long against the shift's time), 1 holds the strain through
the ramps and runs it at the two extremes only (the period short against the
shift's time, the extremes held until nothing moves, as the paper's holds).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from .. import _checks, relax
from ..status import Status

#: The secant's first slope d sigma_m / d strain (the order of this model's shear modulus
#: at the paper's packing fraction, in V0 / r_min^2); only the first move of a relaxation
#: uses it, every later one the slope measured by the previous moves.
MODULUS_GUESS = 0.05

#: A move's measured slope replaces the current one only above this fraction of it: a
#: smaller or negative one is a stress drop (a plastic event), not the elastic slope.
SLOPE_KEEP = 0.25

#: Moves allowed beyond the flow limit's ``flow_strain / shift_step`` (the secant's own).
EXTRA_MOVES = 200


class SlowShift(NamedTuple):
    """Traced parameters of the slow-shift solver.

    Attributes:
      shift_step: the largest strain change of one move of the shift (strain units).
      extremes: 0: the feedback at every increment; 1: the strain held through the ramps
        and the feedback at the two extremes only.
    """

    shift_step: Any
    extremes: Any


DEFAULTS = dict(shift_step=1e-3, extremes=0)


def make_slow_shift(dtype=jnp.float64, **values) -> SlowShift:
    """Validated :class:`SlowShift`; unspecified fields take DEFAULTS.

    Raises:
      ValueError: naming the parameter and its allowed range.
    """
    v = _checks.with_defaults(DEFAULTS, values)
    _checks.in_range("shift_step", v["shift_step"], 0.0, 0.1, lo_open=True)
    _checks.choice("extremes", v["extremes"], (0, 1))
    return SlowShift(jnp.asarray(v["shift_step"], dtype), jnp.asarray(v["extremes"], jnp.int32))


def max_moves(flow_strain, shift_step):
    """Moves one relaxation may take: enough to reach the flow limit, and EXTRA_MOVES more."""
    return (jnp.ceil(flow_strain / shift_step) + EXTRA_MOVES).astype(jnp.int32)


def host_moves(flow_strain: float, shift_step: float) -> int:
    """:func:`max_moves` on the host (for messages)."""
    return math.ceil(flow_strain / shift_step) + EXTRA_MOVES


class _Carry(NamedTuple):
    out: Any  # the Relaxed of the last fixed-shift relaxation
    residual: Any  # sigma - sigma_m there
    slope: Any  # d sigma_m / d shift, > 0
    moves: Any


def settle(relax_fixed, x0, aux0, sigma, stress_tol, step, moves, slope, flow, status0):
    """Relax the disks at the shift of ``x0``, then move the shift until sigma_m = sigma.

    Args:
      relax_fixed: ``(x, aux, status) -> relax.Relaxed``: the disks relaxed at the shift
        of ``x`` (held there).
      x0, aux0: the start (a state with a ``shift`` field) and its neighbors.
      sigma, stress_tol: the stress to hold and the tolerance on it.
      step: the largest |change of the shift| of one move (length units).
      moves: the moves allowed (traced int32); 0: the fixed-shift relaxation only.
      slope: the first estimate of d sigma_m / d shift (> 0).
      flow: the largest total |change of the shift| (length units); past it FLOWING.
      status0: incoming status; nonzero does nothing.

    Returns:
      :class:`jaxcreep.relax.Relaxed`: ``steps`` the FIRE steps of every relaxation;
      ``NOT_CONVERGED`` if the moves ran out with the stress off by stress_tol or more.
    """
    first = relax_fixed(x0, aux0, status0)
    c = _Carry(first, sigma - first.info.sigma_m, jnp.asarray(slope, step.dtype), moves * 0)

    def cond(c):
        return (c.out.status == 0) & (jnp.abs(c.residual) >= stress_tol) & (c.moves < moves)

    def body(c):
        d = jnp.clip(c.residual / c.slope, -step, step)
        x = c.out.x._replace(shift=c.out.x.shift + d)
        out = relax_fixed(x, c.out.aux, c.out.status)
        residual = sigma - out.info.sigma_m
        measured = (c.residual - residual) / d
        slope = jnp.where(measured > SLOPE_KEEP * c.slope, measured, c.slope)
        flowing = jnp.abs(out.x.shift - x0.shift) > flow
        status = out.status | jnp.where(flowing, Status.FLOWING.value, 0).astype(jnp.int32)
        out = out._replace(steps=c.out.steps + out.steps, status=status)
        return _Carry(out, residual, slope, c.moves + 1)

    c = jax.lax.while_loop(cond, body, c)
    held = (moves == 0) | (jnp.abs(c.residual) < stress_tol)
    status = relax.final_status(c.out.status, held)
    failed = jnp.where(status != 0, 0, -1).astype(jnp.int32)
    return c.out._replace(status=status, failed_stage=failed, marked=c.out.x)
