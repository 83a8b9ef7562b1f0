"""Checkpointed runs: the host loop over compiled chunks, writing one HDF5 file.

The only host work between chunks is progress, the atomic checkpoint, and
neighbor-list reallocation (then the chunk is rerun from its start).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from . import _checks, boxes, disks, io
from .scenes import homogeneous as hom
from .status import RECOVERABLE, SimulationError, Status, first_failure

SCENE = "homogeneous"


def _restore_layout(nb: hom.Neighbors, max_occupancy: int, cell_capacity) -> hom.Neighbors:
    """Give a freshly allocated list the static layout of a checkpointed run."""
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
    return hom.Neighbors(nbrs, nb.box_ref)


def run_attrs(
    n,
    sigma,
    delta,
    cycles,
    seed,
    params: hom.Params,
    config: hom.HomogeneousConfig,
    packing_fraction,
    chunk,
) -> dict:
    """Every parameter of a homogeneous run, as stored in the file's root attributes."""
    return dict(
        scene=SCENE,
        solver="fire",
        n=int(n),
        sigma=float(sigma),
        delta=float(delta),
        cycles=int(cycles),
        seed=int(seed),
        force_tol=float(params.force_tol),
        stress_tol=float(params.stress_tol),
        dt_max=float(params.dt_max),
        flow_strain=float(params.flow_strain),
        v0=float(params.v0),
        increments=config.increments,
        max_steps=config.max_steps,
        direction=config.direction,
        radius_ratio=config.radius_ratio,
        skin=config.skin,
        packing_fraction=float(packing_fraction),
        chunk=int(chunk),
        dtype=str(params.sigma.dtype),
    )


class _Record:
    """Host copy of the per-cycle arrays, C + 1 rows, NaN until filled."""

    FIELDS = ("strain", "stress", "energy", "status", "steps", "failed_increment", "shift")

    def __init__(self, cycles: int, n: int, data: dict | None = None):
        if data is not None:
            self.rows = {k: np.array(data[f"cycles/{k}"]) for k in self.FIELDS}
            self.positions = np.array(data["cycles/positions"])
            return
        self.rows = {
            k: np.full(cycles + 1, np.nan) for k in ("strain", "stress", "energy", "shift")
        }
        for k in ("status", "steps", "failed_increment"):
            self.rows[k] = np.full(cycles + 1, -1, dtype=np.int64)
        self.positions = np.full((cycles + 1, n, 2), np.nan)

    def set(self, i: int, rec: hom.CycleRecord, j: int | None = None):
        pick = (lambda a: np.asarray(a)) if j is None else (lambda a: np.asarray(a)[j])
        self.rows["strain"][i] = pick(rec.strain)
        self.rows["stress"][i] = pick(rec.sigma_m)
        self.rows["energy"][i] = pick(rec.energy)
        self.rows["status"][i] = pick(rec.status)
        self.rows["steps"][i] = pick(rec.steps)
        self.rows["failed_increment"][i] = pick(rec.failed_increment)
        self.rows["shift"][i] = pick(rec.shift)
        self.positions[i] = pick(rec.positions)

    def datasets(self) -> dict:
        out = {f"cycles/{k}": v for k, v in self.rows.items()}
        out["cycles/positions"] = self.positions
        return out


def _state_datasets(state: hom.ShearState, packing: hom.Packing, nb: hom.Neighbors) -> dict:
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
    return {
        "state/positions": np.asarray(boxes.cartesian(state.s, box)),
        "state/fractional": np.asarray(state.s),
        "state/radii": np.asarray(packing.radii),
        "state/box": np.array(
            [float(packing.lengths[0]), float(packing.lengths[1]), float(state.shift)]
        ),
        "state/wraps": np.asarray(state.wraps),
        "neighbors/max_occupancy": np.asarray(nb.nbrs.max_occupancy),
        "neighbors/cell_capacity": np.asarray(
            -1 if nb.nbrs.cell_list_capacity is None else nb.nbrs.cell_list_capacity
        ),
    }


