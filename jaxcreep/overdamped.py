"""The paper's dynamics: explicit-Euler overdamped motion while the particles breathe at a
constant rate.

``dx/dt = rate(x)``: for disks ``dr_i/dt = F_i`` (unit mobility); the
homogeneous scene adds the Lees-Edwards feedback ``d(shift)/dt = eta (sigma -
sigma_m)``. The breathing phase goes 0 -> 1 -> 0 linearly over one
``period`` (a triangle wave). The integrator knows nothing about scenes: a
scene hands it its :class:`jaxcreep.relax.System` at a phase and the map from
forces to rates, as it hands FIRE its System for the quasistatic solver.
Whether the two solvers reach the same creep rate is a question of the
period, measured in ``benchmarks/error_vs_runtime.py``, not an assumption.

Euler is stable only for ``dt < 2 / lambda_max`` (Hessian of the pair energy
in real positions); :func:`jaxcreep.hessian.stability_bound` estimates lambda_max by
power iteration and :func:`check_time_step` refuses a larger step.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from . import relax
from .status import Status

#: Fraction of the explicit-Euler bound 2 / lambda_max a time step may use
#: (lambda_max grows with compression during a cycle; the estimate is at its start).
STABILITY_MARGIN = 0.8

#: The longest hold at an extreme by default (time units): far past any settling measured.
LONGEST_HOLD = 1e6

#: Consecutive growing overshoots (see :func:`_overshoots`) after which a cycle
#: stops as UNSTABLE. A growing period-2 mode overshoots at every step; a
#: stable flow only at isolated steps (reversal of the breathing, plastic events).
UNSTABLE_RUN = 20


def check_points(dt: float | jax.Array, scene, points) -> None:
    """:func:`check_time_step` at every point of ``points``, each ``(state, nb, packing,
    params)`` against ``scene.euler_bound`` there.

    Raises:
      ValueError: as :func:`check_time_step`.
    """
    for state, nb, packing, params in points:
        check_time_step(dt, scene.euler_bound(state, nb, packing, params))


def check_time_step(dt: float | jax.Array, bound: float) -> None:
    """Refuse ``dt`` above ``STABILITY_MARGIN`` times the Euler bound ``bound``.

    Raises:
      ValueError: naming dt, the bound and lambda_max.
    """
    allowed = STABILITY_MARGIN * bound
    if float(dt) > allowed:
        raise ValueError(
            f"dt must be <= {allowed:.4g} here ({STABILITY_MARGIN} x the explicit-Euler bound "
            f"2/lambda_max = {bound:.4g}, lambda_max = {2 / bound:.4g} by power iteration); "
            f"got {float(dt):.4g}: lower dt (it scales as 1/V0)"
        )


class Timing(Protocol):
    """What the integrator reads of its solver (:class:`jaxcreep.solvers.Overdamped`): the
    Euler time step ``dt``, the ``period`` of the two ramps of a cycle and the longest
    ``hold`` at an extreme (time units at V0 = 1, unit mobility)."""

    @property
    def dt(self) -> jax.Array: ...

    @property
    def period(self) -> jax.Array: ...

    @property
    def hold(self) -> jax.Array: ...


def cycle_steps(dynamics: Timing) -> jax.Array:
    """Euler steps of one cycle, round(period / dt), an even int32 (two equal halves)."""
    half = jnp.maximum(jnp.round(0.5 * dynamics.period / dynamics.dt), 1.0)
    return 2 * half.astype(jnp.int32)


class Euler(NamedTuple):
    """Result of one integrated cycle.

    Attributes:
      x, aux, info: coordinates, neighbors and the scene's info at the end.
      half: coordinates at the top of the cycle (phase 1).
      steps: Euler steps done.
      status: status bits (0 = fine).
      failed_step: the step at which a failure appeared, -1 if none.
    """

    x: Any
    aux: Any
    info: Any
    half: Any
    steps: Any
    status: Any
    failed_step: Any


class _Carry(NamedTuple):
    """State of the Euler loops: ramp steps ``k``, coordinates, neighbors, status bits, the
    last info and rate, the run of growing overshoots, and the steps spent in holds."""

    k: Any
    x: Any
    aux: Any
    status: Any
    info: Any
    rate: Any
    overshoots: Any
    held: Any


def _step(dynamics, rate, c: _Carry, system, live, stop_if=None):
    """Forces at x, then x moved by dt times the rate, unless ``stop_if(info)`` (then x
    stays: the state has converged); returns the carry and whether it stopped."""
    aux = system.refresh(c.x, c.aux)
    f, info = system.forces(c.x, aux, live)
    r = rate(f, info)
    moved = system.displace(c.x, jax.tree.map(lambda v: dynamics.dt * v, r))
    done = jnp.zeros((), bool) if stop_if is None else stop_if(info)
    x = jax.tree.map(lambda a, b: jnp.where(done, b, a), moved, c.x)
    run = jnp.where(_overshoots(r, c.rate), c.overshoots + 1, 0)
    st = c.status | system.failure(x, info, aux)
    st = st | jnp.where(run >= UNSTABLE_RUN, Status.UNSTABLE.value, 0).astype(jnp.int32)
    return c._replace(x=x, aux=aux, status=st, info=info, rate=r, overshoots=run), done


def _hold(dynamics, rate, system, c):
    """Euler steps on a fixed ``system`` until it converges (the state then stays), a
    failure, or ``dynamics.hold`` time units, which sets NOT_CONVERGED."""
    cap = jnp.round(dynamics.hold / dynamics.dt).astype(jnp.int32)

    def cond(h):
        c, done, n = h
        return (c.status == 0) & ~done & (n < cap)

    def body(h):
        c, _, n = h
        c, done = _step(dynamics, rate, c, system, cond(h), system.converged)
        return c._replace(held=c.held + jnp.where(done, 0, 1)), done, n + 1

    zero = jnp.zeros((), jnp.int32)
    c, done, _ = jax.lax.while_loop(cond, body, (c, jnp.zeros((), bool), zero))
    capped = (cap > 0) & ~done & (c.status == 0)
    bits = jnp.where(capped, Status.NOT_CONVERGED.value, 0).astype(jnp.int32)
    return c._replace(status=c.status | bits)


def _start(system, x0, aux0, status) -> _Carry:
    """The carry of :func:`_step` at ``x0`` (info zeros of the scene's info structure)."""
    zero = jnp.zeros((), jnp.int32)
    info_shape = jax.eval_shape(lambda: system.forces(x0, aux0, True)[1])  # no evaluation
    info0 = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), info_shape)
    r0 = system.velocity_like(x0)
    return _Carry(zero, x0, aux0, jnp.asarray(status, jnp.int32), info0, r0, zero, zero)


