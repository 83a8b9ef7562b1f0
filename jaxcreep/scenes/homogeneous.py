"""The homogeneous scene: a periodic Lees-Edwards box at fixed shear stress, breathing.

:class:`Homogeneous` is the physics of :class:`jaxcreep.physics.homogeneous.ShearBox`
(the box, its compiled systems, the random placement) with what runs on top of it: the
preparation of a seed (its relaxation to sigma = 0 and, with ``Setup.critical``, the
descent from above of :func:`jaxcreep.critical_stress`), the summary of its files, and
the names of its commands, views and gradients.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax.numpy as jnp
import numpy as np

from .. import protocol
from ..physics.homogeneous import Setup, ShearBox
from ..scene import Prepared
from ..status import SimulationError
from .homogeneous_measurements import critical_stress, descent_hold


@dataclasses.dataclass(frozen=True)
class Homogeneous(ShearBox):
    """The homogeneous scene (the fields of :class:`~jaxcreep.physics.homogeneous.ShearBox`:
    ``n``, ``increments``, ``max_steps``, ``direction``, ``radius_ratio``, ``skin``,
    ``capacity_multiplier``, ``neighbor_format``)."""

    default_solver: ClassVar[str] = "quasistatic"
    commands: ClassVar[str | None] = "jaxcreep.scenes.homogeneous_commands"
    views: ClassVar[str | None] = "jaxcreep.scenes.homogeneous_views"
    gradients: ClassVar[dict] = dict(
        factorial="deps",
        central="deps",
        restarts="deps",
        implicit="equilibrium strain",
        pathwise="delta eps of one trajectory",
    )
    materials: ClassVar[tuple] = ("packing_fraction",)

    # ------------------------------------------------------------------ preparation (host)

    def prepare(self, seed: int, params=None, setup=None) -> Prepared:
        """Random placement and relaxation to a stress-free (sigma = 0) equilibrium.

        With ``setup.critical``, also sigma_c of the packing (``seed_data``); with
        ``setup.from_above``, the state arrested at sigma_c instead.

        Raises:
          SimulationError: if the relaxation does not converge.
          RuntimeError: if the descent does not flow at ``setup.critical_start`` or flows
            down to sigma = 0.
        """
        setup = setup or Setup()
        params = params if params is not None else self.make_params()
        packing, state = self.random_packing(seed, setup.packing_fraction, params.sigma.dtype)
        free = params._replace(sigma=jnp.zeros_like(params.sigma))
        nb = self.allocate(state, packing, params)
        state, nb, info, steps, status = protocol.relax_state(
            self, state, packing, free, nb, where="preparation"
        )
        if status:
            raise SimulationError(status, "preparation (relaxation after random placement)")
        seed_data: dict = {}
        if setup.critical:
            found = self._descend(seed, setup, packing, state, nb, params)
            seed_data.update(sigma_c=found.sigma_c, pressure_c=found.pressure)
            if setup.from_above:
                state, nb = found.state, found.nb
        return Prepared(packing, state, nb, seed_data)

    def _descend(self, seed, setup, packing, state, nb, params):
        """The descent from above of ``setup`` (:func:`critical_stress`) from the relaxed
        packing of ``seed``; its RuntimeError names the setting to change."""
        slow = descent_hold(setup.critical_solver)
        start, step = setup.critical_start, setup.critical_step
        try:
            return critical_stress(self, packing, state, nb, start, step, params, solver=slow)
        except RuntimeError as err:
            raise RuntimeError(
                f"seed {seed}, the descent from above (critical_start = {start}, "
                f"--critical-start): {err}"
            ) from err

    # ------------------------------------------------------------------ files

    def summarize(self, rows, done, transient, packing, params, setup):
        """delta eps per cycle after ``transient`` cycles and its standard error over cycles.

        NaN for a point that failed (a flowing point has no creep rate) or with
        fewer than two cycles after the transient (one cycle: a mean, no error).
        """
        strain, status = rows["strain"], rows["status"]
        deps = self.advances({"strain": strain[:, : done + 1]}, packing)[:, transient:]
        count = deps.shape[1]
        ok = ~np.any(status[:, : done + 1] != 0, axis=1)
        mean = np.full(strain.shape[0], np.nan)
        err = np.full(strain.shape[0], np.nan)
        if count >= 1:
            mean[ok] = deps[ok].mean(axis=1)
        if count >= 2:
            err[ok] = deps[ok].std(axis=1, ddof=1) / np.sqrt(count)
        return dict(deps=mean, deps_err=err), {}

    def advances(self, rows, packing):
        """The strain increase of every cycle, delta eps, shape (P, C)."""
        return np.diff(np.asarray(rows["strain"], np.float64), axis=1)
