"""Batches of points: the compiled protocols vmapped over a leading axis and sharded.

The batch axis (P points) is sharded over the devices with ``jax.sharding``
(and over processes started with ``jax.distributed``), so the same call runs
on one CPU, on a multi-GPU machine or on a cluster. Every device runs its own
loops on its own points (``shard_map`` of ``vmap``); nothing is exchanged
while they run, so a point's result does not depend on the device count.
Parameters are traced: one compiled program serves every batch of the same
shape (P, N and the scene's structure).
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from . import disks, protocol, relax

if TYPE_CHECKING:
    from .scene import Scene
    from .solver import Solver

#: Name of the vmapped (and sharded) batch axis.
AXIS = "points"


def make_mesh(points: int) -> Mesh:
    """A one-axis device mesh for ``points`` points.

    One process: as many devices as there are points, at most all of them.
    Several processes: every device (each process holds its share).
    """
    devices = jax.devices()
    if jax.process_count() == 1:
        devices = devices[: max(1, min(points, len(devices)))]
    # Auto axes: the partitioner propagates the batch sharding through the program.
    return jax.make_mesh(
        (len(devices),), (AXIS,), axis_types=(jax.sharding.AxisType.Auto,), devices=devices
    )


def padded(points: int, mesh: Mesh) -> int:
    """The batch size: ``points`` rounded up to a multiple of the mesh's devices."""
    size = mesh.devices.size
    return -(-points // size) * size


def shard(tree: Any, mesh: Mesh) -> Any:
    """Place host arrays (leading axis divisible by the device count) on the mesh."""
    sharding = NamedSharding(mesh, P(AXIS))

    def put(a):
        a = np.asarray(a)
        return jax.make_array_from_callback(a.shape, sharding, lambda index: a[index])

    return jax.tree.map(put, tree)


def host(tree: Any) -> Any:
    """Every process's full copy of (possibly multi-process) global arrays, as numpy."""
    if jax.process_count() == 1:
        return jax.tree.map(np.asarray, tree)
    from jax.experimental import multihost_utils

    return multihost_utils.process_allgather(tree, tiled=True)


def _per_device(fn, mesh):
    """``fn`` vmapped over each device's share of the batch (``shard_map``)."""
    spec = P(AXIS)
    return jax.shard_map(jax.vmap(fn), mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False)


@functools.partial(jax.jit, static_argnames=("scene", "mesh"))
def load(
    scene: Scene, state: Any, nb: disks.Neighbors, packing: Any, params: Any, mesh: Mesh
) -> tuple[relax.Relaxed, Any]:
    """:func:`jaxcreep.protocol.load` of every point.

    Args:
      scene: the scene (static).
      state, nb, packing, params: batched (leading axis P, sharded on ``mesh``).
      mesh: one-axis device mesh (:func:`make_mesh`).

    Returns:
      (Relaxed, Record of cycle 0), each with leading axis P.
    """

    def one(st, nb, pk, pr):
        return protocol.load(scene, st, nb, pk, pr)

    return _per_device(one, mesh)(state, nb, packing, params)


@functools.partial(jax.jit, static_argnames=("scene", "cycles", "mesh"))
def run(
    scene: Scene,
    state: Any,
    nb: disks.Neighbors,
    packing: Any,
    params: Any,
    solver: Solver,
    status: jax.Array,
    active: jax.Array,
    cycles: int,
    mesh: Mesh,
) -> tuple[Any, disks.Neighbors, jax.Array, Any]:
    """``cycles`` breathing cycles of every point by ``solver``
    (:func:`jaxcreep.protocol.run_cycles`).

    Args:
      scene: the scene (static).
      state, nb, packing, params: batched (leading axis P, sharded on ``mesh``).
      solver: the :class:`jaxcreep.solver.Solver`, its options batched (leading axis P).
      status: incoming status per point, shape (P,); a nonzero entry skips it.
      active: traced number of cycles actually run per point, shape (P,) (0 for a point
        that repeats: it takes no step).
      cycles: compiled cycles per chunk (static).
      mesh: one-axis device mesh.

    Returns:
      (state, nb, status, records) with records of shape (P, cycles, ...).
    """

    def one(st, nb, pk, pr, sol, code, act):
        return protocol.run_cycles(scene, st, nb, pk, pr, cycles, act, code, sol)

    return _per_device(one, mesh)(state, nb, packing, params, solver, status, active)
