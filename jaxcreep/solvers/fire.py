"""The quasistatic FIRE solver: each increment of the breathing schedule relaxed by FIRE on
every coordinate of the scene (the disks, and the homogeneous shift as one more coordinate
with unit mobility and inertia; :func:`jaxcreep.relax.relax_stages`)."""

from __future__ import annotations

from typing import ClassVar

from .. import relax, solver


class Fire(solver.Solver):
    """Quasistatic increments relaxed by FIRE (no options: FIRE's own are the scene's
    ``dt_max`` and ``max_steps``)."""

    name = "fire"
    DEFAULTS: ClassVar[dict] = {}
    HELP: ClassVar[dict] = {}
    summary = "quasistatic increments, each relaxed by FIRE on every coordinate"

    def cycle(self, scene, frame, state, nb, status):
        packing, params, context, compiled = frame

        def system_at(phase, x_start):
            return scene.system(packing, params, context, phase, x_start, compiled)

        def finish(x, aux):
            return scene.finish(packing, x, aux)

        phases, mark = solver.schedule(scene, packing.lengths.dtype)
        fire = relax.fire_params(params.dt_max, params.v0)
        return relax.relax_stages(
            system_at, finish, state, nb, phases, fire, scene.max_steps, status, mark
        )

    def equilibrate(self, scene, frame, phase, state, nb):
        packing, params, context, compiled = frame
        return scene.relax_stage(packing, params, context, state, nb, phase, compiled)
