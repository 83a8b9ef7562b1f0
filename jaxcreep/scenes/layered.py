"""The layered scene: a granular slope on a wall under gravity, breathing near its surface.

Composition: disks (pair energy, neighbor list) + a harmonic wall at y = 0 +
gravity pi R_i^2 (g_x, -g_y) + a frozen buffer + the depth profile Delta(y) +
FIRE. No Lees-Edwards shift, no stress feedback.

Coordinates: periodic in x (l_x), free in y. Positions are stored as
fractional coordinates of a fixed box ``diag(l_x, l_y)`` whose height l_y is
three times the layer's, so that the periodic wrap in y never acts; each
disk's x image count is tracked, so x is known unwrapped.

Breathing: in each cycle, a mobile disk's amplitude is ``Delta_i = Delta(y_i)``
with y_i its height and the surface height measured from the packing at the
start of the cycle; radii go ``R_i (1 + Delta_i lambda)``, lambda 0 -> 1 -> 0.
Masses stay pi R_i^2 with the base radii (the grains swell, their weight does
not change).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import _checks, disks, overdamped, relax, schedules
from ..status import SimulationError, Status

#: Nominal packing fraction of a settled layer (used only to size boxes and validate).
SETTLED_PACKING_FRACTION = 0.84


@dataclasses.dataclass(frozen=True)
class LayeredConfig:
    """Static structure of a layered program.

    Attributes:
      n: number of disks.
      increments: quasistatic increments per half cycle.
      max_steps: FIRE force evaluations per relaxation.
      radius_ratio: r_max / r_min.
      max_delta: largest Delta0 the neighbor cutoff is sized for.
      skin: neighbor-list skin.
      capacity_multiplier: neighbor-list headroom.
      surface_bins: x bins for measuring the surface height.
    """

    n: int
    increments: int = 20
    max_steps: int = 100_000
    radius_ratio: float = 2.0
    max_delta: float = 0.15
    skin: float = 1.0
    capacity_multiplier: float = 1.5
    surface_bins: int = 8

    def __post_init__(self):
        _checks.integer("n", self.n, lo=2)
        _checks.integer("increments", self.increments, lo=1)
        _checks.integer("max_steps", self.max_steps, lo=1)
        _checks.in_range("radius_ratio", self.radius_ratio, 1.0, 10.0)
        _checks.in_range("max_delta", self.max_delta, 0.0, 1.0)
        _checks.positive("skin", self.skin)
        _checks.in_range("capacity_multiplier", self.capacity_multiplier, 1.0, 10.0)
        _checks.integer("surface_bins", self.surface_bins, lo=1)

    @property
    def interaction_range(self) -> float:
        return disks.interaction_range(self.radius_ratio) * (1.0 + self.max_delta)

    @property
    def cutoff(self) -> float:
        return self.interaction_range + self.skin


class Params(NamedTuple):
    """Traced parameters.

    Attributes:
      gx, gy: gravity components; the weight of disk i is pi R_i^2 (gx, -gy).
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
    """

    gx: Any
    gy: Any
    delta0: Any
    y0: Any
    force_tol: Any
    dt_max: Any
    flow_distance: Any
    v0: Any
    wall_stiffness: Any


DEFAULTS = dict(
    gx=0.0,
    gy=0.01,
    delta0=0.0,
    y0=45.0,
    force_tol=1e-8,
    dt_max=0.4,
    flow_distance=50.0,
    v0=1.0,
    wall_stiffness=10.0,
)


def make_params(dtype=jnp.float64, max_delta=0.15, **values) -> Params:
    """Validated :class:`Params`; unspecified fields take DEFAULTS.

    Raises:
      ValueError: naming the parameter and its allowed range.
    """
    v = _checks.with_defaults(DEFAULTS, values)
    _checks.finite("gx", v["gx"])
    _checks.positive("gy", v["gy"])
    _checks.in_range("delta0", v["delta0"], 0.0, max_delta)
    _checks.finite("y0", v["y0"])
    _checks.positive("force_tol", v["force_tol"])
    _checks.in_range("dt_max", v["dt_max"], 0.0, 2.0, lo_open=True)
    _checks.positive("flow_distance", v["flow_distance"])
    _checks.positive("v0", v["v0"])
    _checks.positive("wall_stiffness", v["wall_stiffness"])
    return Params(**{k: jnp.asarray(v[k], dtype) for k in Params._fields})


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
    """Fractional positions (N, 2) and x image counts (N,) int32."""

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
    surface height measured at the cycle's start; status and FIRE steps;
    ``failed_increment``: first failing increment or -1.
    """

    x: jax.Array
    y: jax.Array
    x_max: jax.Array
    y_max: jax.Array
    surface: jax.Array
    status: jax.Array
    steps: jax.Array
    failed_increment: jax.Array


