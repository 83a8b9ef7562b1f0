"""A minimal third scene, for the tests: a periodic square box of soft disks, breathing.

Built only from what :class:`jaxcreep.scene.Scene` declares (its class attributes, abstract
methods and ``REQUIRED_FIELDS``): no shear, no external field, no compiled
engine (the System's ``engine`` is None, so FIRE runs in the XLA loop). Breathing scales
every contact radius, R_i (1 + delta lambda), lambda from the protocols' schedule.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxcreep import _checks, disks, hessian, protocol, relax
from jaxcreep.scene import Prepared, Scene
from jaxcreep.status import SimulationError, Status


class Params(NamedTuple):
    """Traced parameters: breathing amplitude, FIRE tolerance and step, energy scale."""

    delta: jax.Array
    force_tol: jax.Array
    dt_max: jax.Array
    v0: jax.Array


class Packing(NamedTuple):
    """Radii (N,) and box sides (l, l)."""

    radii: jax.Array
    lengths: jax.Array


class State(NamedTuple):
    """Fractional positions in [0, 1)^2, shape (N, 2)."""

    s: jax.Array


class Info(NamedTuple):
    """Per-relaxation observables: U, max |F_i|, whether both are finite."""

    energy: jax.Array
    max_force: jax.Array
    finite: jax.Array


class Record(NamedTuple):
    """Per cycle: U at its end, the mean squared displacement over it, status, FIRE steps,
    the failing increment (or -1), the positions at its end and at maximum expansion."""

    energy: jax.Array
    msd: jax.Array
    status: jax.Array
    steps: jax.Array
    failed_increment: jax.Array
    s: jax.Array
    s_top: jax.Array


@dataclasses.dataclass(frozen=True)
class Setup:
    """Host-side settings: the nominal packing fraction of the random placement."""

    packing_fraction: float = disks.PAPER_PACKING_FRACTION


@dataclasses.dataclass(frozen=True)
class Box(Scene):
    """A periodic square box of ``n`` disks whose contact radii breathe (static structure)."""

    name: ClassVar[str] = "box"
    Params: ClassVar[type] = Params
    Packing: ClassVar[type] = Packing
    State: ClassVar[type] = State
    Record: ClassVar[type] = Record
    Setup: ClassVar[type] = Setup
    DEFAULTS: ClassVar[dict] = dict(delta=0.0, force_tol=1e-10, dt_max=0.4, v0=1.0)
    grid_names: ClassVar[tuple] = ("delta",)
    sweep_records: ClassVar[tuple] = ("energy", "msd", "steps", "status")
    dynamics_fields: ClassVar[tuple] = ()
    solvers: ClassVar[tuple] = ("fire",)
    keeps_top: ClassVar[bool] = True

    n: int
    increments: int = 4
    max_steps: int = 100_000
    radius_ratio: float = 2.0
    max_delta: float = 0.1
    skin: float = 1.0
    capacity_multiplier: float = 1.5

    @property
    def interaction_range(self) -> float:
        """2 R_max (1 + max_delta): the largest contact distance while breathing."""
        return disks.interaction_range(self.radius_ratio) * (1.0 + self.max_delta)

    @property
    def cutoff(self) -> float:
        """The interaction range plus the skin."""
        return self.interaction_range + self.skin

    def make_params(self, dtype=jnp.float64, **values):
        """Validated Params (delta in [0, max_delta]); unspecified fields take DEFAULTS."""
        v = _checks.with_defaults(self.DEFAULTS, values)
        _checks.in_range("delta", v["delta"], 0.0, self.max_delta)
        _checks.positive("force_tol", v["force_tol"])
        _checks.in_range("dt_max", v["dt_max"], 0.0, 2.0, lo_open=True)
        _checks.positive("v0", v["v0"])
        return Params(**{k: jnp.asarray(v[k], dtype) for k in Params._fields})

    def validate(self, params, setup) -> None:
        """Nothing beyond the ranges of make_params."""

    def prepare(self, seed: int, params=None, setup=None) -> Prepared:
        """Random placement in the square box, relaxed at lambda = 0 (ValueError for a box
        narrower than twice the cutoff, SimulationError if the relaxation fails)."""
        setup, params = setup or Setup(), params if params is not None else self.make_params()
        k_r, k_s = jax.random.split(jax.random.PRNGKey(_checks.integer("seed", seed, lo=0)))
        dtype = params.delta.dtype
        side = disks.square_box_side(self.n, setup.packing_fraction, self.radius_ratio)
        if side < 2.0 * self.cutoff:
            raise ValueError(f"n = {self.n} gives a box side {side:.1f} < 2 cutoff")
        packing = Packing(
            disks.sample_radii(k_r, self.n, self.radius_ratio, dtype), jnp.full(2, side, dtype)
        )
        state = State(jax.random.uniform(k_s, (self.n, 2), dtype=dtype))
        state, nb, _, _, status = protocol.relax_state(
            self, state, packing, params, where="preparation"
        )
        if status:
            raise SimulationError(status, "preparation (relaxation after random placement)")
        return Prepared(packing, state, nb, {})

    def allocate(self, state, packing, params, extra_capacity: int = 0) -> disks.Neighbors:
        """A neighbor list in the fixed box, reaching the largest breathing radii."""
        box, reach = self.box(state, packing), self.neighbor_reach(packing)
        layout = disks.ListLayout(self.cutoff, capacity_multiplier=self.capacity_multiplier)
        nbrs = disks.allocate_neighbors(state.s, box, box, layout, extra_capacity, reach)
        return disks.Neighbors(nbrs, box, reach)

    def neighbor_reach(self, packing):
        """R_i (1 + max_delta) + skin / 2 (batch axes kept)."""
        return disks.pair_reach(packing.radii * (1.0 + self.max_delta), self.skin)

    def occupied_area(self, packing) -> float:
        """The box's area."""
        return float(np.prod(np.asarray(packing.lengths)))

    def box(self, state, packing):
        """The fixed box diag(l, l) (breathing changes the radii, not the box)."""
        return jnp.diag(packing.lengths)

    def context(self, state, packing, params):
        """The positions at the cycle's start (for its mean squared displacement)."""
        return state.s

    def system(self, packing, params, context, phase, x_start, compiled) -> relax.System:
        """FIRE on the pair energy at radii R_i (1 + delta phase); no compiled engine."""
        radii, lengths = packing.radii * (1.0 + params.delta * phase), packing.lengths
        box = jnp.diag(lengths)

        def forces(x, aux, live):
            u, g_s, _ = disks.energy_and_gradients(x.s, aux.nbrs, box, radii, params.v0, live)
            f = -g_s / lengths  # -dU/dr with r = l s
            max_force = jnp.sqrt(jnp.max(jnp.sum(f * f, axis=-1)))
            return f, Info(u, max_force, jnp.isfinite(u) & jnp.all(jnp.isfinite(f)))

        def displace(x, dx):
            s = x.s + dx / lengths
            return State(s - jnp.floor(s))

        def refresh(x, aux):
            return disks.refresh(x.s, aux, box, self.interaction_range, self.cutoff)

        def converged(info):
            return info.max_force < params.force_tol

        def failure(x, info, aux):
            bits = jnp.where(info.finite, 0, Status.NAN.value).astype(jnp.int32)
            return bits | disks.neighbor_status(aux.nbrs)

        def energy(x, aux):
            return disks.energy_on(x.s, aux.nbrs, box, radii, params.v0)

        return relax.System(
            forces, displace, refresh, converged, failure, lambda x: jnp.zeros_like(x.s), energy
        )

    def load(self, state, nb, packing, params, compiled) -> relax.Relaxed:
        """Relax at lambda = 0 (nothing to apply before the cycles)."""
        phase = jnp.zeros_like(params.delta)
        context = self.context(state, packing, params)
        return self.relax_stage(packing, params, context, state, nb, phase, compiled)

    def load_where(self, params, stage: int) -> str:
        """The loading has one stage: the relaxation at lambda = 0."""
        return "relaxation at lambda = 0 before cycling"

    def record(self, packing, params, context, state, nb, top, info, status, steps, failed):
        """U at the cycle's end, the mean squared (minimum-image) displacement since its
        start (``context``), and the positions at its end and at maximum expansion."""
        ds = state.s - context
        dr = (ds - jnp.round(ds)) * packing.lengths
        msd = jnp.mean(jnp.sum(dr * dr, axis=-1))
        return Record(info.energy, msd, status, steps, failed, state.s, top.s)

    def rate(self, params, dynamics, f, info):
        """dx/dt = F (unit mobility); unused, the scene offers FIRE only."""
        return f

    def euler_bound(self, state, nb, packing, params) -> float:
        """2 / lambda_max of the pair Hessian at the largest radii of a cycle."""
        radii = packing.radii * (1.0 + params.delta)
        return hessian.stability_bound(state.s, nb.nbrs, self.box(state, packing), radii, params.v0)

    def summarize(self, rows, done, transient, packing, params, setup):
        """The mean squared displacement per cycle after ``transient`` cycles (NaN for a point
        that failed or with no cycle after the transient)."""
        msd = np.asarray(rows["msd"])[:, transient + 1 : done + 1]
        if not msd.shape[1]:
            return dict(msd=np.full(msd.shape[0], np.nan)), {}
        ok = np.all(np.asarray(rows["status"])[:, : done + 1] == 0, axis=1)
        return dict(msd=np.where(ok, msd.mean(axis=1), np.nan)), {}
