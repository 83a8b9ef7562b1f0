"""The homogeneous scene: a periodic Lees-Edwards box at fixed shear stress, breathing.

Composition: disks (pair energy, neighbor list) + Lees-Edwards box (tilt,
deformation, remap, shear stress) + breathing schedule + FIRE. No gravity, no
wall: the downslope component of gravity is the applied shear stress sigma.

At every stage of the schedule FIRE minimises ``H(s, shift) = U - sigma A eps``
over the fractional positions ``s`` and the Lees-Edwards shift (unit mobility
for both); its minima are the force-balanced states with ``sigma_m = sigma``.
On the CPU each relaxation runs to its end in one compiled call
(:func:`jaxcreep.native.shear_fire`, the same steps as :func:`relax.fire_relax`
on :func:`_system`, tested); elsewhere, or with ``JAXCREEP_NATIVE=0``, in the
XLA loop.

Shapes: N disks; C cycles; n increments per half cycle.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import partition

from .. import _checks, boxes, disks, native, overdamped, relax, schedules
from ..status import SimulationError, Status

#: Largest breathing amplitude the neighbor cell list is always allocated for.
DELTA_ALLOCATION = 0.15


@dataclasses.dataclass(frozen=True)
class HomogeneousConfig:
    """Static structure of a homogeneous program (changing any field recompiles).

    Attributes:
      n: number of disks N.
      increments: quasistatic increments per half cycle.
      max_steps: FIRE force evaluations allowed per relaxation.
      direction: first-half deformation, ``"compress_x"`` (paper's model:
        l_x / (1 + Delta), l_y (1 + Delta)) or ``"stretch_x"`` (the opposite).
      radius_ratio: r_max / r_min (fixes the interaction range 2 r_max).
      skin: neighbor-list skin, r_min units.
      capacity_multiplier: neighbor-list headroom at allocation.
      neighbor_format: jax-md neighbor-list format.
    """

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

    sigma: Any
    delta: Any
    force_tol: Any
    stress_tol: Any
    dt_max: Any
    flow_strain: Any
    v0: Any


DEFAULTS = dict(
    sigma=0.0,
    delta=0.0,
    force_tol=1e-8,
    stress_tol=1e-8,
    dt_max=0.4,
    flow_strain=0.5,
    v0=1.0,
)


def make_params(dtype=jnp.float64, **values) -> Params:
    """Validated :class:`Params` as dtype scalars; unspecified fields take DEFAULTS.

    Raises:
      ValueError: naming the parameter and its allowed range.
    """
    v = _checks.with_defaults(DEFAULTS, values)
    _checks.finite("sigma", v["sigma"])
    _checks.in_range("delta", v["delta"], -1.0, 1.0, lo_open=True)
    _checks.positive("force_tol", v["force_tol"])
    _checks.positive("stress_tol", v["stress_tol"])
    _checks.in_range("dt_max", v["dt_max"], 0.0, 2.0, lo_open=True)
    _checks.positive("flow_strain", v["flow_strain"])
    _checks.positive("v0", v["v0"])
    return Params(**{k: jnp.asarray(v[k], dtype) for k in Params._fields})


class Packing(NamedTuple):
    """Traced description of the disks and the reference box.

    Attributes:
      radii: shape (N,).
      lengths: reference box sides (l_x0, l_y0), shape (2,).
    """

    radii: jax.Array
    lengths: jax.Array


class ShearState(NamedTuple):
    """Configuration: fractional positions, reference-frame shift, wrap count.

    Attributes:
      s: fractional positions in [0, 1)^2, shape (N, 2).
      shift: Lees-Edwards shift in the reference frame, |shift| <= l_x0 / 2
        after each increment.
      wraps: int32 multiples of l_x0 removed from the shift by remapping.
    """

    s: jax.Array
    shift: jax.Array
    wraps: jax.Array


Neighbors = disks.Neighbors


class Info(NamedTuple):
    """Per-relaxation observables at the final state."""

    energy: jax.Array
    sigma_m: jax.Array
    max_force: jax.Array
    finite: jax.Array


class CycleRecord(NamedTuple):
    """Observables at the end of a cycle (box back to square). Leading axis: cycles.

    ``failed_increment`` is the first increment (0 .. 2n - 1) with a nonzero
    status, or -1.
    """

    strain: jax.Array
    stress: jax.Array
    energy: jax.Array
    status: jax.Array
    steps: jax.Array
    failed_increment: jax.Array
    positions: jax.Array
    shift: jax.Array


def _converged(info: Info, params: Params):
    """The relaxation's end: max|F| below force_tol and sigma_m within stress_tol of sigma."""
    return (info.max_force < params.force_tol) & (
        jnp.abs(info.sigma_m - params.sigma) < params.stress_tol
    )