def box_of(packing: Packing):
    """The fixed box matrix diag(l_x, l_y)."""
    return jnp.diag(packing.lengths)


def unwrapped(state: SlopeState, packing: Packing):
    """Real positions with x unwrapped (image counts added), shape (N, 2)."""
    s = state.s.at[:, 0].add(state.images.astype(state.s.dtype))
    return s * packing.lengths


def external_energy(r, radii_now, packing: Packing, params: Params):
    """Wall and gravity energy of real positions ``r`` (x unwrapped), per disk.

    Wall: k_w V0 (R_i - y_i)^2 for y_i < R_i (current radius). Gravity: potential
    of the force pi R_i^2 (g_x, -g_y) with the base radii.

    Returns:
      Shape (N,).
    """
    y = r[:, 1]
    k = params.wall_stiffness * params.v0
    wall = k * jnp.where(y < radii_now, (radii_now - y) ** 2, 0.0)
    mass = jnp.pi * packing.radii**2
    return wall + mass * (params.gy * y - params.gx * r[:, 0])


def surface_height(state: SlopeState, packing: Packing, bins: int):
    """Free-surface height: mean over ``bins`` x bins of the highest disk top y_i + R_i."""
    r = unwrapped(state, packing)
    col = jnp.clip(jnp.floor(state.s[:, 0] * bins).astype(jnp.int32), 0, bins - 1)
    top = jax.ops.segment_max(r[:, 1] + packing.radii, col, num_segments=bins)
    return jnp.mean(top)


def _system(packing: Packing, params: Params, radii_now, x_start, config: LayeredConfig):
    box = box_of(packing)
    mobile = ~packing.frozen

    def external(s, images):
        r = unwrapped(SlopeState(s, images), packing)
        return jnp.sum(external_energy(r, radii_now, packing, params))

    def forces(x, aux, live):
        s, images = x
        pair, g_pair, _ = disks.energy_and_gradients(s, aux.nbrs, box, radii_now, params.v0, live)
        u_ext, g_ext = jax.value_and_grad(external)(s, images)
        u, g_s = pair + u_ext, g_pair + g_ext
        f = jnp.where(mobile[:, None], -g_s / packing.lengths, 0.0)
        max_force = jnp.sqrt(jnp.max(jnp.sum(f * f, axis=-1)))
        finite = jnp.isfinite(u) & jnp.all(jnp.isfinite(f))
        return f, Info(u, max_force, finite)

    def displace(x, dx):
        s, images = x
        s = s + dx / packing.lengths
        k = jnp.floor(s[:, 0])
        s = s.at[:, 0].add(-k)
        return (s, images + k.astype(images.dtype))

    def refresh(x, aux):
        return disks.refresh(x[0], aux, box, config.interaction_range, config.cutoff)

    def converged(info):
        return info.max_force < params.force_tol

    def failure(x, _x0, info, aux):
        s, images = x
        moved = (s[:, 0] - x_start[0][:, 0] + (images - x_start[1])) * packing.lengths[0]
        # Macroscopic flow: the mean, not the largest, displacement of the mobile
        # disks (a lone surface grain rolling down is not an avalanche).
        mean_moved = jnp.sum(jnp.where(mobile, jnp.abs(moved), 0.0)) / jnp.sum(mobile)
        flowing = mean_moved > params.flow_distance
        escaped = jnp.any((s[:, 1] < 0) | (s[:, 1] >= 1))
        bits = jnp.where(info.finite, 0, Status.NAN.value)
        bits |= jnp.where(flowing & info.finite, Status.FLOWING.value, 0)
        bits |= jnp.where(escaped, Status.ESCAPED.value, 0)
        return bits.astype(jnp.int32) | disks.neighbor_status(aux.nbrs)

    def velocity_like(x):
        return jnp.zeros_like(x[0])

    return relax.System(forces, displace, refresh, converged, failure, velocity_like)


