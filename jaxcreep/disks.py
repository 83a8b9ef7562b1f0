"""Polydisperse soft disks: radii, the pair energy, and its neighbor list (jax-md).

Units: r_min = 1, V0 = 1. Positions are fractional coordinates ``s`` in
[0, 1)^2 of a box matrix ``B`` (real position ``r = B @ s``); see
:mod:`jaxcreep.boxes` for the Lees-Edwards box.

The pair energy is Jagla's ``V_ij = V0 (d - R_i - R_j)^2`` for
``d < R_i + R_j``, i.e. jax-md's ``energy.soft_sphere`` with ``alpha = 2``,
``sigma_ij = R_i + R_j`` and ``epsilon_ij = 2 V0 sigma_ij^2``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math
import warnings
from collections.abc import Callable, Iterator
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import DTypeLike
from jax_md import energy, partition, smap, space

from . import boxes, native
from .paper import MEAN_R2 as MEAN_R2
from .paper import PAPER_PACKING_FRACTION as PAPER_PACKING_FRACTION
from .status import RECOVERABLE, SimulationError, Status


@contextlib.contextmanager
def _jax_md_scatter() -> Iterator[None]:
    """jax-md 0.2.29's own FutureWarning, silenced where its list code runs: ``partition.py``
    line 978 (``prune_neighbor_list_sparse``) scatters its int64 pair indices into an int32
    array (``out_idx.at[index].set(receiver_idx)``), which a future JAX will refuse. The
    indices are below N, so the cast is exact; the filter names the message and module."""
    with warnings.catch_warnings():
        warnings.filterwarnings(
            "ignore",
            message="scatter inputs have incompatible types: cannot safely cast value from "
            "dtype=int64 to dtype=int32",
            category=FutureWarning,
            module=r"jax\._src\.ops\.scatter",
        )
        yield


def sample_radii(
    key: jax.Array, n: int, ratio: float = 2.0, dtype: DTypeLike = jnp.float64
) -> jax.Array:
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


def displacement(sa: jax.Array, sb: jax.Array, box: jax.Array | None = None, **unused) -> jax.Array:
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


def interaction_range(max_radius: float) -> float:
    """Largest contact distance 2 R_max: pairs farther apart do not interact."""
    return 2.0 * max_radius


@functools.cache
def pair_energy_fn(
    fmt: partition.NeighborListFormat = partition.OrderedSparse,
) -> Callable[..., jax.Array]:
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


def energy_on(
    s: jax.Array,
    neighbor: partition.NeighborList,
    box: jax.Array,
    radii: jax.Array,
    v0: float | jax.Array = 1.0,
) -> jax.Array:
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


#: Slots per block of the pair sums in :func:`energy_and_gradients`.
_BLOCK = 512


def energy_and_gradients(
    s: jax.Array,
    neighbor: partition.NeighborList,
    box: jax.Array,
    radii: jax.Array,
    v0: float | jax.Array = 1.0,
    live: bool | jax.Array = True,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """U with its gradients dU/ds and dU/dB, in closed form on an ``OrderedSparse`` list.

    The same quantity as ``jax.value_and_grad(energy_on, argnums=(0, 2))``
    (tested to round-off), written out pair by pair with the coordinates as
    separate arrays: 6 scalar gathers and 2 scatter-adds per pair where
    autodiff of jax-md's ``smap`` moves (pairs, 2) blocks through matrix
    products and their transposes. For
    ``V = V0 (d - s_ij)^2`` with ``r = B wrap(s_i - s_j)``:
    ``dV/dr = 2 V0 (d - s_ij) r / d``, ``dU/ds_i = B^T sum_j dV/dr``,
    ``dU/dB = sum_pairs dV/dr (x) wrap(s_i - s_j)``. Other list formats fall
    back to autodiff of :func:`energy_on`.

    On the CPU the sums run in the compiled kernel of :mod:`jaxcreep.native`
    (one pass over the slots, about 3x faster than this XLA version at N = 2000);
    its derivative, for ``jax.grad`` through the solver, is that of the XLA
    version (a ``custom_vjp``), so both give the same numbers to round-off.

    Args:
      s: fractional positions, shape (N, 2).
      neighbor: jax-md neighbor list over ``s``.
      box: upper-triangular box matrix, shape (2, 2).
      radii: shape (N,).
      v0: energy scale V0.
      live: traced bool; where False the result is not used (a finished
        replica of a vmapped solver loop) and the native kernel skips the
        work, returning zeros.

    Returns:
      (U, dU/ds of shape (N, 2), dU/dB of shape (2, 2)).
    """
    if neighbor.format != partition.OrderedSparse:
        u, (g_s, g_box) = jax.value_and_grad(energy_on, argnums=(0, 2))(s, neighbor, box, radii, v0)
        return u, g_s, g_box
    if native.available(s.dtype, neighbor.idx.dtype):
        live = jnp.asarray(live, jnp.int32)
        return _pairs_native(s, box, radii, jnp.asarray(v0, s.dtype), neighbor.idx, live)
    return _pairs_xla(s, neighbor.idx, box, radii, v0)


class _Pairs(NamedTuple):
    """The geometry of the pair slots ``idx`` (2, M): indices, wrapped fractional and real
    separations, distances and overlaps (0 where a slot holds no contact)."""

    i: jax.Array
    j: jax.Array
    dsx: jax.Array
    dsy: jax.Array
    drx: jax.Array
    dry: jax.Array
    d: jax.Array
    overlap: jax.Array


def _pair_geometry(s, idx, box, radii) -> _Pairs:
    n = s.shape[0]
    i, j = idx[0], idx[1]  # empty slots hold n
    zero = jnp.zeros((1,), s.dtype)
    x, y, r = (jnp.concatenate([a, zero]) for a in (s[:, 0], s[:, 1], radii))
    dsx = x[i] - x[j]
    dsx = dsx - jnp.round(dsx)
    dsy = y[i] - y[j]
    dsy = dsy - jnp.round(dsy)
    drx = box[0, 0] * dsx + box[0, 1] * dsy
    dry = box[1, 1] * dsy
    d2 = drx * drx + dry * dry
    contact = r[i] + r[j]
    # Written as "not apart" so that a NaN (a bad radius, a blown-up position)
    # counts as a contact and reaches the energy, where the solver detects it.
    touching = (i < n) & ~(d2 >= contact * contact)
    d = jnp.sqrt(jnp.where(touching, d2, 1.0))
    overlap = jnp.where(touching, d - contact, 0.0)
    return _Pairs(i, j, dsx, dsy, drx, dry, d, overlap)


def pair_virials(
    s: jax.Array,
    neighbor: partition.NeighborList,
    box: jax.Array,
    radii: jax.Array,
    v0: float | jax.Array = 1.0,
) -> jax.Array:
    """Each disk's share of the pair virial, w_i = -(1/4) sum_j V'(d_ij) d_ij.

    The 2D virial pressure is P = -(1/2A) sum_pairs V'(d) d; each pair's term is split
    evenly between its two disks, so ``sum_i w_i / A`` is the P of
    :func:`jaxcreep.boxes.pressure` for a box of area A, and the sum over the disks of a
    region divided by its area is that region's pressure. With
    V = V0 (d - R_i - R_j)^2 on overlap, V'(d) d = 2 V0 (d - R_i - R_j) d.

    Args:
      s: fractional positions, shape (N, 2).
      neighbor: jax-md ``OrderedSparse`` neighbor list over ``s``.
      box: box matrix, shape (2, 2).
      radii: contact radii, shape (N,).
      v0: energy scale V0.

    Returns:
      Shape (N,), V0 units (energy), positive under compression.
    """
    n = s.shape[0]
    p = _pair_geometry(s, neighbor.idx, box, radii)
    w = -0.5 * v0 * p.overlap * p.d  # -(1/4) V'(d) d
    return (jax.ops.segment_sum(w, p.i, n + 1) + jax.ops.segment_sum(w, p.j, n + 1))[:n]


def _pairs_xla(s, idx, box, radii, v0):
    """The XLA version of :func:`energy_and_gradients` on the pair slots ``idx`` (2, M)."""
    n = s.shape[0]
    i, j, dsx, dsy, drx, dry, d, overlap = _pair_geometry(s, idx, box, radii)
    coef = 2.0 * v0 * overlap / d
    gx, gy = coef * drx, coef * dry
    g = jnp.stack([gx, gy], 1)
    g_r = (jax.ops.segment_sum(g, i, n + 1) - jax.ops.segment_sum(g, j, n + 1))[:n]
    g_s = jnp.stack([box[0, 0] * g_r[:, 0], box[0, 1] * g_r[:, 0] + box[1, 1] * g_r[:, 1]], 1)

    # Sums over pairs in fixed blocks of _BLOCK slots: XLA splits one long
    # reduction into pieces that depend on its length, and a regrown list (more
    # empty slots at the end) must give bit-identical trajectories; with fixed
    # blocks the empty slots only add blocks of exact zeros.
    def total(a):
        a = jnp.pad(a, (0, -a.shape[0] % _BLOCK))
        return jnp.sum(jnp.sum(a.reshape(-1, _BLOCK), axis=1))

    g_box = jnp.stack(
        [
            jnp.stack([total(gx * dsx), total(gx * dsy)]),
            jnp.stack([total(gy * dsx), total(gy * dsy)]),
        ]
    )
    u = v0 * total(overlap * overlap)
    return u, g_s, g_box


@jax.custom_vjp
def _pairs_native(s, box, radii, v0, idx, live):
    return native.pairs(s, idx, box, radii, v0, live)


def _pairs_native_fwd(s, box, radii, v0, idx, live):
    return native.pairs(s, idx, box, radii, v0, live), (s, box, radii, v0, idx, live)


def _pairs_native_bwd(res, cotangent):
    s, box, radii, v0, idx, live = res
    _, vjp = jax.vjp(lambda *a: _pairs_xla(a[0], idx, *a[1:]), s, box, radii, v0)
    no_tangent = (np.zeros(a.shape, jax.dtypes.float0) for a in (idx, live))
    return (*vjp(cotangent), *no_tangent)


_pairs_native.defvjp(_pairs_native_fwd, _pairs_native_bwd)


@functools.cache
def neighbor_fns(
    cutoff: float, fmt: partition.NeighborListFormat, capacity_multiplier: float
) -> partition.NeighborListFns:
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


class ListLayout(NamedTuple):
    """The static layout of a neighbor list (host-side settings; a change rebuilds it).

    Attributes:
      cutoff: neighbor cutoff (interaction range + skin), r_min.
      fmt: jax-md neighbor-list format.
      capacity_multiplier: headroom over the current occupancy at allocation.
    """

    cutoff: float
    fmt: partition.NeighborListFormat = partition.OrderedSparse
    capacity_multiplier: float = 1.5


def allocate_neighbors(
    s: jax.Array,
    box: jax.Array,
    allocation_box: jax.Array,
    layout: ListLayout,
    extra_capacity: int = 0,
    reach: jax.Array | None = None,
) -> partition.NeighborList:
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
      layout: the list's cutoff, format and headroom (:class:`ListLayout`).
      extra_capacity: extra slots (per particle for sparse formats).
      reach: per-disk reach (N,) of the native build (:func:`build`); its
        pair count sets the capacity there.

    Returns:
      A jax-md ``NeighborList``: with a ``reach`` where the native kernels serve
      the dtypes, one made for the native build (no jax-md cell list, capacity
      from the native pair count), otherwise jax-md's own.
    """
    n = s.shape[0]
    cutoff, fmt, capacity_multiplier = layout
    if reach is not None and fmt == partition.OrderedSparse and native.available(s.dtype, "int32"):
        # The native build needs no cell list: the list is made here, not by jax-md.
        _, count = native.build(s, box, reach, jnp.zeros((2, 0), jnp.int32))
        capacity = int(int(count) * capacity_multiplier) + n * extra_capacity
        capacity = max(1, min(capacity, n * (n - 1) // 2))
        error = partition.PartitionError(jnp.zeros((), jnp.uint8))
        idx = jnp.full((2, capacity), n, jnp.int32)
        nbrs = partition.NeighborList(idx, s, error, None, capacity, fmt, None, None, _native_only)
        return build(s, nbrs, box, reach)
    fns = neighbor_fns(float(cutoff), fmt, float(capacity_multiplier))
    # Capacity from the pairs in the actual box (deformations preserve area, so the
    # count only fluctuates); cells from the most deformed box.
    with _jax_md_scatter():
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


def _native_only(position, nbrs, **kwargs):
    """The ``update_fn`` of a list made for the native build, which jax-md cannot update."""
    raise RuntimeError(
        "this neighbor list was made for jaxcreep's native build (no jax-md cell list); "
        "rebuild it with disks.build, or allocate it where the native kernels are off"
    )


def needs_rebuild(
    s: jax.Array,
    s_ref: jax.Array,
    box: jax.Array,
    box_ref: jax.Array,
    r_int: float,
    cutoff: float,
) -> jax.Array:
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
    u = boxes.apply(box, ds)
    u_max = jnp.sqrt(jnp.max(jnp.sum(u * u, axis=-1)))
    e = jnp.linalg.norm(boxes.product(box - box_ref, boxes.inverse(box_ref)))
    return r_int + 2.0 * u_max >= (1.0 - e) * cutoff


class Neighbors(NamedTuple):
    """A jax-md neighbor list, the box matrix it was built in, and the disks' reach.

    Attributes:
      nbrs: jax-md ``NeighborList``.
      box_ref: box matrix of the last build, shape (2, 2).
      reach: per-disk reach (N,) of the native build, ``R_i + skin / 2`` with
        ``R_i`` the largest contact radius of disk i: a pair is listed while
        closer than ``reach_i + reach_j``. jax-md's build (the fallback) lists
        every pair within the uniform cutoff instead; both lists hold every
        pair the rebuild test (:func:`needs_rebuild`) requires.
    """

    nbrs: Any
    box_ref: jax.Array
    reach: jax.Array


def pair_reach(contact_radii: jax.Array, skin: float) -> jax.Array:
    """The :class:`Neighbors` reach ``R_i + skin / 2`` (shape (N,)).

    With ``R_i + R_j`` never above the interaction range, a pair farther
    apart than its reach at the build can only touch after the displacement
    that :func:`needs_rebuild` already guards: the per-pair form of the
    uniform skin, on a list about 0.65 times as long for radii in [1, 2].
    """
    return contact_radii + 0.5 * skin


def listing_area(nb: Neighbors, cutoff: float) -> float:
    """Mean area around a disk in which a partner is listed (host side).

    ``pi <(reach_i + reach_j)^2>`` over pairs for the native build, ``pi
    cutoff^2`` for jax-md's; N(N - 1)/2 times it over the box area is the
    expected list length of uniformly placed disks.
    """
    if not native_lists(nb.nbrs):
        return math.pi * cutoff**2
    r = np.asarray(nb.reach, np.float64)
    return math.pi * float(2.0 * np.mean(r**2) + 2.0 * np.mean(r) ** 2)


def native_lists(nbrs: partition.NeighborList) -> bool:
    """Whether ``nbrs`` is built (and may be relaxed) by the compiled kernels of
    :mod:`jaxcreep.native`: an ``OrderedSparse`` list of dtypes they serve on the CPU."""
    return nbrs.format == partition.OrderedSparse and native.available(
        nbrs.reference_position.dtype, nbrs.idx.dtype
    )


def build(
    s: jax.Array,
    nbrs: partition.NeighborList,
    box: jax.Array,
    reach: jax.Array,
    need: bool | jax.Array = True,
) -> partition.NeighborList:
    """The list rebuilt at (s, box) where ``need``: the native build on the CPU, else jax-md's.

    Args:
      s: fractional positions, shape (N, 2).
      nbrs: jax-md ``NeighborList`` (its static layout is kept).
      box: box matrix, shape (2, 2).
      reach: per-disk reach, shape (N,) (native build only).
      need: traced bool; the native build skips the work where it is False
        (jax-md's update runs under a ``lax.cond``, per replica under ``vmap``).

    Returns:
      The ``NeighborList``; overflow is flagged in its error code.
    """
    if not native_lists(nbrs):
        return _rebuild_if(jnp.asarray(need), s, nbrs, box)
    idx, count = native.build(s, box, reach, nbrs.idx, need)
    ref = jnp.where(need, s, nbrs.reference_position)
    return with_pairs(nbrs, idx, ref, count > nbrs.max_occupancy)


def with_pairs(
    nbrs: partition.NeighborList,
    idx: jax.Array,
    reference_position: jax.Array,
    overflow: jax.Array,
) -> partition.NeighborList:
    """The ``NeighborList`` holding pairs ``idx`` (2, M) built elsewhere at ``reference_position``
    (N, 2) (the native kernels); a traced ``overflow`` sets its overflow error."""
    error = nbrs.error.update(partition.PartitionErrorCode.NEIGHBOR_LIST_OVERFLOW, overflow)
    return dataclasses.replace(nbrs, idx=idx, reference_position=reference_position, error=error)


def _update(nbrs, s, box):
    """jax-md's rebuild of its own list (traced: its warning is silenced at trace time)."""
    with _jax_md_scatter():
        return nbrs.update(s, box=box)


@jax.custom_batching.custom_vmap
def _rebuild_if(need, s, nbrs, box):
    return jax.lax.cond(need, lambda n: _update(n, s, box), lambda n: n, nbrs)


@_rebuild_if.def_vmap
def _rebuild_if_batched(axis_size, in_batched, need, s, nbrs, box):
    # Under vmap a cond on a per-replica predicate would become a select that
    # rebuilds every replica at every step; instead loop over the replicas and
    # rebuild only those that need it (cost: their number times one rebuild).
    need, s, nbrs, box = (
        jax.tree.map(
            lambda a, b: a if b else jnp.broadcast_to(a, (axis_size, *jnp.shape(a))), arg, flags
        )
        for arg, flags in zip((need, s, nbrs, box), in_batched, strict=True)
    )

    def one(k, nbrs):
        def rebuild_k(nbrs):
            new = _update(jax.tree.map(lambda a: a[k], nbrs), s[k], box[k])
            return jax.tree.map(lambda a, v: a.at[k].set(v), nbrs, new)

        return jax.lax.cond(need[k], rebuild_k, lambda n: n, nbrs)

    out = jax.lax.fori_loop(0, axis_size, one, nbrs)
    return out, jax.tree.map(lambda _: True, out)


def refresh(s: jax.Array, nb: Neighbors, box: jax.Array, r_int: float, cutoff: float) -> Neighbors:
    """Rebuild the list (inside jit) when :func:`needs_rebuild` says it may miss a pair.

    Under ``jax.vmap`` (a batch of replicas) only the replicas that need a
    rebuild pay for one, so each replica's cost and trajectory are those it
    has alone. The list carries no derivative (positions enter it only
    through the rebuild test), so it is built from ``stop_gradient`` inputs.
    """
    s, box = jax.lax.stop_gradient(s), jax.lax.stop_gradient(box)
    rebuild = needs_rebuild(s, nb.nbrs.reference_position, box, nb.box_ref, r_int, cutoff)
    nbrs = build(s, nb.nbrs, box, nb.reach, rebuild)
    return Neighbors(nbrs, jnp.where(rebuild, box, nb.box_ref), nb.reach)


def rebuild(s: jax.Array, nb: Neighbors, box: jax.Array) -> Neighbors:
    """Rebuild the list unconditionally at (s, box) (inside jit).

    Scenes call this at the start of every compiled chunk, so the list then
    depends only on the state and the list's static layout and a run resumed
    from a checkpoint repeats the uninterrupted one bit for bit.
    """
    return Neighbors(build(s, nb.nbrs, box, nb.reach), box, nb.reach)


def with_layout(nb: Neighbors, max_occupancy: int, cell_capacity: int | None) -> Neighbors:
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
    return nb._replace(nbrs=nbrs)


def grown(nb: Neighbors) -> Neighbors:
    """The same list with twice the pair capacity and half again the cell capacity: what a
    run does after an overflow (the list must be rebuilt before use, :func:`with_layout`)."""
    cap = nb.nbrs.cell_list_capacity
    cells = None if cap is None else cap + max(2, cap // 2)
    return with_layout(nb, 2 * nb.nbrs.max_occupancy, cells)


def with_reallocation(
    run: Callable[[Any], tuple[Any, Any]],
    grow: Callable[[Any], Any],
    nb: Any,
    where: str,
    tries: int = 8,
) -> tuple[int, Any, Any]:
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


def neighbor_status(nbrs: partition.NeighborList) -> jax.Array:
    """jax-md partition errors of a list as :class:`~jaxcreep.status.Status` bits (int32)."""
    err = nbrs.error.code.astype(jnp.int32)
    pec = partition.PartitionErrorCode
    overflow = pec.NEIGHBOR_LIST_OVERFLOW | pec.CELL_LIST_OVERFLOW
    bits = jnp.where(err & overflow, Status.NEIGHBOR_OVERFLOW.value, 0)
    bits |= jnp.where(err & pec.CELL_SIZE_TOO_SMALL, Status.CELL_SIZE_TOO_SMALL.value, 0)
    return bits.astype(jnp.int32)