def _system(packing: Packing, params: Params, scale, shift0, config: HomogeneousConfig):
    """The scene's :class:`relax.System` at breathing scale ``scale`` (1 + Delta(t)).

    ``shift0`` is the shift at the start of the relaxation (flow detection).
    """
    stretch = boxes.deformation(scale, config.direction)
    lengths, radii = packing.lengths, packing.radii
    work_factor = lengths[0] * stretch[0] / stretch[1]  # dH/dshift = -work_factor (sigma - sigma_m)

    def box_of(x):
        return boxes.box_matrix(lengths, x[1], stretch)

    def forces(x, aux, live):
        s, shift = x
        box = box_of(x)
        u, g_s, g_box = disks.energy_and_gradients(s, aux.nbrs, box, radii, params.v0, live)
        f = -boxes.apply_transpose(boxes.inverse(box), g_s)
        sigma_m = boxes.shear_stress(g_box, box)
        f_shift = work_factor * (params.sigma - sigma_m)
        max_force = jnp.sqrt(jnp.max(jnp.sum(f * f, axis=-1)))
        finite = jnp.isfinite(u) & jnp.all(jnp.isfinite(f)) & jnp.isfinite(shift)
        return (f, f_shift), Info(u, sigma_m, max_force, finite)

    def displace(x, dx):
        s, shift = x
        s = s + boxes.apply(boxes.inverse(box_of(x)), dx[0])
        return (s - jnp.floor(s), shift + dx[1])

    def refresh(x, aux):
        return disks.refresh(x[0], aux, box_of(x), config.interaction_range, config.cutoff)

    def converged(info):
        return _converged(info, params)

    def failure(x, x_start, info, aux):
        flowing = jnp.abs(x[1] - shift0) > params.flow_strain * lengths[1]
        bits = jnp.where(info.finite, 0, Status.NAN.value)
        bits |= jnp.where(flowing & info.finite, Status.FLOWING.value, 0)
        return bits.astype(jnp.int32) | disks.neighbor_status(aux.nbrs)

    def velocity_like(x):
        return (jnp.zeros_like(x[0]), jnp.zeros_like(x[1]))

    return relax.System(forces, displace, refresh, converged, failure, velocity_like)


def relax_at(
    state: ShearState,
    nb: Neighbors,
    packing: Packing,
    params: Params,
    scale,
    config: HomogeneousConfig,
    status0=0,
):
    """Relax to the equilibrium at breathing scale ``scale`` and stress ``params.sigma``.

    Args:
      state, nb, packing, params: see the classes.
      scale: 1 + Delta(t) of this stage, scalar.
      config: static structure.
      status0: incoming status; nonzero skips the work.

    Returns:
      (state, nb, info, steps, status) with the shift remapped.
    """
    x = (state.s, state.shift)
    if disks.native_lists(nb.nbrs):
        out, _ = _relax_native(x, nb, packing, params, scale, config, status0)
    else:
        system = _system(packing, params, scale, state.shift, config)
        fire = relax.fire_params(params.dt_max, params.v0)
        out = relax.fire_relax(system, x, nb, fire, config.max_steps, status0)
    (s, shift), nb, wraps = _finish(packing)(out.x, out.aux, state.wraps)
    return ShearState(s, shift, wraps), nb, out.info, out.steps, out.status


relax_jit = jax.jit(relax_at, static_argnames=("config",))


