"""The paper's overdamped dynamics as a solver: explicit Euler while the scene breathes at a
constant rate, each extreme held until nothing moves (:func:`jaxcreep.overdamped.cycle`)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import _checks, overdamped, relax, solver
from .slow_shift import SlowShift


class Overdamped(solver.Solver):
    """The paper's overdamped dynamics (explicit Euler, unit mobility).

    Attributes:
      eta: feedback rate of the shift (the paper: 0.03; no part in a scene without one).
      dt: Euler time step (time units at V0 = 1 and unit mobility).
      period: duration of the two ramps of one breathing cycle; they take
        round(period / dt) steps.
      hold: the longest hold at each extreme of the cycle (time units): as in the
        paper, the deformation is held until nothing moves any more (the scene's
        convergence test: max |F| below force_tol and, in the box, |sigma_m - sigma|
        below stress_tol); a hold that reaches ``hold`` sets NOT_CONVERGED. 0: no hold.
      hold_shift_step: None (the default): the holds integrate the Euler flow; a strain
        step: each hold is its adiabatic limit instead, the slow-shift solver's relaxation
        to sigma_m = sigma (:meth:`SlowShift.equilibrate`, moves of at most this strain),
        in scenes with a Lees-Edwards shift. The ramps stay the Euler flow. Whether it is
        None is static.
    """

    eta: jax.Array
    dt: jax.Array
    period: jax.Array
    hold: jax.Array
    hold_shift_step: jax.Array | None

    name = "overdamped"
    DEFAULTS = dict(
        eta=0.03, dt=0.1, period=1e4, hold=overdamped.LONGEST_HOLD, hold_shift_step=None
    )
    HELP = dict(
        eta="shift feedback rate d(shift)/dt per unit of sigma - sigma_m",
        dt="Euler time step (time units at V0 = 1)",
        period="duration of the two ramps of a cycle (time units)",
        hold="longest hold at each extreme, until nothing moves (time units; 0: no hold)",
        hold_shift_step="adiabatic holds: largest strain step of one move of the shift "
        "(default: Euler holds)",
    )
    summary = "the paper's overdamped dynamics, explicit Euler, each extreme held"

    @classmethod
    def validate(cls, values: dict) -> None:
        _checks.positive("eta", values["eta"])
        _checks.positive("dt", values["dt"])
        _checks.in_range("period", values["period"], 2.0 * float(values["dt"]), lo_open=True)
        _checks.in_range("hold", values["hold"], 0.0)
        if values["hold_shift_step"] is not None:
            _checks.in_range("hold_shift_step", values["hold_shift_step"], 0.0, 0.1, lo_open=True)

    @classmethod
    def options_for(cls, scene) -> tuple:
        """The scene's ``dynamics_fields``, and ``hold_shift_step`` where the scene has the
        slow-shift solver's needs."""
        shift = ("hold_shift_step",) if solver.implements(scene, SlowShift.needs) else ()
        return (*scene.dynamics_fields, *shift)

    def requires(self) -> tuple:
        return () if self.hold_shift_step is None else SlowShift.needs

    def attrs(self, scene) -> dict:
        """As :meth:`Solver.attrs`, and ``period_used``: the period actually run (the cycle
        takes an even number of Euler steps)."""
        out = super().attrs(scene)
        out["period_used"] = float(overdamped.cycle_steps(self)) * float(self.dt)
        return out

    def check(self, scene, points, settling=False) -> None:
        """The time step against every point's Euler bound
        (:func:`jaxcreep.overdamped.check_time_step`); a hold > 0 where ``settling``.

        Raises:
          ValueError: naming dt and the bound, or hold.
        """
        if settling:
            _checks.positive("hold", float(self.hold))
        overdamped.check_points(self.dt, scene, points)

    def cycle(self, scene, frame, state, nb, status):
        packing, params, context, _ = frame

        def system_at(phase):
            return scene.system(packing, params, context, phase, state, False)

        def rate(f, info):
            return scene.rate(params, self, f, info)

        settle = None
        if self.hold_shift_step is not None:  # adiabatic holds (the slow-shift solver's)
            time_tol = jnp.asarray(SlowShift.DEFAULTS["time_tol"], self.eta.dtype)
            # A hold's time is unbounded: the period and time_tol of a ramp play no part.
            hold = SlowShift(
                self.hold_shift_step, self.eta, self.period, time_tol, None, 0.0 * time_tol
            )

            def settle(phase, x, aux, st):
                return hold.settle(scene, frame, phase, x, aux, st)

        out = overdamped.cycle(system_at, rate, state, nb, self, status, settle)
        x, nb = scene.finish(packing, out.x, out.aux)
        return relax.Relaxed(x, nb, out.info, out.steps, out.status, out.failed_step, out.half)

    def equilibrate(self, scene, frame, phase, state, nb):
        """Explicit Euler at fixed phase and load until nothing moves
        (:func:`jaxcreep.overdamped.settle`; at most ``hold`` time units, then
        NOT_CONVERGED). The XLA path (no compiled engine); ``steps``: Euler steps."""
        packing, params, context, _ = frame
        system = scene.system(packing, params, context, phase, state, False)
        out = overdamped.settle(
            system, lambda f, info: scene.rate(params, self, f, info), state, nb, self
        )
        x, nb = scene.finish(packing, out.x, out.aux)
        failed = jnp.where(out.status != 0, 0, -1).astype(jnp.int32)
        return relax.Relaxed(x, nb, out.info, out.steps, out.status, failed, x)
