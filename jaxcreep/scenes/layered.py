"""The layered scene: a granular slope on a wall under gravity, breathing near its surface.

:class:`Layered` is the physics of :class:`jaxcreep.physics.layered.Slope` (wall,
gravity, buffer, the depth profile of the breathing, its compiled systems) with what runs
on top of it: the deposition of a seed under gravity, the summary of its files (creep and
pressure profiles, the surface advance), and the names of its commands, views and
gradients.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .. import _checks, disks, protocol, schedules
from ..physics.layered import Packing, Setup, Slope, SlopeState, layer_height, unwrapped
from ..scene import Prepared
from ..status import SimulationError, Status
from .layered_measurements import creep_profile, pressure_profile, top_advance, top_advances

#: Relaxation budgets (``max_steps`` each) the deposition may take: the fall from a loose
#: strip is slower than a quasistatic increment (N = 2000, l_x = 125, g_y = 0.003: seed 3
#: needs between 1 and 2 budgets of 1e5 steps); FIRE continues from where it stopped.
SETTLE_ROUNDS = 4


@dataclasses.dataclass(frozen=True)
class Layered(Slope):
    """The layered scene (the fields of :class:`~jaxcreep.physics.layered.Slope`: ``n``,
    ``increments``, ``max_steps``, ``radius_ratio``, ``max_delta``, ``skin``,
    ``capacity_multiplier``, ``surface_bins``, ``weight``)."""

    gradients: ClassVar[dict] = dict(factorial="top_du", central="top_du", restarts="top_du")
    commands: ClassVar[str | None] = "jaxcreep.scenes.layered_commands"
    views: ClassVar[str | None] = "jaxcreep.scenes.layered_views"

    # ------------------------------------------------------------------ preparation (host)

    def prepare(self, seed: int, params=None, setup=None) -> Prepared:
        """Deposit: drop disks at random and settle them under (0, -g_y); then freeze y < yb.

        Disks are placed uniformly (overlaps allowed) in a strip of twice the
        settled height and relaxed with FIRE under vertical gravity only, continued from
        where it stopped for up to :data:`SETTLE_ROUNDS` budgets of ``max_steps``.

        Raises:
          SimulationError: if the settling does not converge within those budgets.
        """
        _checks.integer("seed", seed, lo=0)
        setup = setup or Setup()
        params = params if params is not None else self.make_params()
        self.validate(params._replace(y0=jnp.maximum(params.y0, setup.yb)), setup)
        n, ratio = self.n, self.radius_ratio
        h = layer_height(n, setup.lx, ratio)
        k_r, k_x = jax.random.split(jax.random.PRNGKey(seed))
        dtype = params.gy.dtype
        radii = disks.sample_radii(k_r, n, ratio, dtype)
        ly = 3.0 * h + 4 * ratio
        u = jax.random.uniform(k_x, (n, 2), dtype=dtype)
        s = jnp.stack([u[:, 0], (ratio + u[:, 1] * 2.0 * h) / ly], axis=1)
        packing = Packing(radii, jnp.array([setup.lx, ly], dtype), jnp.zeros(n, bool))
        state = SlopeState(s, jnp.zeros(n, jnp.int32))
        # Falling is not flowing: no distance limit while the layer settles.
        settle = params._replace(
            gx=jnp.zeros_like(params.gx),
            delta0=jnp.zeros_like(params.delta0),
            flow_distance=jnp.asarray(10 * ly, dtype),
        )
        nb = None
        for _ in range(SETTLE_ROUNDS):
            state, nb, info, steps, status = protocol.relax_state(
                self, state, packing, settle, nb, where="deposition"
            )
            if status != Status.NOT_CONVERGED:
                break
        if status:
            raise SimulationError(
                status, f"deposition (settling under gravity, {SETTLE_ROUNDS} x max_steps)"
            )
        y = unwrapped(state, packing)[:, 1]
        return Prepared(packing._replace(frozen=y < setup.yb), state, nb, {})

    # ------------------------------------------------------------------ files

    def summarize(self, rows, done, transient, packing, params, setup):
        """The creep profile of every point (:func:`creep_profile`, common height bins), the
        breathing amplitude Delta(y) at the bin centres (surface: its mean over cycles), the
        surface advance ``top_du`` (:func:`top_advance`) with its standard error, and the
        pressure profile (:func:`pressure_profile`) on the same bins; NaN for a point that
        failed or flowed."""
        if done <= transient:
            return {}, {}
        frozen = np.asarray(packing.frozen)
        top, top_err = top_advance(
            rows["x"][:, : done + 1], rows["y"][:, : done + 1], frozen, transient
        )
        y, du, err = creep_profile(
            rows["x"][:, : done + 1], rows["y"][:, : done + 1], frozen, transient, setup.bin_width
        )
        surface = np.nanmean(rows["surface"][:, 1 : done + 1], axis=1)
        delta = np.asarray(
            schedules.depth_profile(
                jnp.asarray(y)[None, :],
                np.asarray(params.delta0)[:, None],
                np.asarray(params.y0)[:, None],
                surface[:, None],
            )
        )
        lx = np.asarray(packing.lengths)[:, 0]
        pressure = pressure_profile(
            rows["y"][:, : done + 1],
            rows["virial"][:, : done + 1],
            lx,
            transient,
            y,
            setup.bin_width,
        )
        # A point that flowed or failed has no creep profile.
        failed = np.any(rows["status"][:, : done + 1] != 0, axis=1)
        per_point = dict(du=du, du_err=err, top_du=top, top_du_err=top_err, pressure=pressure)
        per_point = {
            k: np.where(failed.reshape(-1, *[1] * (v.ndim - 1)), np.nan, v)
            for k, v in per_point.items()
        }
        return dict(per_point, delta=delta), dict(y=y)

    def advances(self, rows, packing):
        """The surface advance of every cycle (:func:`top_advances`: the top fifth of the
        mobile disks), shape (P, C), r_min."""
        return top_advances(rows["x"], rows["y"], packing.frozen)