def _relax_native(x, nb: Neighbors, packing: Packing, params: Params, scale, config, status0):
    """:func:`relax.fire_relax` on :func:`_system` from ``x = (s, shift)``, in the compiled
    kernel (:func:`jaxcreep.native.shear_fire`): the same steps, one call to the end.

    Returns:
      (:class:`relax.Relaxed` with ``x = (s, shift)``, the number of list builds).
    """
    s, shift = x
    fire = relax.fire_params(params.dt_max, params.v0)
    p = (params.sigma, params.v0, params.force_tol, params.stress_tol, params.flow_strain)
    p = jnp.stack([jnp.asarray(a, s.dtype) for a in (*p, fire.dt_start, fire.dt_max, shift)])
    status0 = jnp.asarray(status0, jnp.int32) | disks.neighbor_status(nb.nbrs)
    s, shift, idx, ref, box_ref, info, steps, status, builds = native.shear_fire(
        x,
        nb.nbrs.idx,
        nb.nbrs.reference_position,
        nb.box_ref,
        nb.reach,
        packing.radii,
        packing.lengths,
        boxes.deformation(scale, config.direction),
        p,
        status0,
        max_steps=config.max_steps,
        r_int=float(config.interaction_range),
        cutoff=float(config.cutoff),
        nan_bit=Status.NAN.value,
        flowing_bit=Status.FLOWING.value,
        overflow_bit=Status.NEIGHBOR_OVERFLOW.value,
        **relax.FIRE_CONSTANTS,
    )
    overflow = (status & Status.NEIGHBOR_OVERFLOW.value) != 0
    nb = Neighbors(disks.with_pairs(nb.nbrs, idx, ref, overflow), box_ref, nb.reach)
    info = Info(info[0], info[1], info[2], info[3] > 0)
    out = relax.Relaxed(
        (s, shift), nb, info, steps, relax.final_status(status, _converged(info, params))
    )
    return out, builds


def _finish(packing: Packing):
    """After a stage: remap the shift by multiples of l_x and relabel the list alike."""

    def finish(x, nb: Neighbors, wraps):
        s, shift, wraps, k = boxes.remap(x[0], x[1], wraps, packing.lengths)
        # Remapping relabels fractional coordinates but keeps every pair: the list
        # stays valid once its reference positions and box are relabelled alike.
        nbrs = dataclasses.replace(
            nb.nbrs, reference_position=boxes.relabel(nb.nbrs.reference_position, k)
        )
        box_ref = nb.box_ref.at[0, 1].add(-k * nb.box_ref[0, 0])
        return (s, shift), nb._replace(nbrs=nbrs, box_ref=box_ref), wraps

    return finish


def _record(state, packing, info, status_in, status, steps, failed_at) -> CycleRecord:
    """The cycle's record; ``failed_at`` counts only if the failure is new this cycle."""
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    return CycleRecord(
        strain=boxes.strain(state.shift, state.wraps, packing.lengths),
        stress=info.sigma_m,
        energy=info.energy,
        status=status,
        steps=steps,
        failed_increment=jnp.where((status != 0) & (status_in == 0), failed_at, -1),
        positions=boxes.cartesian(state.s, box),
        shift=state.shift,
    )


def _cycle(carry, index, packing: Packing, params: Params, config: HomogeneousConfig, active):
    state, nb, status = carry
    scales = schedules.breathing_scales(params.delta, config.increments)
    skip = jnp.where(index < active, 0, relax.SKIP).astype(jnp.int32)
    x0, finish = (state.s, state.shift), _finish(packing)
    if disks.native_lists(nb.nbrs):

        def relax_one(scale, x, nb, status):
            return _relax_native(x, nb, packing, params, scale, config, status)[0]

        out = relax.relax_stages(relax_one, finish, x0, nb, state.wraps, scales, status | skip)
    else:

        def system_at(scale, x_start):
            return _system(packing, params, scale, x_start[1], config)

        fire = relax.fire_params(params.dt_max, params.v0)
        out = relax.fire_stages(
            system_at, finish, x0, nb, state.wraps, scales, fire, config.max_steps, status | skip
        )
    new_status = out.status & ~relax.SKIP
    state = ShearState(out.x[0], out.x[1], out.extra)
    record = _record(state, packing, out.info, status, new_status, out.steps, out.failed_stage)
    return (state, out.aux, new_status), record


