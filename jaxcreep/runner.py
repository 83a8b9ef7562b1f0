"""Checkpointed runs: the host loop over compiled chunks, writing one HDF5 file per run.

The only host work between chunks is progress, the atomic checkpoint, and
neighbor-list reallocation (after which the chunk is rerun from its start).
Each scene supplies its preparation, its compiled chunk, and what it stores;
the loop, the resume logic and the file handling are shared.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from . import _checks, boxes, disks, io, overdamped, schedules
from .scenes import homogeneous as hom
from .scenes import layered as lay
from .status import STATUS_CODES, SimulationError, first_failure


def _layout(nb: disks.Neighbors) -> dict:
    cap = nb.nbrs.cell_list_capacity
    return {
        "neighbors/max_occupancy": np.asarray(nb.nbrs.max_occupancy),
        "neighbors/cell_capacity": np.asarray(-1 if cap is None else cap),
    }


def _restored(nb: disks.Neighbors, data: dict) -> disks.Neighbors:
    cell = int(data["neighbors/cell_capacity"])
    return disks.with_layout(nb, int(data["neighbors/max_occupancy"]), None if cell < 0 else cell)


class _Rows:
    """Host copy of a scene's per-cycle record: C + 1 rows, NaN (or -1) until filled."""

    def __init__(self, names, rows: dict):
        self.names, self.rows = tuple(names), rows

    @classmethod
    def start(cls, first_row, cycles: int) -> _Rows:
        """Rows for ``cycles`` cycles, row 0 set to ``first_row`` (a record NamedTuple)."""
        rows = {}
        for k, v in zip(first_row._fields, first_row, strict=True):
            v = np.asarray(v)
            floating = np.issubdtype(v.dtype, np.floating)
            rows[k] = np.full(
                (cycles + 1, *v.shape),
                np.nan if floating else -1,
                dtype=v.dtype if floating else np.int64,
            )
        self = cls(first_row._fields, rows)
        self.set(0, first_row)
        return self

    @classmethod
    def load(cls, names, data: dict) -> _Rows:
        """Rows read back from a checkpoint."""
        return cls(names, {k: np.array(data[f"cycles/{k}"]) for k in names})

    def set(self, i: int, rec, j: int | None = None):
        for k, v in zip(self.names, rec, strict=True):
            v = np.asarray(v)
            self.rows[k][i] = v if j is None else v[j]

    def datasets(self) -> dict:
        return {f"cycles/{k}": v for k, v in self.rows.items()}


def _save(out, attrs, rows: _Rows, state_data: dict, done, failure_status=0, failure=""):
    a = dict(
        attrs,
        completed_cycles=int(done),
        failure=failure,
        failure_status=int(failure_status),
        status_codes=STATUS_CODES,
    )
    io.write_atomic(out, a, {**rows.datasets(), **state_data})


def _drive(
    out,
    attrs,
    rows: _Rows,
    state,
    nb,
    done: int,
    cycles: int,
    chunk: int,
    run_chunk: Callable,
    grow: Callable,
    state_data: Callable,
    progress: bool,
    label: str,
    postfix: Callable,
):
    """Run chunks until ``cycles`` are done, checkpointing after each one.

    Args:
      run_chunk: ``(state, nb, active) -> (state, nb, status, records)``.
      grow: ``(nb, state) -> nb`` with more capacity.
      state_data: ``(state, nb, rows, done) -> {dataset: array}`` for the checkpoint.
      postfix: ``rows -> str`` for the progress bar.

    Raises:
      SimulationError: with the cycle and increment of the first failure,
        after writing everything done before it.
    """
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=cycles, initial=done, unit="cycle", desc=label)
    try:
        while done < cycles:
            active = min(chunk, cycles - done)

            def run(nb, state=state, active=active):
                out = run_chunk(state, nb, active)
                return out[2], out

            status, (new_state, new_nb, _, recs), nb = disks.with_reallocation(
                run,
                lambda nb, state=state: grow(nb, state),
                nb,
                f"cycles {done + 1}-{done + active}",
            )
            codes = np.asarray(recs.status)[:active]
            bad = first_failure(codes)
            last = active if bad is None else bad + 1
            for j in range(last):
                rows.set(done + 1 + j, recs, j)
            state, nb = new_state, new_nb
            done += last
            if bad is not None:
                where = f"cycle {done}, increment {int(np.asarray(recs.failed_increment)[bad])}"
                _save(
                    out,
                    attrs,
                    rows,
                    state_data(state, nb, rows, done),
                    done,
                    int(codes[bad]),
                    where,
                )
                raise SimulationError(int(codes[bad]), where)
            _save(out, attrs, rows, state_data(state, nb, rows, done), done)
            if bar is not None:
                bar.update(last)
                bar.set_postfix_str(postfix(rows, done))
    finally:
        if bar is not None:
            bar.close()
    return rows