def homogeneous(
    out,
    n=500,
    sigma=0.007,
    delta=0.06,
    cycles=20,
    seed=0,
    chunk=5,
    packing_fraction=disks.PAPER_PACKING_FRACTION,
    config=None,
    progress=True,
    **param_values,
) -> dict:
    """Prepare (or resume), cycle, and checkpoint a homogeneous run into ``out``.

    The file is rewritten atomically after the preparation and after every
    chunk of ``chunk`` cycles. Started again with the same arguments, the run
    resumes from the last checkpoint; a file from other parameters raises.

    Args:
      out: HDF5 path.
      n, sigma, delta, cycles, seed: the run (see the CLI).
      chunk: cycles per compiled chunk (the checkpoint interval).
      packing_fraction: nominal packing fraction of the random placement.
      config: static :class:`HomogeneousConfig` (default: ``n`` and defaults).
      progress: show a tqdm bar.
      **param_values: other :class:`Params` fields (tolerances, dt_max, ...).

    Returns:
      Summary dict: ``strain`` (C + 1,), ``deps`` per cycle, ``status``.

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      SimulationError: a numerical failure, with the cycle and increment.
    """
    n = _checks.integer("n", n, lo=2)
    cycles = _checks.integer("cycles", cycles, lo=1)
    seed = _checks.integer("seed", seed, lo=0)
    chunk = _checks.integer("chunk", chunk, lo=1)
    params = hom.make_params(sigma=sigma, delta=delta, **param_values)
    config = config or hom.HomogeneousConfig(n=n)
    if config.n != n:
        raise ValueError(f"config.n ({config.n}) must equal n ({n})")
    attrs = run_attrs(n, sigma, delta, cycles, seed, params, config, packing_fraction, chunk)
    out = Path(out)

    if out.exists():
        io.check_compatible(out, SCENE, attrs)
        file_attrs, data = io.read(out)
        done = int(file_attrs["completed_cycles"])
        if file_attrs.get("failure"):
            raise SimulationError(int(file_attrs["failure_status"]), file_attrs["failure"])
        packing = hom.Packing(jnp.asarray(data["state/radii"]), jnp.asarray(data["state/box"][:2]))
        state = hom.ShearState(
            jnp.asarray(data["state/fractional"]),
            jnp.asarray(data["state/box"][2]),
            jnp.asarray(data["state/wraps"], jnp.int32),
        )
        nb = hom.allocate(state, packing, config, delta, float(params.flow_strain))
        cell = int(data["neighbors/cell_capacity"])
        nb = _restore_layout(nb, int(data["neighbors/max_occupancy"]), None if cell < 0 else cell)
        record = _Record(cycles, n, data)
    else:
        packing, state, nb, _ = hom.prepare(
            seed, n, config, packing_fraction, config.radius_ratio, params
        )
        state, nb, info, steps, status = hom.relax_state(
            state, packing, config, params, nb, where="relaxation at sigma"
        )
        record = _Record(cycles, n)
        box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
        record.set(
            0,
            hom.CycleRecord(
                boxes.strain(state.shift, state.wraps, packing.lengths),
                info.sigma_m,
                info.energy,
                status,
                steps,
                -1,
                boxes.cartesian(state.s, box),
                state.shift,
            ),
        )
        done = 0
        if status:
            _save(
                out,
                attrs,
                record,
                state,
                packing,
                nb,
                done,
                status,
                "relaxation at sigma before cycling",
            )
            raise SimulationError(status, "relaxation at sigma before cycling")
        _save(out, attrs, record, state, packing, nb, done)

    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cycles, initial=done, unit="cycle", desc=f"sigma={sigma} delta={delta}")
    try:
        while done < cycles:
            active = min(chunk, cycles - done)
            for _ in range(8):
                new_state, new_nb, status, recs = hom.run_cycles(
                    state, nb, packing, params, config, chunk, active
                )
                status = int(status)
                if status & RECOVERABLE:
                    nb = hom.grow(nb, state, packing, config, params)
                    continue
                break
            else:
                raise SimulationError(status, "neighbor list kept overflowing")
            codes = np.asarray(recs.status)[:active]
            bad = first_failure(codes)
            last = active if bad is None else bad + 1
            for j in range(last):
                record.set(done + 1 + j, recs, j)
            state, nb = new_state, new_nb
            if bad is not None:
                where = (
                    f"cycle {done + bad + 1}, increment "
                    f"{int(np.asarray(recs.failed_increment)[bad])}"
                )
                done += last
                _save(out, attrs, record, state, packing, nb, done, int(codes[bad]), where)
                raise SimulationError(int(codes[bad]), where)
            done += last
            _save(out, attrs, record, state, packing, nb, done)
            if bar is not None:
                bar.update(last)
                bar.set_postfix(strain=f"{record.rows['strain'][done]:.4f}")
    finally:
        if bar is not None:
            bar.close()
    strain = record.rows["strain"]
    return dict(strain=strain, deps=np.diff(strain), status=record.rows["status"], path=str(out))


def _save(out, attrs, record, state, packing, nb, done, failure_status=0, failure=""):
    a = dict(
        attrs,
        completed_cycles=int(done),
        failure=failure,
        failure_status=int(failure_status),
        status_codes="; ".join(f"{int(s)}={s.name}" for s in Status if s),
    )
    data = record.datasets()
    data.update(_state_datasets(state, packing, nb))
    io.write_atomic(out, a, data)