@functools.partial(jax.jit, static_argnames=("config", "cycles"))
def run_cycles(
    state: ShearState,
    nb: Neighbors,
    packing: Packing,
    params: Params,
    config: HomogeneousConfig,
    cycles: int,
    active=None,
    status=0,
):
    """Breathing cycles at fixed sigma, compiled as one ``lax.scan``.

    Args:
      state, nb, packing, params: start of the chunk (box square).
      config: static structure.
      cycles: compiled number of cycles in the chunk (static).
      active: traced number of cycles actually run (<= cycles; default all),
        so a shorter last chunk reuses the same program.
      status: incoming status (nonzero: nothing is done).

    Returns:
      (state, nb, status, records) with records a :class:`CycleRecord` of
      leading axis ``cycles`` (rows past ``active`` are meaningless).
    """
    active = cycles if active is None else active
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    nb = disks.rebuild(state.s, nb, box)
    body = functools.partial(_cycle, packing=packing, params=params, config=config, active=active)
    return relax.scan_cycles(body, state, nb, status, cycles)


def _overdamped_cycle(carry, index, packing, params, dynamics, config, active):
    state, nb, status = carry
    skip = jnp.where(index < active, 0, relax.SKIP).astype(jnp.int32)

    def system_at(phase):
        return _system(packing, params, 1.0 + params.delta * phase, state.shift, config)

    def rate(f, info):
        return f[0], dynamics.eta * (params.sigma - info.sigma_m)

    out = overdamped.cycle(system_at, rate, (state.s, state.shift), nb, dynamics, status | skip)
    new_status = out.status & ~relax.SKIP
    x, nb, wraps = _finish(packing)(out.x, out.aux, state.wraps)
    state = ShearState(x[0], x[1], wraps)
    record = _record(state, packing, out.info, status, new_status, out.steps, out.failed_step)
    return (state, nb, new_status), record


@functools.partial(jax.jit, static_argnames=("config", "cycles"))
def run_overdamped(
    state: ShearState,
    nb: Neighbors,
    packing: Packing,
    params: Params,
    dynamics: overdamped.Dynamics,
    config: HomogeneousConfig,
    cycles: int,
    active=None,
    status=0,
):
    """Breathing cycles under the paper's overdamped dynamics, as one ``lax.scan``.

    Explicit Euler for dr/dt = F and d(shift)/dt = eta (sigma - sigma_m) while
    the box breathes at constant rate (:func:`jaxcreep.overdamped.cycle`);
    the drop-in alternative to :func:`run_cycles`. The caller checks
    ``dynamics.dt`` against :func:`euler_bound`.

    Args:
      state, nb, packing, params, config, cycles, active, status: as
        :func:`run_cycles` (``force_tol``, ``stress_tol``, ``dt_max`` unused).
      dynamics: traced eta, dt, period.

    Returns:
      (state, nb, status, records); ``records.failed_increment`` is the Euler
      step at which a failure appeared, ``records.steps`` the steps done.
    """
    active = cycles if active is None else active
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    nb = disks.rebuild(state.s, nb, box)
    body = functools.partial(
        _overdamped_cycle,
        packing=packing,
        params=params,
        dynamics=dynamics,
        config=config,
        active=active,
    )
    return relax.scan_cycles(body, state, nb, status, cycles)


def euler_bound(state: ShearState, nb: Neighbors, packing: Packing, params: Params) -> float:
    """2 / lambda_max of the Hessian at ``state`` in the square box (power iteration)."""
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    return overdamped.stability_bound(state.s, nb.nbrs, box, packing.radii, params.v0)


# ----------------------------------------------------------------------------- host side


def random_packing(
    seed: int,
    n: int,
    packing_fraction: float = disks.PAPER_PACKING_FRACTION,
    radius_ratio: float = 2.0,
    dtype=jnp.float64,
):
    """Seeded random placement in a square box at the paper's density.

    Args:
      seed: PRNG seed.
      n: number of disks.
      packing_fraction: nominal N pi <R^2> / l^2 (default: the paper's, 0.938).
      radius_ratio: r_max / r_min.
      dtype: float dtype.

    Returns:
      (Packing, ShearState) before relaxation (shift 0).
    """
    _checks.integer("n", n, lo=2)
    _checks.integer("seed", seed, lo=0)
    _checks.in_range("packing_fraction", packing_fraction, 0.0, 2.0, lo_open=True)
    _checks.in_range("radius_ratio", radius_ratio, 1.0, 10.0)
    k_r, k_s = jax.random.split(jax.random.PRNGKey(seed))
    radii = disks.sample_radii(k_r, n, radius_ratio, dtype)
    side = disks.square_box_side(n, packing_fraction, radius_ratio)
    min_side = 2.0 * (disks.interaction_range(radius_ratio) + 1.0) * (1 + DELTA_ALLOCATION)
    if side < min_side:
        smallest = math.ceil(n * (min_side / side) ** 2)
        raise ValueError(
            f"n must be >= {smallest} at packing fraction {packing_fraction:.3g} and radius "
            f"ratio {radius_ratio:g}: the box side must be at least {min_side:.1f} (twice the "
            f"neighbor cutoff, compressed by 1 + {DELTA_ALLOCATION}); n = {n} gives {side:.1f}"
        )
    s = jax.random.uniform(k_s, (n, 2), dtype=dtype)
    lengths = jnp.array([side, side], dtype=dtype)
    return Packing(radii, lengths), ShearState(s, jnp.zeros((), dtype), jnp.zeros((), jnp.int32))