def _resume(out, scene, attrs):
    """(file attrs, data, completed cycles) of a compatible existing file, or None."""
    if not out.exists():
        return None
    io.check_compatible(out, scene, attrs)
    file_attrs, data = io.read(out)
    if file_attrs.get("failure"):
        raise SimulationError(int(file_attrs["failure_status"]), file_attrs["failure"])
    return file_attrs, data, int(file_attrs["completed_cycles"])


# ----------------------------------------------------------------------------- homogeneous


SOLVERS = ("fire", "overdamped")


def run_attrs(scene: str, params, config, dynamics=None, **extra) -> dict:
    """Root attributes of a run file: every traced parameter, every static setting, ``extra``.

    Args:
      scene: ``"homogeneous"`` or ``"layered"``.
      params: the scene's Params (traced scalars).
      config: the scene's static config dataclass.
      dynamics: :class:`jaxcreep.overdamped.Dynamics` of an overdamped run
        (``solver = "overdamped"`` and its eta, dt, period; no eta in the
        layered scene, which has no shift), or None for the quasistatic FIRE
        solver (``solver = "fire"``).
      **extra: run arguments that are neither (seed, cycles, chunk, ...).
    """
    solver = "fire" if dynamics is None else "overdamped"
    attrs = dict(scene=scene, solver=solver, dtype=str(jnp.result_type(params[0])))
    attrs.update({k: float(v) for k, v in params._asdict().items()})
    if dynamics is not None:
        attrs.update({k: float(v) for k, v in dynamics._asdict().items()})
        if scene == "layered":
            del attrs["eta"]
    for k, v in dataclasses.asdict(config).items():
        attrs[k] = v if isinstance(v, (bool, int, float, str)) else str(v)
    attrs.update(extra)
    return attrs


def _dynamics(solver: str, eta, dt, period):
    """Validated Dynamics for ``solver = "overdamped"``, None for ``"fire"``."""
    _checks.choice("solver", solver, SOLVERS)
    if solver == "fire":
        return None
    return overdamped.make_dynamics(eta=eta, dt=dt, period=period)


