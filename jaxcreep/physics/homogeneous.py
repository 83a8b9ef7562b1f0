"""The homogeneous scene's physics: a periodic Lees-Edwards box at fixed shear stress,
breathing (:class:`ShearBox`; the scene :class:`jaxcreep.scenes.homogeneous.Homogeneous`
adds its preparation and its files' summary).

Composition: disks (pair energy, neighbor list) + Lees-Edwards box (tilt,
deformation, remap, shear stress) + breathing schedule + FIRE. No gravity, no
wall: the downslope component of gravity is the applied shear stress sigma.

At every stage of the schedule FIRE minimises the enthalpy
``H(s, shift) = U - w sigma shift`` (``w = l_x a_x / a_y``, so that
``-dH/dshift = w (sigma - sigma_m)``) over the fractional positions ``s`` and
the Lees-Edwards shift (unit mobility for both); its minima are the
force-balanced states with ``sigma_m = sigma``. On the CPU each relaxation
runs to its end in the compiled engine (:func:`jaxcreep.native.fire` with
the terms of ``homogeneous.cc``, the same steps as the XLA loop on
:meth:`ShearBox.system`, tested); elsewhere, or with ``JAXCREEP_NATIVE=0``,
in the XLA loop.

Shapes: N disks; C cycles; n increments per half cycle.
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition

from .. import _checks, boxes, disks, hessian, native, relax
from ..native import terms
from ..scene import Scene, ShiftFeedback
from ..status import Status

#: The solvers a descent from above (:func:`jaxcreep.critical_stress`) can use.
DESCENT_SOLVERS = ("fire", "slow-shift", "quasistatic")

#: Largest breathing amplitude the neighbor cell list is always allocated for.
DELTA_ALLOCATION = 0.15


class Params(NamedTuple):
    """Traced physical and numerical parameters (vmap over any of them compiles once).

    Attributes:
      sigma: applied shear stress (V0 / r_min^2 units).
      delta: breathing amplitude Delta, > -1.
      force_tol: convergence when max_i |F_i| < force_tol.
      stress_tol: and |sigma_m - sigma| < stress_tol.
      dt_max: largest FIRE step (time units at V0 = 1; scaled by V0^-1/2).
      flow_strain: a relaxation whose strain moves more than this is FLOWING.
      v0: energy scale V0 of the pair potential.
    """

    sigma: jax.Array
    delta: jax.Array
    force_tol: jax.Array
    stress_tol: jax.Array
    dt_max: jax.Array
    flow_strain: jax.Array
    v0: jax.Array


# The Params class under a name that annotations inside the scene class can use (there
# ``Params`` is the class attribute).
_ParamsT = Params


class Packing(NamedTuple):
    """Traced description of the disks and the reference box.

    Attributes:
      radii: shape (N,).
      lengths: reference box sides (l_x0, l_y0), shape (2,).
    """

    radii: jax.Array
    lengths: jax.Array


class ShearState(NamedTuple):
    """Configuration (FIRE's coordinates): fractional positions, shift, wrap count.

    Attributes:
      s: fractional positions in [0, 1)^2, shape (N, 2).
      shift: Lees-Edwards shift in the reference frame, |shift| <= l_x0 / 2
        after each increment.
      wraps: int32 multiples of l_x0 removed from the shift by remapping.
    """

    s: jax.Array
    shift: jax.Array
    wraps: jax.Array


class Info(NamedTuple):
    """Per-relaxation observables at the final state: U, sigma_m, max |F|, whether all is
    finite, and the pair virial pressure P = -(1/2A) sum V'(d) d (:func:`boxes.pressure`)."""

    energy: jax.Array
    sigma_m: jax.Array
    max_force: jax.Array
    finite: jax.Array
    pressure: jax.Array


class CycleRecord(NamedTuple):
    """Observables at the end of a cycle (box back to square). Leading axis: cycles.

    ``failed_increment`` is the first increment (0 .. 2n - 1) with a nonzero
    status, or -1.
    """

    strain: jax.Array
    stress: jax.Array
    pressure: jax.Array
    energy: jax.Array
    status: jax.Array
    steps: jax.Array
    failed_increment: jax.Array
    positions: jax.Array
    shift: jax.Array


@dataclasses.dataclass(frozen=True)
class Setup:
    """Host-side settings of a homogeneous run.

    Attributes:
      packing_fraction: nominal N pi <R^2> / l^2 of the random placement
        (default: the paper's, 0.938).
      critical: also measure sigma_c of every seed (the descending-stress
        protocol, :func:`jaxcreep.critical_stress`) into ``seeds/sigma_c``, with the pressure of
        the arrested state in ``seeds/pressure_c``.
      critical_start: the stress that protocol starts from (it must flow there), in
        (0, 0.2].
      critical_step: that protocol's stress step, in (0, critical_start].
      critical_solver: the solver of that descent, ``"fire"`` (FIRE relaxes positions
        and shift together), ``"slow-shift"`` (the slow-shift solver's hold at its
        default settings, :class:`jaxcreep.solvers.SlowShift`: the shift moved
        through adiabatically relaxed disks until sigma_m = sigma) or ``"quasistatic"``
        (the same hold with the quasistatic solver's coarser moves and loose relaxations
        between them, :class:`jaxcreep.solvers.Quasistatic`).
      from_above: start every point from the state in which the descent from above
        arrested (at its seed's sigma_c), loaded from there to the point's sigma: the
        paper's preparation ("sigma above sigma_c so the system flows, lowered in small
        steps until delta stops growing ... then sigma < sigma_c and the cycles start").
        Implies ``critical``. False: from the stress-free packing, loaded at sigma.
    """

    packing_fraction: float = disks.PAPER_PACKING_FRACTION
    critical: bool = False
    critical_start: float = 0.02
    critical_step: float = 0.0005
    critical_solver: str = "fire"
    from_above: bool = False

    def __post_init__(self):
        _checks.in_range("packing_fraction", self.packing_fraction, 0.0, 2.0, lo_open=True)
        _checks.in_range("critical_start", self.critical_start, 0.0, 0.2, lo_open=True)
        _checks.in_range(
            "critical_step", self.critical_step, 0.0, self.critical_start, lo_open=True
        )
        _checks.choice("critical_solver", self.critical_solver, DESCENT_SOLVERS)
        if self.from_above:
            object.__setattr__(self, "critical", True)


class _Engine(NamedTuple):
    """The compiled engine's parameters, in the order of ``homogeneous.cc``'s ``Params``
    (checked at import, :func:`jaxcreep.native.terms.check`)."""

    sigma: jax.Array
    v0: jax.Array
    force_tol: jax.Array
    stress_tol: jax.Array
    flow_strain: jax.Array
    dt_start: jax.Array
    dt_max: jax.Array
    lx: jax.Array
    ly: jax.Array
    ax: jax.Array
    ay: jax.Array
    shift_free: jax.Array


terms.check("homogeneous", _Engine._fields, Info._fields)


@dataclasses.dataclass(frozen=True)
class ShearBox(Scene):
    """The homogeneous scene's physics: its static structure (changing any field
    recompiles), its compiled systems and its placement; no preparation (the scene
    :class:`jaxcreep.scenes.homogeneous.Homogeneous` adds it).

    Attributes:
      n: number of disks N.
      increments: quasistatic increments per half cycle.
      max_steps: FIRE force evaluations allowed per relaxation.
      direction: first-half deformation, ``"compress_x"`` (paper's model:
        l_x / (1 + Delta), l_y (1 + Delta)) or ``"stretch_x"`` (the opposite).
      radius_ratio: r_max / r_min (radii uniform in [1, radius_ratio]).
      skin: neighbor-list skin, r_min units.
      capacity_multiplier: neighbor-list headroom at allocation.
      neighbor_format: jax-md neighbor-list format.
    """

    name: ClassVar[str] = "homogeneous"
    Params: ClassVar[type] = Params
    Packing: ClassVar[type] = Packing
    State: ClassVar[type] = ShearState
    Record: ClassVar[type] = CycleRecord
    Setup: ClassVar[type] = Setup
    DEFAULTS: ClassVar[dict] = dict(
        sigma=0.0,
        delta=0.0,
        force_tol=1e-8,
        stress_tol=1e-8,
        dt_max=0.4,
        flow_strain=0.5,
        v0=1.0,
    )
    CHOICES: ClassVar[dict] = dict(direction=boxes.DIRECTIONS)
    grid_names: ClassVar[tuple] = ("sigma", "delta")
    sweep_records: ClassVar[tuple] = ("strain", "stress", "pressure", "energy", "steps", "status")
    dynamics_fields: ClassVar[tuple] = ("eta", "dt", "period", "hold")

    n: int
    increments: int = 20
    max_steps: int = 100_000
    direction: str = "compress_x"
    radius_ratio: float = 2.0
    skin: float = 1.0
    capacity_multiplier: float = 1.5
    neighbor_format: partition.NeighborListFormat = partition.OrderedSparse

    def __post_init__(self):
        _checks.integer("n", self.n, lo=2)
        _checks.integer("increments", self.increments, lo=1)
        _checks.integer("max_steps", self.max_steps, lo=1)
        _checks.choice("direction", self.direction, boxes.DIRECTIONS)
        _checks.in_range("radius_ratio", self.radius_ratio, 1.0, 10.0)
        _checks.positive("skin", self.skin)
        _checks.in_range("capacity_multiplier", self.capacity_multiplier, 1.0, 10.0)

    @property
    def interaction_range(self) -> float:
        return disks.interaction_range(self.radius_ratio)

    @property
    def cutoff(self) -> float:
        return self.interaction_range + self.skin

    # ------------------------------------------------------------------ parameters

    def make_params(self, dtype=jnp.float64, **values) -> _ParamsT:
        v = _checks.with_defaults(self.DEFAULTS, values)
        _checks.finite("sigma", v["sigma"])
        _checks.in_range("delta", v["delta"], -1.0, 1.0, lo_open=True)
        _checks.positive("force_tol", v["force_tol"])
        _checks.positive("stress_tol", v["stress_tol"])
        _checks.in_range("dt_max", v["dt_max"], 0.0, 2.0, lo_open=True)
        _checks.positive("flow_strain", v["flow_strain"])
        _checks.positive("v0", v["v0"])
        return Params(**{k: jnp.asarray(v[k], dtype) for k in Params._fields})

    def validate(self, params, setup) -> None:
        """Nothing beyond the ranges of the Params and the Setup (checked on creation)."""
        return None

    # ------------------------------------------------------------------ compiled physics

    def box(self, state, packing):
        return boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))

    def context(self, state, packing, params):
        return ()

    def system(
        self, packing, params, context, phase, x_start, compiled, fixed_shift: bool = False
    ) -> relax.System:
        """The System at ``phase``; with ``fixed_shift`` (static) the shift is held where it
        is (zero force on it) and only the disks relax, converged on max |F| alone: the inner
        relaxation of the shift-feedback solvers (:mod:`jaxcreep.solvers.slow_shift`)."""
        stretch = boxes.deformation(1.0 + params.delta * phase, self.direction)
        free = 0.0 if fixed_shift else 1.0
        lengths, radii = packing.lengths, packing.radii
        work = lengths[0] * stretch[0] / stretch[1]  # dH/dshift = -work (sigma - sigma_m)

        def box_of(x):
            return boxes.box_matrix(lengths, x.shift, stretch)

        def forces(x, aux, live):
            box = box_of(x)
            u, g_s, g_box = disks.energy_and_gradients(x.s, aux.nbrs, box, radii, params.v0, live)
            f = -boxes.apply_transpose(boxes.inverse(box), g_s)
            sigma_m = boxes.shear_stress(g_box, box)
            f_shift = free * (work * (params.sigma - sigma_m))
            max_force = jnp.sqrt(jnp.max(jnp.sum(f * f, axis=-1)))
            finite = jnp.isfinite(u) & jnp.all(jnp.isfinite(f)) & jnp.isfinite(x.shift)
            pressure = boxes.pressure(g_box, box)
            return (f, f_shift), Info(u, sigma_m, max_force, finite, pressure)

        def displace(x, dx):
            s = x.s + boxes.apply(boxes.inverse(box_of(x)), dx[0])
            return ShearState(s - jnp.floor(s), x.shift + dx[1], x.wraps)

        def refresh(x, aux):
            return disks.refresh(x.s, aux, box_of(x), self.interaction_range, self.cutoff)

        def converged(info):
            held = jnp.abs(info.sigma_m - params.sigma) < params.stress_tol
            return (info.max_force < params.force_tol) & (held | fixed_shift)

        def failure(x, info, aux):
            flowing = jnp.abs(x.shift - x_start.shift) > params.flow_strain * lengths[1]
            bits = jnp.where(info.finite, 0, Status.NAN.value)
            bits |= jnp.where(flowing & info.finite, Status.FLOWING.value, 0)
            return bits.astype(jnp.int32) | disks.neighbor_status(aux.nbrs)

        def velocity_like(x):
            return (jnp.zeros_like(x.s), jnp.zeros_like(x.shift))

        def energy(x, aux):  # H(s, shift): the forces are (-B^-T dH/ds, -dH/dshift)
            box = box_of(x)
            u = disks.energy_on(x.s, aux.nbrs, box, radii, params.v0)
            return u - work * params.sigma * x.shift

        return relax.System(
            forces,
            displace,
            refresh,
            converged,
            failure,
            velocity_like,
            None if fixed_shift else energy,
            self._engine(packing, params, stretch, free, converged) if compiled else None,
        )

    def _engine(self, packing, params, stretch, free, converged):
        """The System's ``engine``: one relaxation in the compiled engine with this scene's
        terms (``homogeneous.cc``), the shift free (``free`` = 1) or held (0)."""
        lengths, radii = packing.lengths, packing.radii

        def engine(x, aux, fire, max_steps, status0):
            p = _Engine(
                sigma=params.sigma,
                v0=params.v0,
                force_tol=params.force_tol,
                stress_tol=params.stress_tol,
                flow_strain=params.flow_strain,
                dt_start=fire.dt_start,
                dt_max=fire.dt_max,
                lx=lengths[0],
                ly=lengths[1],
                ax=stretch[0],
                ay=stretch[1],
                shift_free=jnp.asarray(free, lengths.dtype),
            )
            none = jnp.zeros(0, jnp.int32), jnp.zeros((0, self.n), x.s.dtype)
            given = native.EngineInput(p, x.shift[None], none[0], radii, none[1])
            s, shift, _, nb, info, steps, status = self.relax_in_engine(
                x, aux, max_steps, status0, given, Info
            )
            x = ShearState(s, shift[0], x.wraps)
            return relax.finished(x, nb, info, steps, status, converged(info))

        return engine

    def fixed_shift_system(self, packing, params, context, phase, x_start, compiled):
        return self.system(packing, params, context, phase, x_start, compiled, True)

    def shift_feedback(self, packing, params) -> ShiftFeedback:
        ly = packing.lengths[1]
        return ShiftFeedback(
            params.sigma, params.stress_tol, ly, params.flow_strain, params.v0, params.force_tol
        )

    def finish(self, packing, state, nb):
        """Remap the shift by multiples of l_x and relabel the list alike."""
        s, shift, wraps, k = boxes.remap(state.s, state.shift, state.wraps, packing.lengths)
        # Remapping relabels fractional coordinates but keeps every pair: the list
        # stays valid once its reference positions and box are relabelled alike.
        nbrs = dataclasses.replace(
            nb.nbrs, reference_position=boxes.relabel(nb.nbrs.reference_position, k)
        )
        box_ref = nb.box_ref.at[0, 1].add(-k * nb.box_ref[0, 0])
        return ShearState(s, shift, wraps), nb._replace(nbrs=nbrs, box_ref=box_ref)

    def load(self, state, nb, packing, params, compiled) -> relax.Relaxed:
        """Relax at sigma in the square box (the stress applied at once)."""
        phase = jnp.zeros_like(params.delta)
        return self.relax_stage(packing, params, (), state, nb, phase, compiled)

    def load_where(self, params, stage: int) -> str:
        return f"relaxation at sigma = {float(params.sigma):g} before cycling"

    def record(self, packing, params, context, state, nb, top, info, status, steps, failed):
        return CycleRecord(
            strain=boxes.strain(state.shift, state.wraps, packing.lengths),
            stress=info.sigma_m,
            pressure=info.pressure,
            energy=info.energy,
            status=status,
            steps=steps,
            failed_increment=failed,
            positions=boxes.cartesian(state.s, self.box(state, packing)),
            shift=state.shift,
        )

    def rate(self, params, dynamics, f, info):
        return f[0], dynamics.eta * (params.sigma - info.sigma_m)

    def euler_bound(self, state, nb, packing, params) -> float:
        """2 / lambda_max of the Hessian at ``state`` in the square box (power iteration)."""
        box = self.box(state, packing)
        return hessian.stability_bound(state.s, nb.nbrs, box, packing.radii, params.v0)

    # ------------------------------------------------------------------ preparation (host)

    def random_packing(
        self, seed: int, packing_fraction=disks.PAPER_PACKING_FRACTION, dtype=jnp.float64
    ):
        """Seeded random placement in a square box, radii uniform in [1, radius_ratio].

        Returns:
          (Packing, ShearState) before relaxation (shift 0).

        Raises:
          ValueError: for a box too small for the neighbor cutoff (naming the
            smallest n that fits).
        """
        n, ratio = self.n, self.radius_ratio
        _checks.integer("seed", seed, lo=0)
        _checks.in_range("packing_fraction", packing_fraction, 0.0, 2.0, lo_open=True)
        k_r, k_s = jax.random.split(jax.random.PRNGKey(seed))
        radii = disks.sample_radii(k_r, n, ratio, dtype)
        side = disks.square_box_side(n, packing_fraction, ratio)
        min_side = 2.0 * (disks.interaction_range(ratio) + 1.0) * (1 + DELTA_ALLOCATION)
        if side < min_side:
            smallest = math.ceil(n * (min_side / side) ** 2)
            raise ValueError(
                f"n must be >= {smallest} at packing fraction {packing_fraction:.3g} and radius "
                f"ratio {ratio:g}: the box side must be at least {min_side:.1f} (twice the "
                f"neighbor cutoff, compressed by 1 + {DELTA_ALLOCATION}); n = {n} gives {side:.1f}"
            )
        s = jax.random.uniform(k_s, (n, 2), dtype=dtype)
        lengths = jnp.array([side, side], dtype=dtype)
        zero = jnp.zeros((), dtype)
        return Packing(radii, lengths), ShearState(s, zero, jnp.zeros((), jnp.int32))

    def preparation_params(self, params):
        """``params`` as :meth:`prepare` reads them: sigma not at all (the relaxation is at
        sigma = 0 and the descent sets its own stresses), Delta only through the neighbor
        allocation, as max(|Delta|, DELTA_ALLOCATION)."""
        d = self._allocation_delta(params)
        return params._replace(
            sigma=jnp.zeros_like(params.sigma), delta=jnp.asarray(d, params.delta.dtype)
        )

    @staticmethod
    def _allocation_delta(params) -> float:
        """The breathing amplitude the neighbor list is sized for: max(|Delta|) over the
        points, at least DELTA_ALLOCATION."""
        return max(float(np.max(np.abs(np.asarray(params.delta)))), DELTA_ALLOCATION)

    def neighbor_reach(self, packing):
        return disks.pair_reach(packing.radii, self.skin)

    def occupied_area(self, packing) -> float:
        return float(np.prod(np.asarray(packing.lengths)))

    def allocate(self, state, packing, params, extra_capacity: int = 0) -> disks.Neighbors:
        """Neighbors for the most deformed box a protocol reaches.

        The cell list is sized for a box compressed by ``1 + max(|delta|, 0.15)``
        in both directions and tilted by ``l_x0 / 2 + flow_strain l_y0`` (the
        largest tilt between remaps), so the box never outgrows it.
        """
        lengths = packing.lengths
        d = self._allocation_delta(params)
        flow = float(np.max(np.asarray(params.flow_strain)))
        worst = jnp.array(
            [[lengths[0], 0.5 * lengths[0] + flow * lengths[1]], [0.0, lengths[1]]]
        ) / (1.0 + d)
        box = self.box(state, packing)
        reach = self.neighbor_reach(packing)
        nbrs = disks.allocate_neighbors(
            state.s,
            box,
            worst,
            disks.ListLayout(self.cutoff, self.neighbor_format, self.capacity_multiplier),
            extra_capacity,
            reach,
        )
        return disks.Neighbors(nbrs, box, reach)
