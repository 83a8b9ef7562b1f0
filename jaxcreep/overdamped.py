"""The paper's dynamics for the homogeneous scene: overdamped motion under a constant-rate box.

Explicit Euler for ``dr_i/dt = F_i`` and the Lees-Edwards feedback
``d(shift)/dt = eta (sigma - sigma_m)`` (the shift in the reference frame of
:mod:`jaxcreep.boxes`), while the box breathes at a constant rate: the phase
of the deformation goes 0 -> 1 -> 0 linearly over one ``period``. This is the
alternative to the quasistatic FIRE solver of
:mod:`jaxcreep.scenes.homogeneous`, on the same scene functions; whether the
two reach the same creep rate is a question of the period, not an assumption.

Euler is stable only for ``dt < 2 / lambda_max`` (Hessian of U in real
positions); :func:`check_time_step` estimates lambda_max by power iteration
and refuses a larger step.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import _checks, boxes, disks, hessian
from .scenes import homogeneous as hom

#: Fraction of the explicit-Euler bound 2 / lambda_max a time step may use
#: (lambda_max grows with compression during a cycle; the estimate is from below).
STABILITY_MARGIN = 0.8


class Dynamics(NamedTuple):
    """Traced parameters of the overdamped solver.

    Attributes:
      eta: feedback rate of the shift (the paper: 0.03).
      dt: Euler time step (time units at V0 = 1).
      period: duration of one breathing cycle.
    """

    eta: Any
    dt: Any
    period: Any


def make_dynamics(eta=0.03, dt=0.1, period=1e4, dtype=jnp.float64) -> Dynamics:
    """Validated :class:`Dynamics`.

    Raises:
      ValueError: naming the parameter and its allowed range.
    """
    _checks.positive("eta", eta)
    _checks.positive("dt", dt)
    _checks.in_range("period", period, 2.0 * float(dt), lo_open=True)
    return Dynamics(*(jnp.asarray(v, dtype) for v in (eta, dt, period)))


@jax.jit
def _largest_eigenvalue(s, nbrs, box, radii, v0, key):
    # One compiled program for every call (a lambda jitted per call would recompile).
    hvp = hessian.pair_hvp(s, nbrs, box, radii, v0)
    return hessian.max_eigenvalue(hvp, s.shape, key, 1e-6, 5000)


def stability_bound(state, nb, packing, params, key=None) -> float:
    """2 / lambda_max of the Hessian at ``state`` in the square box (power iteration).

    Raises:
      RuntimeError: if the power iteration does not converge.
    """
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    key = jax.random.PRNGKey(0) if key is None else key
    est = _largest_eigenvalue(state.s, nb.nbrs, box, packing.radii, params.v0, key)
    if not bool(est.converged):
        raise RuntimeError("lambda_max: power iteration did not converge in 5000 products")
    return 2.0 / abs(float(est.value))


def check_time_step(state, nb, packing, params, dynamics: Dynamics) -> float:
    """Refuse ``dynamics.dt`` above ``STABILITY_MARGIN`` times the Euler bound; return the bound.

    Raises:
      ValueError: naming dt, the bound and lambda_max.
    """
    bound = stability_bound(state, nb, packing, params)
    allowed = STABILITY_MARGIN * bound
    if float(dynamics.dt) > allowed:
        raise ValueError(
            f"dt must be <= {allowed:.4g} here ({STABILITY_MARGIN} x the explicit-Euler bound "
            f"2/lambda_max = {bound:.4g}, lambda_max = {2 / bound:.4g} by power iteration); "
            f"got {float(dynamics.dt):.4g}: lower dt"
        )
    return bound


def _phase(t, period):
    """Triangle wave 0 -> 1 -> 0 over one period."""
    return 1.0 - jnp.abs(1.0 - 2.0 * t / period)


def _cycle(carry, index, packing, params, dynamics, config, active):
    state, nb, status = carry
    n_steps = jnp.round(dynamics.period / dynamics.dt).astype(jnp.int32)
    shift0 = state.shift
    skip = (index >= active) | (status != 0)

    def body(c):
        k, x, nb, status, info = c
        t = (k + 1).astype(x[0].dtype) * dynamics.dt
        scale = 1.0 + params.delta * _phase(t, dynamics.period)
        system = hom._system(packing, params, scale, shift0, config)
        nb = system.refresh(x, nb)
        (f, _), info = system.forces(x, nb)
        dx = (dynamics.dt * f, dynamics.dt * dynamics.eta * (params.sigma - info.sigma_m))
        x = system.displace(x, dx)
        status = status | system.failure(x, (state.s, shift0), info, nb)
        return k + 1, x, nb, status, info

    def cond(c):
        return (c[0] < n_steps) & (c[3] == 0)

    info0 = hom.Info(*(jnp.zeros((), state.s.dtype) for _ in range(3)), jnp.ones((), bool))
    init = (jnp.zeros((), jnp.int32), (state.s, state.shift), nb, status, info0)
    k, x, nb, new_status, info = jax.lax.while_loop(lambda c: cond(c) & ~skip, body, init)
    x, nb, wraps = hom._finish(packing)(x, nb, state.wraps)
    state = hom.ShearState(x[0], x[1], wraps)
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    record = hom.CycleRecord(
        strain=boxes.strain(state.shift, state.wraps, packing.lengths),
        stress=info.sigma_m,
        energy=info.energy,
        status=new_status,
        steps=k,
        failed_increment=jnp.where((new_status != 0) & (status == 0), k, -1),
        positions=boxes.cartesian(state.s, box),
        shift=state.shift,
    )
    return (state, nb, new_status), record


@functools.partial(jax.jit, static_argnames=("config", "cycles"))
def run_cycles(state, nb, packing, params, dynamics: Dynamics, config, cycles: int, active=None):
    """Overdamped breathing cycles, compiled as one ``lax.scan`` (cf. the quasistatic one).

    Args:
      state, nb, packing, params: as :func:`jaxcreep.scenes.homogeneous.run_cycles`
        (``params.force_tol`` and ``stress_tol`` are unused here).
      dynamics: traced eta, dt, period; the caller checks dt with
        :func:`check_time_step`.
      config: static structure.
      cycles: compiled number of cycles (static); ``active`` as in the quasistatic one.

    Returns:
      (state, nb, status, records); ``records.failed_increment`` is the Euler
      step at which a failure appeared, ``records.steps`` the steps done.
    """
    active = cycles if active is None else active
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    nb = disks.rebuild(state.s, nb, box)
    body = functools.partial(
        _cycle, packing=packing, params=params, dynamics=dynamics, config=config, active=active
    )
    (state, nb, status), records = jax.lax.scan(
        body, (state, nb, jnp.zeros((), jnp.int32)), jnp.arange(cycles)
    )
    return state, nb, status, records