def _homogeneous_state(packing: hom.Packing):
    def data(state: hom.ShearState, nb, rows=None, done=None) -> dict:
        box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
        lx, ly = (float(v) for v in packing.lengths)
        return {
            "state/positions": np.asarray(boxes.cartesian(state.s, box)),
            "state/fractional": np.asarray(state.s),
            "state/radii": np.asarray(packing.radii),
            "state/box": np.array([lx, ly, float(state.shift)]),
            "state/wraps": np.asarray(state.wraps),
            **_layout(nb),
        }

    return data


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
    solver="fire",
    eta=overdamped.DEFAULTS["eta"],
    dt=overdamped.DEFAULTS["dt"],
    period=overdamped.DEFAULTS["period"],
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
      solver: ``"fire"`` (quasistatic: ``2 increments`` FIRE relaxations per
        cycle) or ``"overdamped"`` (the paper's dynamics, explicit Euler).
      eta, dt, period: the overdamped solver's feedback rate, time step and
        cycle period (ignored by ``"fire"``); dt is checked against the
        Euler bound 2/lambda_max of the relaxed state before cycling.
      **param_values: other :class:`Params` fields (tolerances, dt_max, ...).

    Returns:
      Summary dict: ``strain`` (C + 1,), ``deps`` per cycle, ``status``, ``path``.

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      SimulationError: a numerical failure, with the cycle and increment.
    """
    n = _checks.integer("n", n, lo=2)
    cycles = _checks.integer("cycles", cycles, lo=1)
    seed = _checks.integer("seed", seed, lo=0)
    chunk = _checks.integer("chunk", chunk, lo=1)
    params = hom.make_params(sigma=sigma, delta=delta, **param_values)
    dynamics = _dynamics(solver, eta, dt, period)
    config = config or hom.HomogeneousConfig(n=n)
    if config.n != n:
        raise ValueError(f"config.n ({config.n}) must equal n ({n})")
    attrs = run_attrs(
        "homogeneous",
        params,
        config,
        dynamics,
        seed=seed,
        cycles=cycles,
        chunk=chunk,
        packing_fraction=float(packing_fraction),
    )
    out = Path(out)
    flow = float(params.flow_strain)

    resumed = _resume(out, "homogeneous", attrs)
    if resumed is not None:
        _, data, done = resumed
        packing = hom.Packing(jnp.asarray(data["state/radii"]), jnp.asarray(data["state/box"][:2]))
        state = hom.ShearState(
            jnp.asarray(data["state/fractional"]),
            jnp.asarray(data["state/box"][2]),
            jnp.asarray(data["state/wraps"], jnp.int32),
        )
        nb = _restored(hom.allocate(state, packing, config, delta, flow), data)
        rows = _Rows.load(hom.CycleRecord._fields, data)
    else:
        packing, state, nb, _ = hom.prepare(
            seed, n, config, packing_fraction, config.radius_ratio, params
        )
        state, nb, info, steps, status = hom.relax_state(
            state, packing, config, params, nb, where="relaxation at sigma"
        )
        box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2, state.s.dtype))
        first = hom.CycleRecord(
            boxes.strain(state.shift, state.wraps, packing.lengths),
            info.sigma_m,
            info.energy,
            jnp.asarray(status),
            jnp.asarray(steps),
            jnp.asarray(-1),
            boxes.cartesian(state.s, box),
            state.shift,
        )
        rows = _Rows.start(first, cycles)
        done = 0
        state_data = _homogeneous_state(packing)
        if status:
            _save(
                out,
                attrs,
                rows,
                state_data(state, nb),
                0,
                status,
                "relaxation at sigma before cycling",
            )
            raise SimulationError(status, "relaxation at sigma before cycling")
        _save(out, attrs, rows, state_data(state, nb), 0)

    if dynamics is None:

        def run_chunk(st, nb, active):
            return hom.run_cycles(st, nb, packing, params, config, chunk, active)

    else:
        overdamped.check_time_step(dynamics.dt, hom.euler_bound(state, nb, packing, params))

        def run_chunk(st, nb, active):
            return hom.run_overdamped(st, nb, packing, params, dynamics, config, chunk, active)

    rows = _drive(
        out,
        attrs,
        rows,
        state,
        nb,
        done,
        cycles,
        chunk,
        run_chunk=run_chunk,
        grow=lambda nb, st: hom.grow(nb, st, packing, config, params),
        state_data=_homogeneous_state(packing),
        progress=progress,
        label=f"sigma={sigma} delta={delta}",
        postfix=lambda rows, done: f"strain={rows.rows['strain'][done]:.4f}",
    )
    strain = rows.rows["strain"]
    return dict(strain=strain, deps=np.diff(strain), status=rows.rows["status"], path=str(out))


# ----------------------------------------------------------------------------- layered


def _layered_state(packing: lay.Packing, params: lay.Params, transient: int, bin_width: float):
    def data(state: lay.SlopeState, nb, rows: _Rows, done: int) -> dict:
        r = np.asarray(lay.unwrapped(state, packing))
        lx = float(packing.lengths[0])
        out = {
            "state/positions": np.stack([r[:, 0] % lx, r[:, 1]], axis=1),
            "state/unwrapped": r,
            "state/fractional": np.asarray(state.s),
            "state/images": np.asarray(state.images),
            "state/radii": np.asarray(packing.radii),
            "state/frozen": np.asarray(packing.frozen),
            "state/box": np.asarray(packing.lengths),
            **_layout(nb),
        }
        if done > transient:
            y, du, err = lay.creep_profile(
                rows.rows["x"][: done + 1],
                rows.rows["y"][: done + 1],
                np.asarray(packing.frozen),
                transient,
                bin_width,
            )
            surface = float(np.nanmean(rows.rows["surface"][1 : done + 1]))
            out.update(
                {
                    "profile/y": y,
                    "profile/du": du,
                    "profile/du_err": err,
                    "profile/delta": np.asarray(
                        schedules.depth_profile(jnp.asarray(y), params.delta0, params.y0, surface)
                    ),
                }
            )
        return out

    return data


def _last_advance(rows: _Rows, done: int, packing: lay.Packing) -> float:
    """Mean x advance of the mobile disks in the last completed cycle."""
    x = rows.rows["x"]
    return float(np.mean((x[done] - x[done - 1])[~np.asarray(packing.frozen)]))


def layered(
    out,
    n=500,
    lx=31.25,
    gx=0.0008,
    gy=0.01,
    delta0=0.1,
    y0=45.0,
    yb=10.0,
    cycles=10,
    seed=0,
    chunk=2,
    transient=2,
    bin_width=5.0,
    config=None,
    progress=True,
    solver="fire",
    dt=overdamped.DEFAULTS["dt"],
    period=overdamped.DEFAULTS["period"],
    **param_values,
) -> dict:
    """Deposit (or resume), tilt, cycle and checkpoint a layered run into ``out``.

    Deposition under (0, -g_y), buffer y < yb frozen, then g_x applied and the
    slope relaxed; then ``cycles`` breathing cycles. The profile (``profile/``)
    is recomputed from ``cycles/x`` and ``cycles/y`` at every checkpoint once
    more than ``transient`` cycles are done. ``solver``, ``dt`` and ``period``
    as in :func:`homogeneous` (no shift, so no eta).

    Returns:
      Summary dict: ``profile`` (y, du, du_err) or None, ``status``, ``path``.

    Raises:
      ValueError: bad parameters or an incompatible existing file.
      SimulationError: a numerical failure, with the cycle and increment.
    """
    n = _checks.integer("n", n, lo=2)
    cycles = _checks.integer("cycles", cycles, lo=1)
    seed = _checks.integer("seed", seed, lo=0)
    chunk = _checks.integer("chunk", chunk, lo=1)
    transient = _checks.integer("transient", transient, lo=0, hi=cycles - 1)
    bin_width = _checks.positive("bin_width", bin_width)
    dynamics = _dynamics(solver, overdamped.DEFAULTS["eta"], dt, period)
    config = config or lay.LayeredConfig(n=n)
    if config.n != n:
        raise ValueError(f"config.n ({config.n}) must equal n ({n})")
    params = lay.make_params(
        max_delta=config.max_delta, gx=gx, gy=gy, delta0=delta0, y0=y0, **param_values
    )
    lay.check_geometry(n, lx, yb, y0, config.radius_ratio, config.max_delta, config.skin)
    attrs = run_attrs(
        "layered",
        params,
        config,
        dynamics,
        lx=float(lx),
        yb=float(yb),
        seed=seed,
        cycles=cycles,
        chunk=chunk,
        transient=transient,
        bin_width=float(bin_width),
    )
    out = Path(out)

    resumed = _resume(out, "layered", attrs)
    if resumed is not None:
        _, data, done = resumed
        packing = lay.Packing(
            jnp.asarray(data["state/radii"]),
            jnp.asarray(data["state/box"]),
            jnp.asarray(data["state/frozen"]),
        )
        state = lay.SlopeState(
            jnp.asarray(data["state/fractional"]), jnp.asarray(data["state/images"], jnp.int32)
        )
        nb = _restored(lay.allocate(state, packing, config), data)
        rows = _Rows.load(lay.CycleRecord._fields, data)
        state_data = _layered_state(packing, params, transient, bin_width)
    else:
        packing, state, nb, _ = lay.deposit(seed, n, lx, yb, config, params)
        state, nb, info, steps, status, ratio = lay.tilt(state, packing, config, params, nb)
        r = lay.unwrapped(state, packing)
        first = lay.CycleRecord(
            r[:, 0],
            r[:, 1],
            r[:, 0],
            r[:, 1],
            lay.surface_height(state, packing, config.surface_bins),
            jnp.asarray(status),
            jnp.asarray(steps),
            jnp.asarray(-1),
        )
        rows = _Rows.start(first, cycles)
        done = 0
        state_data = _layered_state(packing, params, transient, bin_width)
        if status:
            where = (
                f"tilting: the slope flowed at gx/gy = {ratio:.4g} on the way to "
                f"{gx / gy:.4g}, above its rest angle"
            )
            _save(out, attrs, rows, state_data(state, nb, rows, 0), 0, status, where)
            raise SimulationError(status, where)
        _save(out, attrs, rows, state_data(state, nb, rows, 0), 0)

    if dynamics is None:

        def run_chunk(st, nb, active):
            return lay.run_cycles(st, nb, packing, params, config, chunk, active)

    else:
        bound = lay.euler_bound(state, nb, packing, params, config)
        overdamped.check_time_step(dynamics.dt, bound)

        def run_chunk(st, nb, active):
            return lay.run_overdamped(st, nb, packing, params, dynamics, config, chunk, active)

    rows = _drive(
        out,
        attrs,
        rows,
        state,
        nb,
        done,
        cycles,
        chunk,
        run_chunk=run_chunk,
        grow=lambda nb, st: lay.grow(nb, st, packing, config),
        state_data=state_data,
        progress=progress,
        label=f"gx={gx} delta0={delta0} y0={y0}",
        postfix=lambda rows, done: f"last advance={_last_advance(rows, done, packing):.4f}",
    )
    profile = None
    if cycles > transient:
        profile = lay.creep_profile(
            rows.rows["x"], rows.rows["y"], np.asarray(packing.frozen), transient, bin_width
        )
    return dict(profile=profile, status=rows.rows["status"], path=str(out))