def _result(c: _Carry, half, status) -> Euler:
    steps = c.k + c.held
    failed = jnp.where((c.status != 0) & (status == 0), steps, -1)
    return Euler(c.x, c.aux, c.info, half, steps, c.status, failed)


def settle(
    system: relax.System,
    rate: Callable[..., Any],
    x0: Any,
    aux0: Any,
    dynamics: Timing,
    status: int | jax.Array = 0,
) -> Euler:
    """Overdamped motion on a fixed ``system`` (one phase, one load) until nothing moves.

    Explicit Euler steps until the scene's convergence test holds (the state is then an
    equilibrium), a failure (FLOWING, UNSTABLE, ...) is detected, or ``dynamics.hold``
    time units have passed, which sets NOT_CONVERGED. The overdamped counterpart of a
    FIRE relaxation: what the paper's progressive tilt does at each of its steps.

    Args:
      system: the scene's :class:`jaxcreep.relax.System`.
      rate: ``(f, info) -> dx/dt``, shaped like the forces.
      x0, aux0: start coordinates and neighbors.
      dynamics: traced dt and hold (``period`` unused).
      status: incoming status; nonzero runs nothing.

    Returns:
      :class:`Euler` (``half`` is the end state).
    """
    c = _hold(dynamics, rate, system, _start(system, x0, aux0, status))
    return _result(c, c.x, status)


def cycle(
    system_at: Callable[..., relax.System],
    rate: Callable[..., Any],
    x0: Any,
    aux0: Any,
    dynamics: Timing,
    status: int | jax.Array,
    settle_at: Callable[..., relax.Relaxed] | None = None,
) -> Euler:
    """One breathing cycle of explicit Euler: a ramp up, a hold, a ramp down, a hold.

    The paper's protocol: the breathing phase goes 0 -> 1 at a constant rate over
    half the period, the deformation is held until nothing moves any more (the
    scene's convergence test, at most ``dynamics.hold``), then it goes back and is
    held again. A hold that reaches its bound sets ``NOT_CONVERGED``.

    Args:
      system_at: ``phase -> relax.System`` (the scene at breathing phase in [0, 1]).
      rate: ``(f, info) -> dx/dt``, shaped like the forces.
      x0, aux0: start coordinates and neighbors (if no step runs, the info
        returned is zeros of the scene's info structure).
      dynamics: traced dt, period and hold (eta enters through ``rate``).
      status: incoming status; nonzero runs nothing.
      settle_at: ``(phase, x, aux, status) -> relax.Relaxed``, the holds' relaxation in
        place of the Euler flow (the adiabatic holds of
        :class:`jaxcreep.solvers.Overdamped`'s ``hold_shift_step``), or None.

    Returns:
      :class:`Euler` (``half``: at the end of the first hold; ``steps``: the ramps'
      and the holds' steps, FIRE steps for holds by ``settle_at``). The phase at ramp
      step k (1-based) is the triangle wave at k dt over round(period / dt) dt, so the
      last ramp step lands on phase 0.
    """
    n_steps = cycle_steps(dynamics)
    total = n_steps.astype(dynamics.dt.dtype) * dynamics.dt

    def ramp_to(stop, c):
        def cond(c):
            return (c.k < stop) & (c.status == 0)

        def body(c):
            t = (c.k + 1).astype(total.dtype) * dynamics.dt
            phase = 1.0 - jnp.abs(1.0 - 2.0 * t / total)
            c, _ = _step(dynamics, rate, c, system_at(phase), cond(c))
            return c._replace(k=c.k + 1)

        return jax.lax.while_loop(cond, body, c)

    def hold(phase, c):
        if settle_at is None:
            return _hold(dynamics, rate, system_at(phase), c)
        out = settle_at(phase, c.x, c.aux, c.status)
        held = c.held + jnp.where(c.status == 0, out.steps, 0)
        rest = jax.tree.map(jnp.zeros_like, c.rate)  # no overshoot test across a hold
        return c._replace(
            x=out.x, aux=out.aux, info=out.info, status=out.status, held=held, rate=rest
        )

    c = _start(system_at(jnp.zeros_like(total)), x0, aux0, status)
    c = hold(jnp.ones_like(total), ramp_to(n_steps // 2, c))
    half = c.x
    c = hold(jnp.zeros_like(total), ramp_to(n_steps, c))
    return _result(c, half, status)


def _overshoots(r, r_prev):
    """True if the new rate points back along the old one by more than the old one's
    length (-r . r_prev > |r_prev|^2): the Euler step overshot and the error grew,
    the signature of dt > 2 / lambda along the step."""
    norm = relax.tree_dot(r_prev, r_prev)
    return (-relax.tree_dot(r, r_prev) > norm) & (norm > 0)