def relax_at(
    state: SlopeState,
    nb,
    packing: Packing,
    params: Params,
    radii_now,
    config: LayeredConfig,
    status0=0,
):
    """Relax to force balance with the current radii.

    Returns:
      (state, nb, info, steps, status).
    """
    x0 = (state.s, state.images)
    system = _system(packing, params, radii_now, x0, config)
    fire = relax.fire_params(params.dt_max, params.v0)
    out = relax.fire_relax(system, x0, nb, fire, config.max_steps, status0)
    return SlopeState(*out.x), out.aux, out.info, out.steps, out.status


relax_jit = jax.jit(relax_at, static_argnames=("config",))


def amplitudes(state: SlopeState, packing: Packing, params: Params, config: LayeredConfig):
    """Per-disk breathing amplitude Delta(y_i) for the coming cycle (0 for frozen disks)."""
    h = surface_height(state, packing, config.surface_bins)
    y = unwrapped(state, packing)[:, 1]
    d = schedules.depth_profile(y, params.delta0, params.y0, h)
    return jnp.where(packing.frozen, 0.0, d), h


def _cycle(carry, index, packing, params, config, active):
    state, nb, status = carry
    delta_i, h = amplitudes(state, packing, params, config)
    phases = schedules.breathing_phases(config.increments, state.s.dtype)

    def stage(state, nb, phase, status_in):
        radii_now = packing.radii * (1.0 + delta_i * phase)
        state, nb, info, steps, status = relax_at(
            state, nb, packing, params, radii_now, config, status_in
        )
        return state, nb, unwrapped(state, packing), steps, status

    out = relax.run_stages(stage, state, nb, phases, status, index < active)
    r = unwrapped(out.state, packing)
    r_max = out.per_stage[config.increments - 1]  # lambda = 1
    record = CycleRecord(
        r[:, 0], r[:, 1], r_max[:, 0], r_max[:, 1], h, out.status, out.steps, out.failed_stage
    )
    return (out.state, out.aux, out.status), record


@functools.partial(jax.jit, static_argnames=("config", "cycles"))
def run_cycles(
    state: SlopeState,
    nb,
    packing: Packing,
    params: Params,
    config: LayeredConfig,
    cycles: int,
    active=None,
    status=0,
):
    """Breathing cycles of the slope, compiled as one ``lax.scan``.

    Args:
      state, nb, packing, params: start of the chunk.
      config: static structure.
      cycles: compiled chunk length; ``active`` (traced) of them are run.
      status: incoming status.

    Returns:
      (state, nb, status, records): records a :class:`CycleRecord`, leading
      axis ``cycles``; ``surface`` is the height measured at each cycle's start.
    """
    active = cycles if active is None else active
    box = box_of(packing)
    nb = disks.rebuild(state.s, nb, box)
    body = functools.partial(_cycle, packing=packing, params=params, config=config, active=active)
    return relax.scan_cycles(body, state, nb, status, cycles)


def _overdamped_cycle(carry, index, packing, params, dynamics, config, active):
    state, nb, status = carry
    delta_i, h = amplitudes(state, packing, params, config)
    skip = jnp.where(index < active, 0, relax.SKIP).astype(jnp.int32)
    x0 = (state.s, state.images)

    def system_at(phase):
        return _system(packing, params, packing.radii * (1.0 + delta_i * phase), x0, config)

    out = overdamped.cycle(system_at, lambda f, info: f, x0, nb, dynamics, status | skip)
    new_status = out.status & ~relax.SKIP
    state = SlopeState(*out.x)
    r, r_max = unwrapped(state, packing), unwrapped(SlopeState(*out.half), packing)
    record = CycleRecord(
        r[:, 0], r[:, 1], r_max[:, 0], r_max[:, 1], h, new_status, out.steps, out.failed_step
    )
    return (state, out.aux, new_status), record


