"""A solver written only against the solver interface (:mod:`jaxcreep.solver`), outside the
package, as docs/how-it-works.md ("Writing a new solver") lists: quasistatic FIRE whose
largest step is a traced fraction of the scene's ``dt_max``. Importing this module
registers it as ``"scaled-fire"`` for runs, sweeps and the command line."""

import jax

from jaxcreep import _checks, protocol, solver


class ScaledFire(solver.Solver):
    """Quasistatic increments relaxed by FIRE with its largest step ``dt_scale dt_max``.

    Attributes:
      dt_scale: FIRE's largest step as a fraction of the scene's ``dt_max``, in (0, 1].
    """

    dt_scale: jax.Array

    name = "scaled-fire"
    DEFAULTS = dict(dt_scale=0.5)
    HELP = dict(dt_scale="FIRE's largest step as a fraction of the scene's dt_max, in (0, 1]")
    summary = "quasistatic FIRE with a smaller largest step (a test solver)"

    @classmethod
    def validate(cls, values):
        _checks.in_range("dt_scale", values["dt_scale"], 0.0, 1.0, lo_open=True)

    def _scaled(self, frame):
        params = frame.params
        return frame._replace(params=params._replace(dt_max=self.dt_scale * params.dt_max))

    def cycle(self, scene, frame, state, nb, status):
        return protocol.FIRE.cycle(scene, self._scaled(frame), state, nb, status)

    def equilibrate(self, scene, frame, phase, state, nb):
        return protocol.FIRE.equilibrate(scene, self._scaled(frame), phase, state, nb)
