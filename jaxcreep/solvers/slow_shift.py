"""The shift-feedback family: the paper's feedback d(shift)/dt = eta (sigma - sigma_m) over
disks relaxed adiabatically at each quasistatic increment (:func:`jaxcreep.slow_shift.settle`).

- :class:`SlowShift` (``"slow-shift"``): the feedback runs for the increment's time
  ``period / (2 increments)`` at the rate eta; the extremes are held until nothing moves.
- :class:`Quasistatic` (``"quasistatic"``): its period -> inf limit, the feedback to
  sigma_m = sigma at every increment. eta and the period drop out: what is left is the
  quasistatic limit of the paper's protocol, with the shift moved through adiabatic disks.

Both need a scene with a Lees-Edwards shift (:meth:`jaxcreep.scene.Scene.fixed_shift_system`
and :meth:`~jaxcreep.scene.Scene.shift_feedback`).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import _checks, overdamped, relax, slow_shift, solver


class _Flow(NamedTuple):
    """The gradient flow of ``gradient_dt`` (:func:`jaxcreep.overdamped.settle`'s reads)."""

    dt: Any
    period: Any
    hold: Any
    eta: Any


class SlowShift(solver.Solver):
    """The paper's shift feedback at a finite rate, the disks adiabatic.

    Attributes:
      shift_step: the largest strain change of one move of the shift (strain units).
      eta: the shift's feedback rate (the paper: 0.03).
      period: the duration of the two ramps of a cycle (time units at V0 = 1; the paper
        states none); each increment lasts ``period / (2 increments)``. ``inf``: the
        feedback to equilibrium at every increment (the same as :class:`Quasistatic`);
        0: the strain held through the ramps.
      time_tol: an increment of a ramp ends when the feedback's time left is below this
        fraction of the increment's time (an error of that order in how far the shift
        follows the feedback in one increment; the holds end on stress_tol alone).
      gradient_dt: None (the default): the disks relax at fixed shift by FIRE; a time step:
        by the paper's gradient flow instead (explicit Euler, unit mobility, until max |F|
        < force_tol, :func:`jaxcreep.overdamped.settle`; the XLA loop, for measuring what
        FIRE's inertia changes). Whether it is None is static.
      move_tol: after a move of the shift the disks are relaxed only until max |F| <
        move_tol |sigma - sigma_m| (the stress left to restore before the move; never below
        force_tol), and the last relaxation of an increment to force_tol: the secant's
        intermediate states need no more accuracy than the step they measure. 0: every
        relaxation to force_tol.
    """

    shift_step: jax.Array
    eta: jax.Array
    period: jax.Array
    time_tol: jax.Array
    gradient_dt: jax.Array | None
    move_tol: jax.Array

    name = "slow-shift"
    DEFAULTS = dict(
        shift_step=1e-3, eta=0.03, period=1e4, time_tol=0.05, gradient_dt=None, move_tol=0.0
    )
    HELP = dict(
        shift_step="largest strain step of one move of the shift",
        eta="shift feedback rate d(shift)/dt per unit of sigma - sigma_m",
        period="duration of the two ramps of a cycle (time units; inf: quasistatic)",
        time_tol="fraction of an increment's feedback time that may be left at its end",
        gradient_dt="the disks relaxed by gradient flow with this Euler step instead of FIRE",
        move_tol="after a move, relax the disks only to max|F| < move_tol |sigma - sigma_m|",
    )
    needs = ("fixed_shift_system", "shift_feedback")
    summary = (
        "quasistatic increments, the shift following the paper's feedback for each "
        "increment's time (eta, period) over adiabatically relaxed disks"
    )

    @classmethod
    def validate(cls, values: dict) -> None:
        _check_moves(values)
        _checks.positive("eta", values["eta"])
        if not float(values["period"]) >= 0.0:  # inf is allowed; in_range names a negative
            _checks.in_range("period", values["period"], 0.0)
        _checks.in_range("time_tol", values["time_tol"], 0.0, 1.0, hi_open=True)
        if values["gradient_dt"] is not None:
            _checks.positive("gradient_dt", values["gradient_dt"])

    def attrs(self, scene) -> dict:
        """As :meth:`Solver.attrs`, without ``move_tol`` where it is 0 (exact relaxations:
        what every file before the option had, so those files resume)."""
        out = super().attrs(scene)
        if float(np.max(np.asarray(out["move_tol"]))) == 0.0:
            del out["move_tol"]
        return out

    def check(self, scene, points, settling=False) -> None:
        """With ``gradient_dt``: that Euler step against every point's bound
        (:func:`jaxcreep.overdamped.check_points`).

        Raises:
          ValueError: naming dt and the bound.
        """
        if self.gradient_dt is not None:
            overdamped.check_points(self.gradient_dt, scene, points)

    def cycle(self, scene, frame, state, nb, status):
        packing, params = frame.packing, frame.params
        # The feedback for an increment's time; the top and the end are held.
        top = (scene.increments - 1, 2 * scene.increments - 1)

        def relax_one(k, phase, x, aux, st, slope):
            held = (k == top[0]) | (k == top[1])
            time = slow_shift.increment_time(self.period, scene.increments, held)
            return self.increment(scene, frame, phase, x, aux, time, slope, st)

        def finish(x, aux):
            return scene.finish(packing, x, aux)

        phases, mark = solver.schedule(scene, packing.lengths.dtype)
        slope = slow_shift.first_slope(packing.lengths[1], params.v0)
        return relax.stage_scan(relax_one, finish, state, nb, phases, status, mark, extra=slope)

    def equilibrate(self, scene, frame, phase, state, nb):
        """The hold: the disks relaxed at fixed shift, the shift moved until sigma_m = sigma
        (the time unbounded). ``steps``: FIRE steps (Euler steps with ``gradient_dt``)."""
        out = self.settle(scene, frame, phase, state, nb)
        x, nb = scene.finish(frame.packing, out.x, out.aux)
        return out._replace(x=x, aux=nb, marked=x)

    def settle(self, scene, frame, phase, state, nb, status=0):
        """:meth:`equilibrate` before :meth:`Scene.finish` (the shift not remapped), after a
        nonzero ``status`` nothing: the adiabatic hold of :class:`Overdamped`'s
        ``hold_shift_step``."""
        hold = jnp.asarray(jnp.inf, frame.packing.lengths.dtype)
        out, _ = self.increment(scene, frame, phase, state, nb, hold, None, status)
        return out

    def increment(self, scene, frame, phase, x, aux, time, slope, status):
        """One increment (:func:`jaxcreep.slow_shift.settle`): the disks relaxed at the
        shift of ``x``, the shift then moved along its feedback for ``time``, from ``slope``
        (None: the guess). Returns (Relaxed, not finished; the Slope at its end)."""
        feedback = scene.shift_feedback(frame.packing, frame.params)
        if slope is None:
            slope = slow_shift.first_slope(feedback.length, frame.params.v0)
        relax_fixed = self._relax_fixed(scene, frame, phase)
        return slow_shift.settle(relax_fixed, x, aux, feedback, self, time, slope, status)

    def _relax_fixed(self, scene, frame, phase):
        """``(x, aux, status) -> Relaxed``: the disks relaxed at the shift of ``x``, by FIRE
        (the compiled engine where ``compiled``) or by ``gradient_dt``'s gradient flow."""
        packing, params, context, compiled = frame

        def to(force_tol):  # the Params of a relaxation to force_tol (None: the scene's)
            return params if force_tol is None else params._replace(force_tol=force_tol)

        if self.gradient_dt is None:
            fire = relax.fire_params(params.dt_max, params.v0)

            def by_fire(x, aux, status, force_tol):
                system = scene.fixed_shift_system(
                    packing, to(force_tol), context, phase, x, compiled
                )
                return relax.relax(system, x, aux, fire, scene.max_steps, status)

            return by_fire
        # settle reads dt and hold only (no ramp; eta 0: the shift is held).
        hold = jnp.asarray(overdamped.LONGEST_HOLD, self.gradient_dt.dtype)
        flow = _Flow(dt=self.gradient_dt, period=jnp.inf * hold, hold=hold, eta=0.0 * hold)

        def by_gradient_flow(x, aux, status, force_tol):
            p = to(force_tol)
            system = scene.fixed_shift_system(packing, p, context, phase, x, False)
            out = overdamped.settle(
                system, lambda f, info: scene.rate(p, flow, f, info), x, aux, flow, status
            )
            failed = jnp.where(out.status != 0, 0, -1).astype(jnp.int32)
            return relax.Relaxed(out.x, out.aux, out.info, out.steps, out.status, failed, out.x)

        return by_gradient_flow


class Quasistatic(solver.Solver):
    """The period -> inf limit of the paper's protocol: at every increment the shift is
    moved through adiabatically relaxed disks until sigma_m = sigma (|sigma_m - sigma| <
    stress_tol, max |F| < force_tol), so a plastic event runs at fixed strain and the
    stress is restored after it. No eta, no period: neither plays a part in the limit.
    The same increments as :class:`SlowShift` at ``period = inf``, bit for bit.

    Attributes:
      shift_step: the largest strain change of one move of the shift (strain units).
      move_tol: the disks relaxed after a move only to max |F| < move_tol |sigma -
        sigma_m|, the last relaxation of an increment to force_tol (:class:`SlowShift`).
    """

    shift_step: jax.Array
    move_tol: jax.Array

    name = "quasistatic"
    #: Coarser moves and loose relaxations between them than :class:`SlowShift`'s defaults:
    #: the creep rate the same within its error at 0.60 of the exact limit's FIRE steps at
    #: N = 2000 (docs/solvers.md, "Against the moves"; benchmarks/results/quasistatic_cost.txt).
    DEFAULTS = dict(shift_step=3e-3, move_tol=0.03)
    HELP = dict(shift_step=SlowShift.HELP["shift_step"], move_tol=SlowShift.HELP["move_tol"])
    needs = SlowShift.needs
    summary = (
        "the period -> inf limit of the paper's protocol: the shift moved to sigma_m = sigma "
        "through adiabatically relaxed disks at every increment"
    )

    @classmethod
    def validate(cls, values: dict) -> None:
        _check_moves(values)

    def limit(self) -> SlowShift:
        """The :class:`SlowShift` of which this is the limit (eta drops out of it at an
        unbounded time: any positive value gives the same moves)."""
        one = jnp.ones_like(self.shift_step)
        time_tol = SlowShift.DEFAULTS["time_tol"] * one
        eta = SlowShift.DEFAULTS["eta"] * one
        return SlowShift(self.shift_step, eta, jnp.inf * one, time_tol, None, self.move_tol)

    def cycle(self, scene, frame, state, nb, status):
        return self.limit().cycle(scene, frame, state, nb, status)

    def equilibrate(self, scene, frame, phase, state, nb):
        return self.limit().equilibrate(scene, frame, phase, state, nb)


def _check_moves(values: dict) -> None:
    _checks.in_range("shift_step", values["shift_step"], 0.0, 0.1, lo_open=True)
    _checks.in_range("move_tol", values["move_tol"], 0.0, 10.0)