@functools.partial(jax.jit, static_argnames=("config", "cycles"))
def run_overdamped(
    state: SlopeState,
    nb,
    packing: Packing,
    params: Params,
    dynamics: overdamped.Dynamics,
    config: LayeredConfig,
    cycles: int,
    active=None,
    status=0,
):
    """Breathing cycles of the slope under overdamped dynamics dr/dt = F, as one ``lax.scan``.

    The drop-in alternative to :func:`run_cycles` (no shift, so ``dynamics.eta``
    is unused); radii follow the triangle wave over ``dynamics.period``. The
    caller checks ``dynamics.dt`` against :func:`euler_bound`.

    Returns:
      (state, nb, status, records): as :func:`run_cycles`; ``failed_increment``
      is the Euler step of a failure.
    """
    active = cycles if active is None else active
    nb = disks.rebuild(state.s, nb, box_of(packing))
    body = functools.partial(
        _overdamped_cycle,
        packing=packing,
        params=params,
        dynamics=dynamics,
        config=config,
        active=active,
    )
    return relax.scan_cycles(body, state, nb, status, cycles)


def euler_bound(state: SlopeState, nb, packing: Packing, params: Params, config) -> float:
    """2 / lambda_max of the pair Hessian at the largest radii of the coming cycle."""
    delta_i, _ = amplitudes(state, packing, params, config)
    radii = packing.radii * (1.0 + delta_i)
    return overdamped.stability_bound(state.s, nb.nbrs, box_of(packing), radii, params.v0)


# ----------------------------------------------------------------------------- host side


def layer_height(n: int, lx: float, radius_ratio: float = 2.0) -> float:
    """Expected height of a settled layer of ``n`` disks on a floor of width ``lx``."""
    mean_r2 = (radius_ratio**3 - 1.0) / (3.0 * (radius_ratio - 1.0))
    return n * math.pi * mean_r2 / (lx * SETTLED_PACKING_FRACTION)


def check_geometry(n, lx, yb, y0, radius_ratio=2.0, max_delta=0.15, skin=1.0):
    """Validate the slope geometry before anything is computed.

    Raises:
      ValueError: naming the parameter (lx too narrow for the cutoff, yb or y0
        outside the layer, y0 below yb).
    """
    lx = _checks.positive("lx", lx)
    yb = _checks.in_range("yb", yb, 0.0)
    y0 = _checks.finite("y0", y0)
    cutoff = disks.interaction_range(radius_ratio) * (1 + max_delta) + skin
    if lx < 2 * cutoff:
        raise ValueError(
            f"lx must be at least {2 * cutoff:.1f} (twice the neighbor cutoff); got {lx}"
        )
    h = layer_height(n, lx, radius_ratio)
    if y0 < yb:
        raise ValueError(f"y0 must be at least yb = {yb} (breathing above the buffer); got {y0}")
    if yb >= 0.8 * h:
        raise ValueError(
            f"yb must be below most of the layer (about {h:.1f} high for n={n}, lx={lx}); got {yb}"
        )
    if y0 >= 0.95 * h:
        raise ValueError(
            f"y0 must be below the free surface (about {h:.1f} for n={n}, lx={lx}); got {y0}"
        )
    return h


def neighbor_reach(packing: Packing, config: LayeredConfig):
    """The neighbor list's per-disk reach (:class:`jaxcreep.disks.Neighbors`): contact radii
    grow to R_i (1 + Delta_i) <= R_i (1 + max_delta) while breathing."""
    return disks.pair_reach(packing.radii * (1.0 + config.max_delta), config.skin)