def neighbor_reach(packing: Packing, config: HomogeneousConfig):
    """The neighbor list's per-disk reach R_i + skin / 2 (:class:`jaxcreep.disks.Neighbors`).

    Any leading batch axes of ``packing`` are kept: a list shared by several
    packings (a sweep) takes each packing's own reach.
    """
    return disks.pair_reach(packing.radii, config.skin)


def allocate(
    state: ShearState,
    packing: Packing,
    config: HomogeneousConfig,
    delta=0.0,
    flow_strain=DEFAULTS["flow_strain"],
    extra_capacity: int = 0,
) -> Neighbors:
    """Allocate neighbors for the most deformed box a protocol reaches.

    The cell list is sized for a box compressed by ``1 + max(delta, 0.15)`` in
    both directions and tilted by ``l_x0 / 2 + flow_strain l_y0`` (the largest
    tilt between remaps), so the box never outgrows it.
    """
    lengths = packing.lengths
    d = max(abs(float(delta)), DELTA_ALLOCATION)
    worst = jnp.array(
        [[lengths[0], 0.5 * lengths[0] + float(flow_strain) * lengths[1]], [0.0, lengths[1]]]
    ) / (1.0 + d)
    box = boxes.box_matrix(lengths, state.shift, jnp.ones(2, lengths.dtype))
    reach = neighbor_reach(packing, config)
    nbrs = disks.allocate_neighbors(
        state.s,
        box,
        worst,
        config.cutoff,
        config.neighbor_format,
        config.capacity_multiplier,
        extra_capacity,
        reach,
    )
    return Neighbors(nbrs, box, reach)


