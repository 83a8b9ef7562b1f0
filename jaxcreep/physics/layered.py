"""The layered scene's physics: a granular slope on a wall under gravity, breathing near its
surface (:class:`Slope`; the scene :class:`jaxcreep.scenes.layered.Layered` adds its
preparation and its files' summary).

Composition: disks (pair energy, neighbor list) + a harmonic wall at y = 0 +
gravity m_i (g_x, -g_y) + a frozen buffer + the depth profile Delta(y) +
FIRE. No Lees-Edwards shift, no stress feedback. The mass m_i is pi R_i^2 (the
paper's text) or R_i^2 (what the paper's layered numbers imply), the scene's
``weight`` (:func:`masses`).

Coordinates: periodic in x (l_x), free in y. Positions are stored as
fractional coordinates of a fixed box ``diag(l_x, l_y)`` whose height l_y is
three times the layer's, so that the periodic wrap in y never acts; each
disk's x image count is tracked, so x is known unwrapped.

Breathing: in each cycle, a mobile disk's amplitude is ``Delta_i = Delta(y_i)``
with y_i its height and the surface height measured from the packing at the
start of the cycle; radii go ``R_i (1 + Delta_i lambda)``, lambda 0 -> 1 -> 0.
Masses stay those of the base radii (the grains swell, their weight does
not change). On the CPU each relaxation runs in the compiled engine
(:func:`jaxcreep.native.fire` with the terms of ``layered.cc``, tested against
the XLA loop on :meth:`Slope.system`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import _checks, disks, hessian, native, relax, schedules
from ..native import terms
from ..scene import Scene
from ..status import Status

#: Nominal packing fraction of a settled layer (used only to size boxes and validate).
SETTLED_PACKING_FRACTION = 0.84

#: The weight conventions (:func:`masses`): disk i weighs pi R_i^2 (g_x, -g_y) or
#: R_i^2 (g_x, -g_y).
WEIGHTS = ("pi_r2", "r2")


class Params(NamedTuple):
    """Traced parameters.

    Attributes:
      gx, gy: gravity components; the weight of disk i is m_i (gx, -gy), m_i from
        :func:`masses` (the scene's ``weight``).
      delta0: breathing amplitude at the free surface.
      y0: height below which the amplitude is 0.
      force_tol: convergence when max |F_i| over mobile disks < force_tol.
      dt_max: largest FIRE step (at V0 = 1; scaled by V0^-1/2).
      flow_distance: a relaxation in which the mobile disks move farther than
        this on average (in x) is FLOWING. The default, 50 r_min, is far above
        the elastic response of one quasistatic step (a layer 100 high sheared
        by a g_x step of 5e-5 moves its top by about 1) and above the finite
        slides that still arrest (measured: up to about 10 at N = 500,
        l_x = 31.25); a slope above its rest angle runs past it.
      v0: energy scale V0 of the pairs.
      wall_stiffness: wall energy k_w V0 (R_i - y_i)^2 for y_i < R_i. The default
        k_w = 10 keeps every centre above the wall under the paper's column
        weight (N = 2000 on l_x = 125 at g_y = 0.01 loads a bottom disk with
        about 2.3 R; the pair stiffness, k_w = 1, would sink its centre to
        y = -0.17 R). Only deposition touches the wall: afterwards every disk
        below y_b > 2 r_max is frozen.
      tilt_step: g_x / g_y is raised to its value in steps of this size before
        the cycles (:meth:`Slope.load`).
    """

    gx: jax.Array
    gy: jax.Array
    delta0: jax.Array
    y0: jax.Array
    force_tol: jax.Array
    dt_max: jax.Array
    flow_distance: jax.Array
    v0: jax.Array
    wall_stiffness: jax.Array
    tilt_step: jax.Array


# The Params class under a name that annotations inside the scene class can use (there
# ``Params`` is the class attribute).
_ParamsT = Params


class Packing(NamedTuple):
    """Traced, fixed during a run.

    Attributes:
      radii: base radii, shape (N,).
      lengths: (l_x, l_y) of the simulation box (l_y well above the surface).
      frozen: which disks are frozen (the buffer), shape (N,) bool.
    """

    radii: jax.Array
    lengths: jax.Array
    frozen: jax.Array


class SlopeState(NamedTuple):
    """FIRE's coordinates: fractional positions (N, 2) and x image counts (N,) int32."""

    s: jax.Array
    images: jax.Array


class Info(NamedTuple):
    energy: jax.Array
    max_force: jax.Array
    finite: jax.Array


class CycleRecord(NamedTuple):
    """Per cycle (leading axis).

    ``x``, ``y``: unwrapped positions at the cycle's end, (N,) each;
    ``x_max``, ``y_max``: at maximum expansion (lambda = 1); ``surface``: the
    surface height measured at the cycle's start; ``virial``: each disk's share of
    the pair virial at the cycle's end (:func:`jaxcreep.disks.pair_virials`, (N,));
    status and FIRE steps;
    ``failed_increment``: first failing increment or -1.
    """

    x: jax.Array
    y: jax.Array
    x_max: jax.Array
    y_max: jax.Array
    surface: jax.Array
    virial: jax.Array
    status: jax.Array
    steps: jax.Array
    failed_increment: jax.Array


@dataclasses.dataclass(frozen=True)
class Setup:
    """Host-side settings of a layered run.

    Attributes:
      lx: width of the periodic strip (r_min).
      yb: height of the frozen buffer: disks below it are frozen after deposition.
      bin_width: height bins of the creep profile (r_min).
    """

    lx: float = 31.25
    yb: float = 10.0
    bin_width: float = 5.0

    def __post_init__(self):
        _checks.positive("lx", self.lx)
        _checks.in_range("yb", self.yb, 0.0)
        _checks.positive("bin_width", self.bin_width)


class _Engine(NamedTuple):
    """The compiled engine's parameters, in the order of ``layered.cc``'s ``Params``
    (checked at import, :func:`jaxcreep.native.terms.check`)."""

    v0: jax.Array
    force_tol: jax.Array
    dt_start: jax.Array
    dt_max: jax.Array
    flow_distance: jax.Array
    gx: jax.Array
    gy: jax.Array
    wall_k: jax.Array
    lx: jax.Array
    ly: jax.Array


terms.check("layered", _Engine._fields, Info._fields)


def unwrapped(state: SlopeState, packing: Packing):
    """Real positions with x unwrapped (image counts added), shape (N, 2)."""
    s = state.s.at[:, 0].add(state.images.astype(state.s.dtype))
    return s * packing.lengths


def masses(radii, weight: str = "pi_r2"):
    """The masses m_i of disks of base radii R_i: disk i weighs m_i (g_x, -g_y).

    ``weight="pi_r2"``: m_i = pi R_i^2, the disk's area, as the paper's text writes
    the weight. ``weight="r2"``: m_i = R_i^2, what the paper's layered numbers imply
    (its rest angle g_x / g_y = 0.09 at g_y = 0.01 is this model's at g_y = 0.01 / pi
    with pi R_i^2, docs/reproduction.md). The two differ only by the factor pi: "r2"
    at g is "pi_r2" at g / pi.

    Args:
      radii: base radii R_i (r_min), shape (N,) (any shape).
      weight: one of :data:`WEIGHTS`.

    Returns:
      m_i (r_min^2), the shape of ``radii``.

    Raises:
      ValueError: if ``weight`` is not one of :data:`WEIGHTS`.
    """
    _checks.choice("weight", weight, WEIGHTS)
    return jnp.pi * radii**2 if weight == "pi_r2" else radii**2


def external_energy(r, radii_now, mass, params: Params):
    """Wall and gravity energy of real positions ``r`` (x unwrapped), per disk.

    Wall: k_w V0 (R_i - y_i)^2 for y_i < R_i (current radius). Gravity: potential
    of the force m_i (g_x, -g_y).

    Args:
      r: positions (r_min), x unwrapped, shape (N, 2).
      radii_now: current radii (r_min), shape (N,).
      mass: m_i (:func:`masses`, of the base radii), shape (N,).
      params: the scene's Params.

    Returns:
      Energies (V0), shape (N,).
    """
    y = r[:, 1]
    k = params.wall_stiffness * params.v0
    wall = k * jnp.where(y < radii_now, (radii_now - y) ** 2, 0.0)
    return wall + mass * (params.gy * y - params.gx * r[:, 0])


def surface_height(state: SlopeState, packing: Packing, bins: int):
    """Free-surface height: mean over ``bins`` x bins of the highest disk top y_i + R_i."""
    r = unwrapped(state, packing)
    col = jnp.clip(jnp.floor(state.s[:, 0] * bins).astype(jnp.int32), 0, bins - 1)
    top = jax.ops.segment_max(r[:, 1] + packing.radii, col, num_segments=bins)
    return jnp.mean(top)


def layer_height(n: int, lx: float, radius_ratio: float = 2.0) -> float:
    """Expected height of a settled layer of ``n`` disks on a floor of width ``lx``."""
    mean_r2 = (radius_ratio**3 - 1.0) / (3.0 * (radius_ratio - 1.0))
    return n * math.pi * mean_r2 / (lx * SETTLED_PACKING_FRACTION)


@dataclasses.dataclass(frozen=True)
class Slope(Scene):
    """The layered scene's physics: its static structure, its compiled systems and its
    geometry; no preparation (the scene :class:`jaxcreep.scenes.layered.Layered` adds it).

    Attributes:
      n: number of disks.
      increments: quasistatic increments per half cycle.
      max_steps: FIRE force evaluations per relaxation.
      radius_ratio: r_max / r_min.
      max_delta: largest Delta0 the neighbor cutoff is sized for.
      skin: neighbor-list skin.
      capacity_multiplier: neighbor-list headroom.
      surface_bins: x bins for measuring the surface height.
      weight: the weight convention, one of :data:`WEIGHTS` (:func:`masses`):
        ``"pi_r2"`` (pi R_i^2 (g_x, -g_y), the paper's text, the default) or ``"r2"``
        (R_i^2 (g_x, -g_y), what the paper's layered numbers imply: g_y = 0.01 with
        ``"r2"`` is g_y = 0.01 / pi with ``"pi_r2"``).
    """

    name: ClassVar[str] = "layered"
    Params: ClassVar[type] = Params
    Packing: ClassVar[type] = Packing
    State: ClassVar[type] = SlopeState
    Record: ClassVar[type] = CycleRecord
    Setup: ClassVar[type] = Setup
    DEFAULTS: ClassVar[dict] = dict(
        gx=0.0,
        gy=0.01,
        delta0=0.0,
        y0=45.0,
        force_tol=1e-8,
        dt_max=0.4,
        flow_distance=50.0,
        v0=1.0,
        wall_stiffness=10.0,
        tilt_step=0.005,
    )
    CHOICES: ClassVar[dict] = dict(weight=WEIGHTS)
    grid_names: ClassVar[tuple] = ("gx", "delta0", "y0")
    sweep_records: ClassVar[tuple] = ("x", "y", "surface", "virial", "steps", "status")
    dynamics_fields: ClassVar[tuple] = ("dt", "period", "hold")
    keeps_top: ClassVar[bool] = True

    n: int
    increments: int = 20
    max_steps: int = 100_000
    radius_ratio: float = 2.0
    max_delta: float = 0.15
    skin: float = 1.0
    capacity_multiplier: float = 1.5
    surface_bins: int = 8
    weight: str = "pi_r2"

    def __post_init__(self):
        _checks.integer("n", self.n, lo=2)
        _checks.integer("increments", self.increments, lo=1)
        _checks.integer("max_steps", self.max_steps, lo=1)
        _checks.in_range("radius_ratio", self.radius_ratio, 1.0, 10.0)
        _checks.in_range("max_delta", self.max_delta, 0.0, 1.0)
        _checks.positive("skin", self.skin)
        _checks.in_range("capacity_multiplier", self.capacity_multiplier, 1.0, 10.0)
        _checks.integer("surface_bins", self.surface_bins, lo=1)
        _checks.choice("weight", self.weight, WEIGHTS)

    @property
    def interaction_range(self) -> float:
        return disks.interaction_range(self.radius_ratio) * (1.0 + self.max_delta)

    @property
    def cutoff(self) -> float:
        return self.interaction_range + self.skin

    # ------------------------------------------------------------------ parameters

    def make_params(self, dtype=jnp.float64, **values) -> _ParamsT:
        v = _checks.with_defaults(self.DEFAULTS, values)
        _checks.finite("gx", v["gx"])
        _checks.positive("gy", v["gy"])
        _checks.in_range("delta0", v["delta0"], 0.0, self.max_delta)
        _checks.finite("y0", v["y0"])
        _checks.positive("force_tol", v["force_tol"])
        _checks.in_range("dt_max", v["dt_max"], 0.0, 2.0, lo_open=True)
        _checks.positive("flow_distance", v["flow_distance"])
        _checks.positive("v0", v["v0"])
        _checks.positive("wall_stiffness", v["wall_stiffness"])
        _checks.in_range("tilt_step", v["tilt_step"], 0.0, 1.0, lo_open=True)
        return Params(**{k: jnp.asarray(v[k], dtype) for k in Params._fields})

    def validate(self, params, setup) -> None:
        """The slope geometry: lx wide enough for the cutoff, yb and y0 inside the layer.

        Raises:
          ValueError: naming the parameter (lx too narrow for the cutoff, yb or y0
            outside the layer, y0 below yb).
        """
        lx, yb, y0 = setup.lx, setup.yb, _checks.finite("y0", params.y0)
        if lx < 2 * self.cutoff:
            raise ValueError(
                f"lx must be at least {2 * self.cutoff:.1f} (twice the neighbor cutoff); got {lx}"
            )
        h = layer_height(self.n, lx, self.radius_ratio)
        if y0 < yb:
            raise ValueError(
                f"y0 must be at least yb = {yb} (breathing above the buffer); got {y0}"
            )
        if yb >= 0.8 * h:
            raise ValueError(
                f"yb must be below most of the layer (about {h:.1f} high for n={self.n}, "
                f"lx={lx}); got {yb}"
            )
        if y0 >= 0.95 * h:
            raise ValueError(
                f"y0 must be below the free surface (about {h:.1f} for n={self.n}, lx={lx}); "
                f"got {y0}"
            )

    # ------------------------------------------------------------------ compiled physics

    def box(self, state, packing):
        """The fixed box matrix diag(l_x, l_y)."""
        return jnp.diag(packing.lengths)

    def context(self, state, packing, params):
        """Per-disk breathing amplitude Delta(y_i) for the coming cycle (0 for frozen disks),
        and the surface height it was measured from."""
        h = surface_height(state, packing, self.surface_bins)
        y = unwrapped(state, packing)[:, 1]
        d = schedules.depth_profile(y, params.delta0, params.y0, h)
        return jnp.where(packing.frozen, 0.0, d), h

    def system(self, packing, params, context, phase, x_start, compiled) -> relax.System:
        delta_i, _ = context
        radii_now = packing.radii * (1.0 + delta_i * phase)
        box = self.box(x_start, packing)
        mobile = ~packing.frozen
        mass = masses(packing.radii, self.weight)

        def external(s, images):
            r = unwrapped(SlopeState(s, images), packing)
            return jnp.sum(external_energy(r, radii_now, mass, params))

        def forces(x, aux, live):
            pair, g_pair, _ = disks.energy_and_gradients(
                x.s, aux.nbrs, box, radii_now, params.v0, live
            )
            u_ext, g_ext = jax.value_and_grad(external)(x.s, x.images)
            u, g_s = pair + u_ext, g_pair + g_ext
            f = jnp.where(mobile[:, None], -g_s / packing.lengths, 0.0)
            max_force = jnp.sqrt(jnp.max(jnp.sum(f * f, axis=-1)))
            finite = jnp.isfinite(u) & jnp.all(jnp.isfinite(f))
            return f, Info(u, max_force, finite)

        def displace(x, dx):
            s = x.s + dx / packing.lengths
            k = jnp.floor(s[:, 0])
            s = s.at[:, 0].add(-k)
            return SlopeState(s, x.images + k.astype(x.images.dtype))

        def refresh(x, aux):
            return disks.refresh(x.s, aux, box, self.interaction_range, self.cutoff)

        def converged(info):
            return info.max_force < params.force_tol

        def failure(x, info, aux):
            moved = (x.s[:, 0] - x_start.s[:, 0] + (x.images - x_start.images)) * packing.lengths[0]
            # Macroscopic flow: the mean, not the largest, displacement of the mobile
            # disks (a lone surface grain rolling down is not an avalanche).
            mean_moved = jnp.sum(jnp.where(mobile, jnp.abs(moved), 0.0)) / jnp.sum(mobile)
            flowing = mean_moved > params.flow_distance
            escaped = jnp.any((x.s[:, 1] < 0) | (x.s[:, 1] >= 1))
            bits = jnp.where(info.finite, 0, Status.NAN.value)
            bits |= jnp.where(flowing & info.finite, Status.FLOWING.value, 0)
            bits |= jnp.where(escaped, Status.ESCAPED.value, 0)
            return bits.astype(jnp.int32) | disks.neighbor_status(aux.nbrs)

        def velocity_like(x):
            return jnp.zeros_like(x.s)

        def energy(x, aux):  # the forces are -dU/dr = -(dU/ds) / l
            pair = disks.energy_on(x.s, aux.nbrs, box, radii_now, params.v0)
            return pair + external(x.s, x.images)

        return relax.System(
            forces,
            displace,
            refresh,
            converged,
            failure,
            velocity_like,
            energy,
            self._engine(packing, params, mass, radii_now, converged) if compiled else None,
        )

    def _engine(self, packing, params, mass, radii_now, converged):
        """The System's ``engine``: one relaxation in the compiled engine with this scene's
        terms (``layered.cc``): pairs at the contact radii ``radii_now``, wall, gravity on
        ``mass``, the frozen buffer held."""
        mobile = ~packing.frozen

        def engine(x, aux, fire, max_steps, status0):
            p = _Engine(
                v0=params.v0,
                force_tol=params.force_tol,
                dt_start=fire.dt_start,
                dt_max=fire.dt_max,
                flow_distance=params.flow_distance,
                gx=params.gx,
                gy=params.gy,
                wall_k=params.wall_stiffness * params.v0,
                lx=packing.lengths[0],
                ly=packing.lengths[1],
            )
            disk = jnp.stack([mass, mobile.astype(mass.dtype)])
            given = native.EngineInput(p, jnp.zeros(0, x.s.dtype), x.images, radii_now, disk)
            s, _, images, nb, info, steps, status = self.relax_in_engine(
                x, aux, max_steps, status0, given, Info
            )
            return relax.finished(SlopeState(s, images), nb, info, steps, status, converged(info))

        return engine

    def tilt_ratios(self, params):
        """The g_x / g_y of each stage of :meth:`load`: ``tilt_step`` apart up to g_x / g_y.

        Returns:
          (ratio of stage k, as a function of a traced k; the number of stages, traced int32).
        """
        target = params.gx / params.gy
        size = jnp.abs(target)
        count = jnp.maximum(jnp.ceil(size / params.tilt_step * (1 - 1e-12)), 1).astype(jnp.int32)

        def ratio(k):
            return jnp.sign(target) * jnp.minimum((k + 1) * params.tilt_step, size)

        return ratio, count

    def load(self, state, nb, packing, params, compiled) -> relax.Relaxed:
        """Tilt: raise g_x / g_y by ``tilt_step`` to its value, relaxing at every stage.

        A sudden full g_x would be met by FIRE's inertia and overshoot; raising it
        the way :func:`rest_angle` does keeps the tilted slope on the quasistatic
        branch. A failing stage (FLOWING: above the rest angle) stops the tilt;
        ``failed_stage`` says which.
        """
        ratio, count = self.tilt_ratios(params)
        context = self.context(state, packing, params)
        phase = jnp.zeros_like(params.gx)
        first = self.relax_stage(
            packing, params._replace(gx=ratio(0) * params.gy), context, state, nb, phase, compiled
        )

        def cond(c):
            k, out = c
            return (k < count) & (out.status == 0)

        def body(c):
            k, out = c
            skip = jnp.where(cond(c), 0, relax.SKIP)
            p = params._replace(gx=ratio(k) * params.gy)
            new = self.relax_stage(packing, p, context, out.x, out.aux, phase, compiled, skip)
            new = new._replace(
                steps=out.steps + new.steps,
                status=new.status & ~relax.SKIP,
                failed_stage=jnp.where((new.status & ~relax.SKIP) != 0, k, -1).astype(jnp.int32),
            )
            return k + 1, new

        first = first._replace(failed_stage=jnp.where(first.status != 0, 0, -1))
        return jax.lax.while_loop(cond, body, (jnp.ones((), jnp.int32), first))[1]

    def load_where(self, params, stage: int) -> str:
        ratio = float(self.tilt_ratios(params)[0](stage))
        target = float(params.gx) / float(params.gy)
        return (
            f"tilting: the slope flowed at gx/gy = {ratio:.4g} on the way to {target:.4g}, "
            "above its rest angle"
        )

    def record(self, packing, params, context, state, nb, top, info, status, steps, failed):
        r, r_max = unwrapped(state, packing), unwrapped(top, packing)
        virial = disks.pair_virials(
            state.s, nb.nbrs, self.box(state, packing), packing.radii, params.v0
        )
        return CycleRecord(
            r[:, 0], r[:, 1], r_max[:, 0], r_max[:, 1], context[1], virial, status, steps, failed
        )

    def rate(self, params, dynamics, f, info):
        return f

    def euler_bound(self, state, nb, packing, params) -> float:
        """2 / lambda_max of the pair Hessian at the largest radii of the coming cycle."""
        delta_i, _ = self.context(state, packing, params)
        radii = packing.radii * (1.0 + delta_i)
        return hessian.stability_bound(state.s, nb.nbrs, self.box(state, packing), radii, params.v0)

    def positions(self, state, packing):
        """Unwrapped positions (N, 2)."""
        return unwrapped(state, packing)

    def neighbor_reach(self, packing):
        """Contact radii grow to R_i (1 + Delta_i) <= R_i (1 + max_delta) while breathing."""
        return disks.pair_reach(packing.radii * (1.0 + self.max_delta), self.skin)

    def cycle_reach(self, packing, context):
        """R_i (1 + Delta_i) + skin / 2: each disk's own largest radius in the cycle (frozen
        and deep disks do not breathe), not the R_i (1 + max_delta) the list is sized for."""
        delta_i, _ = context
        return disks.pair_reach(packing.radii * (1.0 + delta_i), self.skin)

    def occupied_area(self, packing) -> float:
        lx = float(np.asarray(packing.lengths)[..., 0].max())
        return lx * layer_height(self.n, lx, self.radius_ratio)

    def allocate(self, state, packing, params, extra_capacity: int = 0) -> disks.Neighbors:
        """Neighbor list for the fixed box (host side)."""
        box = self.box(state, packing)
        reach = self.neighbor_reach(packing)
        nbrs = disks.allocate_neighbors(
            state.s,
            box,
            box,
            disks.ListLayout(self.cutoff, capacity_multiplier=self.capacity_multiplier),
            extra_capacity,
            reach,
        )
        return disks.Neighbors(nbrs, box, reach)