def allocate(state: SlopeState, packing: Packing, config: LayeredConfig, extra_capacity=0):
    """Neighbor list for the fixed box (host side)."""
    box = box_of(packing)
    reach = neighbor_reach(packing, config)
    nbrs = disks.allocate_neighbors(
        state.s,
        box,
        box,
        config.cutoff,
        capacity_multiplier=config.capacity_multiplier,
        extra_capacity=extra_capacity,
        reach=reach,
    )
    return disks.Neighbors(nbrs, box, reach)


def grow(nb, state, packing, config):
    """Reallocate with more capacity after an overflow."""
    return allocate(state, packing, config, max(8, nb.nbrs.max_occupancy // config.n))


def relax_state(state, packing, config, params, nb=None, radii_now=None, where="relaxation"):
    """Relax on the host side, reallocating the neighbor list on overflow.

    Returns:
      (state, nb, info, steps, status); NaN and escapes raise.
    """
    nb = nb if nb is not None else allocate(state, packing, config)
    radii_now = packing.radii if radii_now is None else radii_now

    def run(nb):
        out = relax_jit(state, nb, packing, params, radii_now, config)
        return out[4], out

    status, (new_state, new_nb, info, steps, _), _ = disks.with_reallocation(
        run, lambda nb: grow(nb, state, packing, config), nb, where
    )
    if status & (Status.NAN | Status.ESCAPED):
        raise SimulationError(status, where)
    return new_state, new_nb, info, int(steps), status


def deposit(
    seed: int,
    n: int,
    lx: float,
    yb: float,
    config: LayeredConfig | None = None,
    params: Params | None = None,
):
    """Drop disks at random and settle them under (0, -g_y); then freeze y < yb.

    Disks are placed uniformly (overlaps allowed) in a strip of twice the
    settled height and relaxed with FIRE under vertical gravity only.

    Returns:
      (Packing with the buffer frozen, SlopeState, Neighbors, config).

    Raises:
      SimulationError: if the settling does not converge.
    """
    _checks.integer("n", n, lo=2)
    _checks.integer("seed", seed, lo=0)
    config = config or LayeredConfig(n=n)
    params = params or make_params()
    params = params._replace(gx=jnp.zeros_like(params.gx), delta0=jnp.zeros_like(params.delta0))
    h = check_geometry(
        n, lx, yb, max(yb, float(params.y0)), config.radius_ratio, config.max_delta, config.skin
    )
    k_r, k_x = jax.random.split(jax.random.PRNGKey(seed))
    dtype = params.gy.dtype
    radii = disks.sample_radii(k_r, n, config.radius_ratio, dtype)
    ly = 3.0 * h + 4 * config.radius_ratio
    u = jax.random.uniform(k_x, (n, 2), dtype=dtype)
    s = jnp.stack([u[:, 0], (config.radius_ratio + u[:, 1] * 2.0 * h) / ly], axis=1)
    packing = Packing(radii, jnp.array([lx, ly], dtype), jnp.zeros(n, bool))
    state = SlopeState(s, jnp.zeros(n, jnp.int32))
    # Falling is not flowing: no distance limit while the layer settles.
    settle = params._replace(flow_distance=jnp.asarray(10 * ly, dtype))
    state, nb, info, steps, status = relax_state(state, packing, config, settle, where="deposition")
    if status:
        raise SimulationError(status, "deposition (settling under gravity)")
    y = unwrapped(state, packing)[:, 1]
    packing = packing._replace(frozen=y < yb)
    return packing, state, nb, config


def tilt(state, packing, config, params: Params, nb=None, step=0.005):
    """Apply g_x quasistatically: raise g_x / g_y in steps of ``step`` up to params.gx.

    A sudden full g_x would be met by FIRE's inertia and overshoot; raising it
    the way :func:`rest_angle` does keeps the tilted slope on the quasistatic
    branch.

    Returns:
      (state, nb, info, steps, status, ratio) after the last stage; a nonzero
      status (FLOWING: above the rest angle) stops the ramp at ``ratio``.
    """
    _checks.in_range("step", step, 0.0, 1.0, lo_open=True)
    target = float(params.gx) / float(params.gy)
    ratios = list(np.arange(step, abs(target), step) * np.sign(target)) + [target]
    total = 0
    for ratio in ratios:
        p = params._replace(gx=jnp.asarray(ratio * float(params.gy), params.gx.dtype))
        state, nb, info, steps, status = relax_state(
            state, packing, config, p, nb, where=f"tilting at gx/gy={ratio:.4g}"
        )
        total += steps
        if status:
            break
    return state, nb, info, total, status, ratio


class RestAngle(NamedTuple):
    """Result of raising g_x: last stable ratio and the ratios tried."""

    gx_over_gy: float
    ratios: np.ndarray
    stable: np.ndarray


def rest_angle(
    packing,
    state,
    config,
    nb,
    gy=0.01,
    step=0.005,
    max_ratio=0.5,
    params: Params | None = None,
    progress=None,
) -> RestAngle:
    """Raise g_x / g_y in steps of ``step`` until no stable configuration exists.

    At each ratio FIRE relaxes from the previous equilibrium; the slope is
    unstable when the mobile disks move more than ``flow_distance`` on average
    or the relaxation does not converge within ``max_steps``.

    Returns:
      :class:`RestAngle`; ``gx_over_gy`` is the last stable ratio.
    """
    _checks.in_range("step", step, 0.0, 1.0, lo_open=True)
    params = params or make_params()
    params = params._replace(
        gy=jnp.asarray(gy, params.gy.dtype), delta0=jnp.zeros_like(params.delta0)
    )
    ratios, stable = [], []
    ratio = 0.0
    while ratio <= max_ratio + 1e-12:
        p = params._replace(gx=jnp.asarray(ratio * gy, params.gy.dtype))
        new_state, new_nb, info, steps, status = relax_state(
            state, packing, config, p, nb, where=f"rest angle at gx/gy={ratio}"
        )
        ratios.append(ratio)
        stable.append(status == 0)
        if progress is not None:
            progress(ratio, status, steps)
        if status:
            break
        state, nb = new_state, new_nb
        ratio = round(ratio + step, 12)
    ok = [r for r, s in zip(ratios, stable, strict=True) if s]
    return RestAngle(max(ok) if ok else float("nan"), np.array(ratios), np.array(stable))


def creep_profile(x, y, frozen, transient=0, bin_width=5.0):
    """Creep advance per cycle binned by height, averaged over cycles.

    For every cycle c after ``transient``, each mobile disk's advance
    ``x[c + 1] - x[c]`` is binned by its height at the start of the cycle
    ``y[c]``; the bin means are averaged over cycles.

    Args:
      x, y: unwrapped positions at cycle boundaries, shape (C + 1, N).
      frozen: shape (N,) bool.
      transient: cycles left out at the start.
      bin_width: bin width in r_min.

    Returns:
      (centers, du, du_err): bin centers, mean advance per cycle, and its
      standard error over cycles (NaN where fewer than two cycles), each (B,).
    """
    x, y = np.asarray(x), np.asarray(y)
    mobile = ~np.asarray(frozen)
    adv = np.diff(x, axis=0)[transient:][:, mobile]
    heights = y[:-1][transient:][:, mobile]
    if adv.shape[0] == 0:
        raise ValueError(
            f"transient must be below the number of cycles ({x.shape[0] - 1}); got {transient}"
        )
    edges = np.arange(0.0, heights.max() + bin_width, bin_width)
    idx = np.digitize(heights, edges) - 1
    nb = len(edges) - 1
    sums = np.zeros((adv.shape[0], nb))
    counts = np.zeros((adv.shape[0], nb))
    for c in range(adv.shape[0]):
        np.add.at(sums[c], idx[c], adv[c])
        np.add.at(counts[c], idx[c], 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_cycle = sums / counts
    keep = (counts > 0).all(axis=0)
    per_cycle = per_cycle[:, keep]
    centers = 0.5 * (edges[:-1] + edges[1:])[keep]
    du = per_cycle.mean(axis=0)
    m = per_cycle.shape[0]
    err = per_cycle.std(axis=0, ddof=1) / np.sqrt(m) if m > 1 else np.full_like(du, np.nan)
    return centers, du, err
