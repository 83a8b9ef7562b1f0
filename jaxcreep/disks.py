"""Polydisperse soft disks: radii, the pair energy, and its neighbor list (jax-md).

Units: r_min = 1, V0 = 1. Positions are fractional coordinates ``s`` in
[0, 1)^2 of a box matrix ``B`` (real position ``r = B @ s``); see
:mod:`jaxcreep.boxes` for the Lees-Edwards box.

The pair energy is Jagla's ``V_ij = V0 (d - R_i - R_j)^2`` for
``d < R_i + R_j``, i.e. jax-md's ``energy.soft_sphere`` with ``alpha = 2``,
``sigma_ij = R_i + R_j`` and ``epsilon_ij = 2 V0 sigma_ij^2``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import energy, partition, smap, space

from . import boxes
from .paper import MEAN_R2 as MEAN_R2
from .paper import PAPER_PACKING_FRACTION as PAPER_PACKING_FRACTION
from .status import RECOVERABLE, SimulationError, Status


def sample_radii(key: jax.Array, n: int, ratio: float = 2.0, dtype=jnp.float64) -> jax.Array:
    """Radii uniform in [1, ratio] (r_min = 1).

    Args:
      key: PRNG key.
      n: number of disks.
      ratio: r_max / r_min (the paper: 2).
      dtype: floating dtype of the result.

    Returns:
      Radii, shape (n,).
    """
    return jax.random.uniform(key, (n,), dtype=dtype, minval=1.0, maxval=ratio)


def square_box_side(n: int, packing_fraction: float, ratio: float = 2.0) -> float:
    """Side l of a square box holding ``n`` disks at a nominal packing fraction.

    Uses the ensemble mean of R^2 for R uniform in [1, ratio], so that the box
    does not depend on the seed; with the defaults, n = 2000 gives l = 125.

    Args:
      n: number of disks.
      packing_fraction: n pi <R^2> / l^2.
      ratio: r_max / r_min.

    Returns:
      l, in units of r_min.
    """
    mean_r2 = (ratio**3 - 1.0) / (3.0 * (ratio - 1.0))
    return math.sqrt(n * math.pi * mean_r2 / packing_fraction)


def displacement(sa: jax.Array, sb: jax.Array, box: jax.Array = None, **unused) -> jax.Array:
    """Minimum-image real-space displacement between fractional positions.

    ``box`` is the 2x2 upper-triangular box matrix ``[[l_x, shift], [0, l_y]]``;
    a tilted box is a Lees-Edwards box whose image across the y boundary is
    offset by ``shift`` in x. Unlike ``space.periodic_general`` this carries no
    custom JVP, so every derivative (positions and box, any order) is the plain
    chain rule: ``d/ds`` of an energy is ``B^T`` times the real-space gradient.

    Args:
      sa, sb: fractional positions, shape (2,).
      box: box matrix, shape (2, 2); identity if omitted (fractional metric).

    Returns:
      ``B @ wrap(sa - sb)``, shape (2,).
    """
    if box is None:
        box = jnp.eye(2, dtype=sa.dtype)
    ds = sa - sb
    ds = ds - jnp.round(ds)
    return space.raw_transform(box, ds)


def interaction_range(max_radius) -> float:
    """Largest contact distance 2 R_max: pairs farther apart do not interact."""
    return 2.0 * max_radius


@functools.cache
def pair_energy_fn(fmt: partition.NeighborListFormat = partition.OrderedSparse):
    """Total pair energy on a neighbor list, for V0 = 1.

    Cached per format so that every scene shares one function object (and so
    one compiled program).

    Returns:
      ``energy_fn(s, neighbor, box=B, sigma=radii, epsilon=radii) -> U``: the
      radii are passed twice because jax-md combines each per-particle
      parameter separately (``sigma_ij = R_i + R_j``,
      ``epsilon_ij = 2 (R_i + R_j)^2``).
    """
    return smap.pair_neighbor_list(
        energy.soft_sphere,
        space.canonicalize_displacement_or_metric(displacement),
        sigma=lambda ri, rj: ri + rj,
        epsilon=lambda ri, rj: 2.0 * (ri + rj) ** 2,
        alpha=2,
    )


def energy_on(s, neighbor, box, radii, v0=1.0):
    """U = V0 sum_pairs (d - R_i - R_j)^2 over overlapping pairs.

    Args:
      s: fractional positions, shape (N, 2).
      neighbor: jax-md neighbor list over ``s``.
      box: box matrix, shape (2, 2).
      radii: shape (N,).
      v0: energy scale V0.

    Returns:
      Scalar energy, units of V0 r_min^2.
    """
    fn = pair_energy_fn(neighbor.format)
    return v0 * fn(s, neighbor, box=box, sigma=radii, epsilon=radii)


@functools.cache
def neighbor_fns(cutoff: float, fmt: partition.NeighborListFormat, capacity_multiplier: float):
    """jax-md neighbor-list functions in fractional coordinates, rebuilt on every call.

    ``dr_threshold = 0`` makes ``update`` always rebuild: the decision to
    rebuild is ours (:func:`needs_rebuild`), because jax-md's own test compares
    fractional positions and so misses box changes.
    """
    return partition.neighbor_list(
        displacement,
        jnp.eye(2),
        cutoff,
        dr_threshold=0.0,
        capacity_multiplier=capacity_multiplier,
        fractional_coordinates=True,
        format=fmt,
    )


_CANONICAL_CELL_FNS: dict = {}


def allocate_neighbors(
    s,
    box,
    allocation_box,
    cutoff: float,
    fmt=partition.OrderedSparse,
    capacity_multiplier=1.5,
    extra_capacity: int = 0,
):
    """Allocate a neighbor list (host side, not jittable).

    The cell list is sized for ``allocation_box`` (the most deformed box the
    protocol reaches) so that no later box raises ``CELL_SIZE_TOO_SMALL``;
    the pairs are then built for the actual ``box``. jax-md creates a new
    cell-list closure at every allocation, which would make every new list a
    new static pytree (and recompile every jitted consumer); lists of equal
    static layout are given one canonical closure.

    Args:
      s: fractional positions, shape (N, 2).
      box: current box matrix, shape (2, 2).
      allocation_box: most deformed box matrix, shape (2, 2).
      cutoff: neighbor cutoff (interaction range + skin).
      fmt: jax-md neighbor-list format.
      capacity_multiplier: headroom over the current occupancy.
      extra_capacity: extra slots (per particle for sparse formats).

    Returns:
      A jax-md ``NeighborList``.
    """
    fns = neighbor_fns(float(cutoff), fmt, float(capacity_multiplier))
    # Capacity from the pairs in the actual box (deformations preserve area, so the
    # count only fluctuates); cells from the most deformed box.
    sized = fns.allocate(s, box=box, extra_capacity=extra_capacity)
    probe = fns.allocate(s, box=allocation_box, extra_capacity=extra_capacity)
    probe = dataclasses.replace(probe, max_occupancy=sized.max_occupancy)
    nbrs = fns.update(s, probe, box=box)
    nbrs = dataclasses.replace(nbrs, reference_position=s)
    cell_size = None if nbrs.cell_size is None else float(np.asarray(nbrs.cell_size))
    # The closure depends on the cell size and multiplier only (the capacities are
    # static fields of the list, passed to it at every update).
    key = (float(cutoff), fmt, float(capacity_multiplier), s.shape, cell_size)
    canonical = _CANONICAL_CELL_FNS.setdefault(key, (nbrs.cell_list_fn, nbrs.cell_size))
    return dataclasses.replace(nbrs, cell_list_fn=canonical[0], cell_size=canonical[1])


def needs_rebuild(s, s_ref, box, box_ref, r_int, cutoff) -> jax.Array:
    """Whether a list built at (s_ref, box_ref) may miss an interacting pair at (s, box).

    A pair separation changes by at most ``2 u_max + e |r_ref|`` where
    ``u_max`` is the largest real displacement since the build and
    ``e = ||(B - B_ref) B_ref^{-1}||_F`` bounds the affine change of the box.
    Every pair with ``|r| < r_int`` is in the list while
    ``r_int + 2 u_max < (1 - e) cutoff``.

    Args:
      s, s_ref: fractional positions now and at the build, shape (N, 2).
      box, box_ref: box matrices now and at the build, shape (2, 2).
      r_int: interaction range (largest contact distance).
      cutoff: cutoff the list was built with.

    Returns:
      Boolean scalar.
    """
    ds = s - s_ref
    ds = ds - jnp.round(ds)
    u = ds @ box.T
    u_max = jnp.sqrt(jnp.max(jnp.sum(u * u, axis=-1)))
    e = jnp.linalg.norm((box - box_ref) @ boxes.inverse(box_ref))
    return r_int + 2.0 * u_max >= (1.0 - e) * cutoff


class Neighbors(NamedTuple):
    """A jax-md neighbor list plus the box matrix it was built in."""

    nbrs: Any
    box_ref: jax.Array


def refresh(s, nb: Neighbors, box, r_int, cutoff, batch_axis: str | None = None) -> Neighbors:
    """Rebuild the list (inside jit) when :func:`needs_rebuild` says it may miss a pair.

    Under ``jax.vmap`` a ``lax.cond`` on a per-replica predicate becomes a
    select that rebuilds every replica at every call. With ``batch_axis`` (the
    vmapped axis name) the branch is taken when any replica needs it (one
    collective ``pmax``), and only the replicas that need a rebuild take the
    new list, so each replica's trajectory is the one it has alone.
    """
    rebuild = needs_rebuild(s, nb.nbrs.reference_position, box, nb.box_ref, r_int, cutoff)
    if batch_axis is None:
        nbrs = jax.lax.cond(rebuild, lambda n: n.update(s, box=box), lambda n: n, nb.nbrs)
    else:
        anyone = jax.lax.pmax(rebuild.astype(jnp.int32), batch_axis) > 0

        def mine(n):
            new = n.update(s, box=box)
            return jax.tree.map(lambda a, b: jnp.where(rebuild, a, b), new, n)

        nbrs = jax.lax.cond(anyone, mine, lambda n: n, nb.nbrs)
    return Neighbors(nbrs, jnp.where(rebuild, box, nb.box_ref))


def rebuild(s, nb: Neighbors, box) -> Neighbors:
    """Rebuild the list unconditionally at (s, box) (inside jit).

    Scenes call this at the start of every compiled chunk, so the list then
    depends only on the state and the list's static layout and a run resumed
    from a checkpoint repeats the uninterrupted one bit for bit.
    """
    return Neighbors(nb.nbrs.update(s, box=box), box)


def with_layout(nb: Neighbors, max_occupancy: int, cell_capacity) -> Neighbors:
    """The same list with another static layout (pair capacity, cell capacity).

    The list must be rebuilt (:func:`rebuild`) before use: extra pair slots are
    empty, and a smaller capacity truncates.
    """
    nbrs = nb.nbrs
    if nbrs.max_occupancy == max_occupancy and nbrs.cell_list_capacity == cell_capacity:
        return nb
    idx = nbrs.idx
    n = nbrs.reference_position.shape[0]
    pad = max_occupancy - idx.shape[-1]
    idx = jnp.pad(idx, [(0, 0)] * (idx.ndim - 1) + [(0, max(pad, 0))], constant_values=n)
    idx = idx[..., :max_occupancy]
    nbrs = dataclasses.replace(
        nbrs, idx=idx, max_occupancy=max_occupancy, cell_list_capacity=cell_capacity
    )
    return Neighbors(nbrs, nb.box_ref)


def with_reallocation(run, grow, nb, where: str, tries: int = 8):
    """Host loop: run, and on neighbor overflow reallocate with ``grow`` and run again.

    Args:
      run: ``nb -> (status, result)``, a compiled call from the same start state.
      grow: ``nb -> nb`` with more capacity.
      nb: the neighbors to try first.
      where: prefix of the error message.
      tries: how many runs before giving up.

    Returns:
      (status, result, nb): the first run without a recoverable overflow.

    Raises:
      SimulationError: if every try overflowed.
    """
    for _ in range(tries):
        status, result = run(nb)
        status = int(status)
        if not status & RECOVERABLE:
            return status, result, nb
        nb = grow(nb)
    raise SimulationError(status, f"{where}: neighbor list kept overflowing")


def neighbor_status(nbrs) -> jax.Array:
    """jax-md partition errors of a list as :class:`~jaxcreep.status.Status` bits (int32)."""
    err = nbrs.error.code.astype(jnp.int32)
    pec = partition.PartitionErrorCode
    overflow = pec.NEIGHBOR_LIST_OVERFLOW | pec.CELL_LIST_OVERFLOW
    bits = jnp.where(err & overflow, Status.NEIGHBOR_OVERFLOW.value, 0)
    bits |= jnp.where(err & pec.CELL_SIZE_TOO_SMALL, Status.CELL_SIZE_TOO_SMALL.value, 0)
    return bits.astype(jnp.int32)