def grow(
    nb: Neighbors, state: ShearState, packing: Packing, config: HomogeneousConfig, params: Params
) -> Neighbors:
    """Reallocate a neighbor list with more capacity after an overflow."""
    extra = max(8, nb.nbrs.max_occupancy // max(config.n, 1))
    return allocate(
        state, packing, config, float(params.delta), float(params.flow_strain), extra_capacity=extra
    )


def force_floor(packing: Packing, params: Params) -> float:
    """Smallest force tolerance the dtype can resolve in this box: 4 V0 l eps.

    Fractional positions in [0, 1) resolve real positions to l eps (eps the
    dtype's machine epsilon, l the larger box side); a contact of stiffness
    2 V0 turns that into a force error of 2 V0 l eps, and a disk with several
    contacts about twice that. float64 at l = 125: 1.1e-13; float32: 6e-5.
    """
    eps = float(jnp.finfo(packing.lengths.dtype).eps)
    return 4.0 * float(params.v0) * float(jnp.max(packing.lengths)) * eps


def check_precision(packing: Packing, params: Params) -> None:
    """Refuse a force tolerance below :func:`force_floor` (float32 cannot reach 1e-8).

    Raises:
      ValueError: naming force_tol, the floor, and what to change.
    """
    floor = force_floor(packing, params)
    if float(params.force_tol) < floor:
        name = jnp.dtype(packing.lengths.dtype).name
        raise ValueError(
            f"force_tol must be >= {floor:.2g} in {name} for this box (positions resolve to "
            f"l eps = {floor / (4 * float(params.v0)):.2g}); got {float(params.force_tol):.2g}: "
            "raise force_tol or use float64"
        )


def relax_state(state, packing, config, params, nb=None, scale=1.0, where="relaxation"):
    """Relax at one stage on the host side, reallocating on neighbor overflow.

    Returns:
      (state, nb, info, steps, status): status may carry FLOWING or
      NOT_CONVERGED, which the caller interprets; NaN raises.

    Raises:
      ValueError: if ``params.force_tol`` is below what the dtype resolves
        (:func:`check_precision`).
    """
    check_precision(packing, params)
    if nb is None:
        nb = allocate(state, packing, config, float(params.delta), float(params.flow_strain))
    scale = jnp.asarray(scale, packing.lengths.dtype)

    def run(nb):
        out = relax_jit(state, nb, packing, params, scale, config)
        return out[4], out

    status, (new_state, new_nb, info, steps, _), _ = disks.with_reallocation(
        run, lambda nb: grow(nb, state, packing, config, params), nb, where
    )
    if status & Status.NAN:
        raise SimulationError(status, where)
    return new_state, new_nb, info, int(steps), status


def prepare(
    seed: int,
    n: int,
    config: HomogeneousConfig | None = None,
    packing_fraction: float = disks.PAPER_PACKING_FRACTION,
    radius_ratio: float = 2.0,
    params: Params | None = None,
):
    """Random placement and relaxation to a stress-free (sigma = 0) equilibrium.

    Returns:
      (Packing, ShearState, Neighbors, HomogeneousConfig).

    Raises:
      SimulationError: if the relaxation does not converge.
    """
    config = config or HomogeneousConfig(n=n, radius_ratio=radius_ratio)
    packing, state = random_packing(seed, n, packing_fraction, radius_ratio)
    params = params or make_params(sigma=0.0)
    params = params._replace(sigma=jnp.zeros_like(params.sigma))
    state, nb, info, steps, status = relax_state(
        state, packing, config, params, where="preparation"
    )
    if status:
        raise SimulationError(status, "preparation (relaxation after random placement)")
    return packing, state, nb, config


class CriticalStress(NamedTuple):
    """Result of the descending-stress protocol.

    Attributes:
      sigma_c: first stress (from above) at which the system arrests.
      sigmas: stresses tried, descending.
      arrested: whether each relaxation converged.
      strain: strain after each relaxation.
      state, nb: the arrested configuration at sigma_c.
    """

    sigma_c: float
    sigmas: np.ndarray
    arrested: np.ndarray
    strain: np.ndarray
    state: Any
    nb: Any


def critical_stress(
    packing,
    state,
    config,
    nb=None,
    sigma_start=0.02,
    sigma_step=0.0005,
    params: Params | None = None,
    progress=None,
) -> CriticalStress:
    """sigma_c from above: flow at ``sigma_start``, lower in steps until the shift arrests.

    At each stress FIRE relaxes (positions and shift) for up to
    ``config.max_steps`` steps; the system is flowing if the strain moves by
    more than ``params.flow_strain`` or the cap is hit, arrested if it
    converges. Stresses are lowered by ``sigma_step`` from ``sigma_start``.

    Raises:
      ValueError: for bad arguments; RuntimeError if it flows down to sigma = 0
        or is already arrested at ``sigma_start``.
    """
    _checks.positive("sigma_start", sigma_start)
    _checks.in_range("sigma_step", sigma_step, 0.0, sigma_start, lo_open=True)
    params = params or make_params()
    sigmas, arrested, strains = [], [], []
    sigma = float(sigma_start)
    while sigma > 0:
        p = params._replace(sigma=jnp.asarray(sigma, params.sigma.dtype))
        state, nb, info, steps, status = relax_state(
            state, packing, config, p, nb, where=f"critical stress at sigma={sigma}"
        )
        sigmas.append(sigma)
        arrested.append(status == 0)
        strains.append(float(boxes.strain(state.shift, state.wraps, packing.lengths)))
        if progress is not None:
            progress(sigma, status, strains[-1], steps)
        if status == 0:
            if len(sigmas) == 1:
                raise RuntimeError(
                    f"sigma_start={sigma_start} does not make the system flow; raise sigma_start"
                )
            return CriticalStress(
                sigma, np.array(sigmas), np.array(arrested), np.array(strains), state, nb
            )
        sigma = round(sigma - sigma_step, 12)
    raise RuntimeError("the system flowed down to sigma = 0: it is not rigid (below jamming?)")
