"""Finite differences of the ensemble-mean creep rate: central (CRN) and coupled restarts.

Both estimate d f / d theta_k of the mean creep rate f(theta) (the homogeneous
delta eps per cycle, the layered surface advance per cycle) by central differences
(f(theta + h e_k) - f(theta - h e_k)) / 2 h with common random numbers: the two sides of
a difference start from the same state. They differ in where that state comes from.

- :func:`central`: each seed's packing, prepared and loaded at theta +- h, cycled
  ``transient + cycles`` cycles; a seed's difference is of its two rates after the
  transient. The reference: an ensemble finite difference of the stationary rate.
- :func:`restarts`: one run per seed at theta; after ``transient`` cycles its state is
  taken every ``spacing`` cycles (``samples`` states); from each state a pair is loaded at
  theta +- h and cycled ``cycles`` cycles. The pair starts from one state of the
  stationary ensemble at theta, so the two sides follow the same plastic events until
  one of them is triggered differently, and the difference of their advances stays
  small for the first cycles; no transient is paid per difference. It estimates the
  derivative of the rate over the first ``cycles`` cycles after the change, which
  differs from the stationary derivative where the response relaxes over more cycles:
  ``info["by_cycle"]`` holds the estimate cycle by cycle after the change, and
  ``info["drift"]`` the late half's estimate minus the early half's (a bias check).

The standard error is over seeds (the states along one seed's run are correlated):
the scatter of the per-seed estimates over sqrt(S). Every run is a checkpointed sweep
file named after a digest of its points, so an interrupted estimate resumes and a
repeated one is free. ``benchmarks/gradients.py`` measures the variance and the cost of
both on the same seeds.
"""

from __future__ import annotations

import hashlib
import itertools
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import numpy as np

from .. import _checks, io, runner, sweep
from .result import Gradient

if TYPE_CHECKING:
    from ..scene import Scene


def _checked(scene, at, steps, seeds, need_steps=True):
    """``at`` completed with the scene's defaults, ``steps`` checked (at least one unless
    ``need_steps`` is False), the seeds as a list."""
    for name in (*at, *steps):
        _checks.choice("parameter", name, scene.grid_names)
    if need_steps and not steps:
        raise ValueError(f"steps must name at least one of {list(scene.grid_names)}")
    for name, h in steps.items():
        _checks.positive(f"step of {name}", h)
    at = {k: float(at.get(k, scene.DEFAULTS[k])) for k in scene.grid_names}
    if isinstance(seeds, int | np.integer):
        seed_list = list(range(int(seeds)))
    else:
        seed_list = [int(k) for k in seeds]
    if len(seed_list) < 2:
        raise ValueError(f"seeds must give at least 2 seeds (the standard error); got {seeds}")
    return at, seed_list


def _stencil(scene, at, steps, seeds, copies=1):
    """The points of the differences: for each name, seed, copy and sign (+h, -h), in that
    order; the columns of every grid parameter, the seeds, the signs."""
    rows = [
        (name, seed, sign)
        for name in steps
        for seed in seeds
        for _ in range(copies)
        for sign in (1.0, -1.0)
    ]
    cols = {k: np.full(len(rows), v) for k, v in at.items()}
    for i, (name, _, sign) in enumerate(rows):
        cols[name][i] += sign * steps[name]
    return cols, np.array([r[1] for r in rows], np.int64)


#: Run options that change no number of the runs, left out of a file's name.
_UNNAMED = ("progress", "preparations")


def _named(directory, stem, grid, options: dict, starts=None, extend=False) -> Path:
    """The sweep file of ``grid`` in ``directory``: named after a digest of the points, the
    run's ``options`` (but :data:`_UNNAMED`; ``extend``: but ``cycles`` too, so that a call
    with more cycles extends the file) and the starting states."""
    h = hashlib.sha1()
    for a in (*grid.params.values(), grid.seed):
        h.update(np.ascontiguousarray(a).tobytes())
    unnamed = (*_UNNAMED, "cycles") if extend else _UNNAMED
    named = {k: v for k, v in options.items() if k not in unnamed}
    h.update(repr(sorted((k, repr(v)) for k, v in named.items())).encode())
    if starts is not None:
        h.update(runner.starts_key(starts).encode())
    Path(directory).mkdir(parents=True, exist_ok=True)
    return Path(directory) / f"{stem}_{h.hexdigest()[:12]}.h5"


def _swept(directory, stem, scene, cols, seed, base, starts=None, extend=False, **kwargs):
    """One sweep of the points (``cols``, ``seed``) in its file in ``directory``
    (:func:`_named`); (result, seconds).

    Raises:
      ValueError: naming the points that flowed or failed.
    """
    grid = sweep.points_grid(scene, seed, **cols)
    path = _named(directory, stem, grid, {**base, **kwargs}, starts, extend)
    t0 = time.perf_counter()
    res = sweep.run(scene, path, points=grid, starts=starts, **base, **kwargs)
    bad = np.flatnonzero(res["status"] != 0)
    if bad.size:
        where = ", ".join(
            f"seed {int(grid.seed[i])} at "
            + ", ".join(f"{k}={grid.params[k][i]:.4g}" for k in grid.params)
            for i in bad[:3]
        )
        raise ValueError(
            f"{bad.size} of {len(grid.seed)} runs flowed or failed ({where}; the status in "
            f"{str(path)!r}): move the point away from sigma_c or lower the step"
        )
    return res, time.perf_counter() - t0


def _steps_text(steps) -> str:
    """The half steps in words: ``h_sigma = 0.0005, h_delta = 0.01``."""
    return ", ".join(f"h_{k} = {h:.3g}" for k, h in steps.items())


def _per_cycle(scene, res, first):
    """The advance in each cycle after ``first`` of every point (:meth:`Scene.advances`),
    shape (P, C - first)."""
    packing = runner.last_states(scene, res["path"]).packing
    return scene.advances(res["cycles"], packing)[:, first:]


def _over_seeds(per_seed):
    """Mean over seeds (axis 0) and its standard error."""
    per_seed = np.asarray(per_seed)
    return per_seed.mean(axis=0), per_seed.std(axis=0, ddof=1) / np.sqrt(per_seed.shape[0])


def central(
    scene: Scene,
    directory: str | os.PathLike[str],
    at: Mapping[str, float],
    steps: Mapping[str, float],
    seeds: int | Sequence[int] = 8,
    cycles: int = 8,
    transient: int = 2,
    base: Mapping | None = None,
    **sweep_kwargs,
) -> Gradient:
    """Central differences of the mean rate with common random numbers, from fresh packings.

    Args:
      scene: the scene (:class:`jaxcreep.Homogeneous` or :class:`jaxcreep.Layered`).
      directory: folder of the sweep files.
      at: the point theta, ``{name: value}`` of grid parameters (the rest: the scene's
        DEFAULTS), e.g. ``{"sigma": 0.004, "delta": 0.1}``.
      steps: the half step h of each differentiated parameter, ``{name: h}`` (> 0).
      seeds: number of seeds (0 .. S - 1) or a list (>= 2).
      cycles: cycles of each run counted in its rate (after ``transient``).
      transient: cycles left out at the start of each run.
      base: any other Params field; ``**sweep_kwargs``: :func:`jaxcreep.sweep.run`'s
        settings (solver, setup, progress, preparations, ...).

    Returns:
      :class:`Gradient` (``estimator="central"``): value and se per name (rate units per
      parameter unit), ``info``: ``mean``/``mean_se`` (the rate at theta, the mean of the
      two sides), ``per_seed`` (S, P), ``runs``, ``cycles_run``, ``seconds``.

    Raises:
      ValueError: bad arguments, or runs that flowed or failed.
    """
    return _contrasts(
        scene, directory, "central", at, steps, seeds, (cycles, transient), base, sweep_kwargs
    )


def factorial(
    scene: Scene,
    directory: str | os.PathLike[str],
    at: Mapping[str, float],
    steps: Mapping[str, float],
    seeds: int | Sequence[int] = 8,
    cycles: int = 8,
    transient: int = 2,
    base: Mapping | None = None,
    **sweep_kwargs,
) -> Gradient:
    """Every derivative of the mean rate from one two-level factorial stencil on common packings.

    Each seed's packing runs at the 2^P corners theta + sum_k s_k h_k e_k (s_k = +-1) of
    the P parameters in ``steps``; the derivative in parameter k is the contrast
    sum_corners s_k f / (2^P h_k). Every run enters every derivative, so at the same number
    of runs the variance of each derivative is 1/P of the central differences' (2 P runs
    per seed there, two for each parameter), and the bias is of the same order (odd terms
    and the mixed second derivatives cancel; O(h^2) terms remain). The same runs give the
    mixed derivatives d^2 f / d theta_j d theta_k (``info["mixed"]``). With one parameter
    it is :func:`central`.

    Args:
      scene, directory, at, steps, seeds, cycles, transient, base, **sweep_kwargs: as
        :func:`central`.

    Returns:
      :class:`Gradient` (``estimator="factorial"``): value and se per name; ``info``:
      ``mean``/``mean_se`` (the mean over the corners, f(theta) + O(h^2)), ``mixed`` and
      ``mixed_se`` ``{(name_j, name_k): value}``, ``per_seed`` (S, P), ``runs``,
      ``cycles_run``, ``seconds``.

    Raises:
      ValueError: bad arguments, or runs that flowed or failed.
    """
    return _contrasts(
        scene, directory, "factorial", at, steps, seeds, (cycles, transient), base, sweep_kwargs
    )


def _corners(kind: str, p: int) -> np.ndarray:
    """The stencil's corners in units of the steps, shape (C, P): the 2^P sign combinations
    (factorial), or +e_k and -e_k for each parameter in turn (central)."""
    if kind == "factorial":
        return np.array(list(itertools.product((1.0, -1.0), repeat=p)))
    return np.repeat(np.eye(p), 2, axis=0) * np.tile([1.0, -1.0], p)[:, None]


def _contrasts(scene, directory, kind, at, steps, seeds, window, base, sweep_kwargs) -> Gradient:
    """:func:`central` or :func:`factorial` (``kind``): every seed's packing run at each
    corner of the stencil (one sweep), each derivative the contrast of the corners' rates
    over the seeds; ``window`` is (counted cycles, transient)."""
    at, seed_list = _checked(scene, at, steps, seeds)
    cycles = _checks.integer("cycles", window[0], lo=1)
    transient = _checks.integer("transient", window[1], lo=0)
    names, h = list(steps), np.array(list(steps.values()))
    corners = _corners(kind, len(names))
    S, C = len(seed_list), len(corners)
    cols = {k: np.full(S * C, v) for k, v in at.items()}
    for k, name in enumerate(names):
        cols[name] = cols[name] + np.tile(corners[:, k] * h[k], S)
    seed = np.repeat(np.array(seed_list, np.int64), C)
    res, seconds = _swept(
        directory, kind, scene, cols, seed, dict(base or {}), cycles=transient + cycles,
        transient=transient, **sweep_kwargs,
    )  # fmt: skip
    rate = _per_cycle(scene, res, transient).mean(axis=1).reshape(S, C)
    per_seed = rate @ corners / (np.abs(corners).sum(axis=0) * h)
    value, se = _over_seeds(per_seed)
    mean, mean_se = _over_seeds(rate.mean(axis=1))
    info = dict(mean=float(mean), mean_se=float(mean_se), per_seed=per_seed, runs=len(seed))
    info.update(cycles_run=len(seed) * (transient + cycles), seconds=seconds, path=res["path"])
    if kind == "factorial":
        info.update(_mixed(rate, corners, names, h))
    stencil = f"a {C}-corner factorial stencil" if kind == "factorial" else "central differences"
    description = (
        f"mean rate over cycles {transient + 1}-{transient + cycles}, {stencil} "
        f"({_steps_text(steps)}) on common packings"
    )
    return Gradient(kind, description, tuple(names), value, se, info)


def _mixed(rate, signs, names, h) -> dict:
    """The mixed derivatives d^2 f / d theta_j d theta_k (j < k) of the corners' rates
    (S, 2^P), with their standard errors over seeds: ``dict(mixed, mixed_se)``."""
    mixed, mixed_se = {}, {}
    for j, k in itertools.combinations(range(len(names)), 2):
        m, e = _over_seeds(rate @ (signs[:, j] * signs[:, k]) / (len(signs) * h[j] * h[k]))
        mixed[(names[j], names[k])], mixed_se[(names[j], names[k])] = float(m), float(e)
    return dict(mixed=mixed, mixed_se=mixed_se)


def _snapshots(directory, scene, at, seeds, base, transient, samples, spacing, kwargs):
    """The states of one run per seed at ``at`` after ``transient + j spacing`` cycles,
    j = 0 .. samples - 1, each read from the run's file as it is extended and kept beside it
    (``<file>.cycle<c>.h5``: a later call with other steps, or more samples, reuses them);
    (list of :class:`jaxcreep.runner.Starts`, the base result, seconds).

    Raises:
      ValueError: a base file extended past a state it did not keep (delete it to rerun).
    """
    cols = {k: np.full(len(seeds), v) for k, v in at.items()}
    seed = np.array(seeds, np.int64)
    kwargs = {**kwargs, "chunk": spacing, "transient": 0}
    path = _named(directory, "base", sweep.points_grid(scene, seed, **cols), {**base, **kwargs},
                  extend=True)  # fmt: skip

    def done():
        return int(io.read(path)[0]["completed_cycles"]) if path.exists() else 0

    taken, seconds = [], 0.0
    for j in range(samples):
        cycle = transient + j * spacing
        kept = path.with_name(f"{path.stem}.cycle{cycle}.h5")
        if kept.exists():
            taken.append(runner.last_states(scene, kept))
        else:
            if done() > cycle:
                raise ValueError(
                    f"{str(path)!r} ran past cycle {cycle} without keeping its state there: "
                    "delete it to run the base runs again"
                )
            res, s = _swept(
                directory, "base", scene, cols, seed, base, extend=True, cycles=cycle, **kwargs
            )
            seconds += s
            st = runner.last_states(scene, res["path"])
            datasets = {**io.fields_datasets("packing", st.packing)}
            datasets.update(io.fields_datasets("state", st.state))
            io.write_atomic(kept, {"cycle": cycle, "base": path.name}, datasets)
            taken.append(st)
    last = transient + (samples - 1) * spacing
    res, s = _swept(
        directory, "base", scene, cols, seed, base, extend=True, cycles=max(last, done()),
        **kwargs,
    )  # fmt: skip
    res["cycles"] = {k: v[:, : last + 1] for k, v in res["cycles"].items()}
    return taken, res, seconds + s


def _pair_starts(taken, names, seeds: int, samples: int) -> runner.Starts:
    """The pairs' starting states in the stencil's order (name, seed, sample, sign), from
    the states ``taken[j]`` (leading axis: the seeds) of each sample j."""
    order = [(i, j) for _ in names for i in range(seeds) for j in range(samples) for _ in "+-"]
    return runner.Starts(
        *(
            jax.tree.map(
                lambda *a: np.stack([np.asarray(a[j])[i] for i, j in order]),
                *[getattr(t, part) for t in taken],
            )
            for part in ("packing", "state")
        )
    )


def _by_cycle(diff: np.ndarray) -> dict:
    """The restart estimates cycle by cycle after the change, and the late half's minus the
    early half's (None for one cycle), from ``diff`` (P, S, samples, cycles)."""
    by_cycle, by_cycle_se = _over_seeds(diff.mean(axis=2).transpose(1, 0, 2))
    drift = drift_se = None
    cycles = diff.shape[-1]
    if cycles > 1:
        half = cycles // 2
        late = diff[..., cycles - half :].mean(axis=(2, 3)) - diff[..., :half].mean(axis=(2, 3))
        drift, drift_se = _over_seeds(late.T)
    return dict(by_cycle=by_cycle, by_cycle_se=by_cycle_se, drift=drift, drift_se=drift_se)


def restarts(
    scene: Scene,
    directory: str | os.PathLike[str],
    at: Mapping[str, float],
    steps: Mapping[str, float],
    seeds: int | Sequence[int] = 4,
    cycles: int = 2,
    states: tuple[int, int, int] = (4, 4, 2),
    base: Mapping | None = None,
    **sweep_kwargs,
) -> Gradient:
    """Central differences of the rate from pairs restarted along one run per seed at theta.

    With ``states = (T, K, s)``, seed k runs T + (K - 1) s cycles at theta; its state after
    cycle T + j s (j = 0 .. K - 1) starts a pair, each side loaded at theta +- h e_name (the
    stress, the tilt applied from that state) and cycled ``cycles`` cycles; the pair's
    difference of its mean advance per cycle over 2 h is one estimate. Costs
    S (T + (K - 1) s) + 2 S K cycles per name in all (the base run is shared by every name).

    Args:
      scene, directory, at, steps, base, **sweep_kwargs: as :func:`central`.
      seeds: number of seeds (0 .. S - 1) or a list (>= 2).
      cycles: cycles of each side after its restart (>= 1).
      states: (T, K, s): cycles at theta before the first state is taken (>= 1), states
        taken per seed (>= 1), cycles between them (>= 1).

    Returns:
      :class:`Gradient` (``estimator="restarts"``): value and se per name; ``info``:
      ``mean``/``mean_se`` (the base runs' rate at theta after T; NaN for K = 1),
      ``by_cycle``/``by_cycle_se`` (P, cycles): the estimate from each cycle after the
      restart alone; ``drift``/``drift_se``: the estimate from the late half of the cycles
      minus the early half's (nonzero where the response to the change has not relaxed
      within ``cycles``; None for one cycle); ``per_seed`` (S, P); ``pairs`` (P, S, K,
      cycles): each pair's estimate from each cycle; ``base_advances`` (S, C): the base
      runs' advance per cycle after T; ``runs``, ``cycles_run``, ``seconds`` (base, pairs).

    Raises:
      ValueError: bad arguments, or runs that flowed or failed.
    """
    at, seed_list = _checked(scene, at, steps, seeds)
    transient = _checks.integer("states[0] (transient)", states[0], lo=1)
    samples = _checks.integer("states[1] (samples)", states[1], lo=1)
    spacing = _checks.integer("states[2] (spacing)", states[2], lo=1)
    cycles = _checks.integer("cycles", cycles, lo=1)
    base = dict(base or {})
    taken, base_res, base_s = _snapshots(
        directory, scene, at, seed_list, base, transient, samples, spacing, sweep_kwargs
    )
    names, S = list(steps), len(seed_list)
    cols, seed = _stencil(scene, at, steps, seed_list, copies=samples)
    res, pair_s = _swept(
        directory, "pairs", scene, cols, seed, base, starts=_pair_starts(taken, names, S, samples),
        cycles=cycles, transient=0, **sweep_kwargs,
    )  # fmt: skip
    adv = _per_cycle(scene, res, 0).reshape(len(names), S, samples, 2, cycles)
    h = np.array(list(steps.values()))[:, None, None, None]
    diff = (adv[:, :, :, 0] - adv[:, :, :, 1]) / (2.0 * h)  # (names, S, samples, cycles)
    per_seed = diff.mean(axis=(2, 3)).T
    value, se = _over_seeds(per_seed)
    base_adv = _per_cycle(scene, base_res, transient)
    mean = mean_se = np.nan  # one sample: no cycle after the transient
    if base_adv.shape[1]:
        mean, mean_se = _over_seeds(base_adv.mean(axis=1))
    info = dict(mean=float(mean), mean_se=float(mean_se), **_by_cycle(diff), per_seed=per_seed)
    info.update(
        pairs=diff,
        base_advances=base_adv,
        runs=S + len(seed),
        cycles_run=S * (transient + (samples - 1) * spacing) + len(seed) * cycles,
        seconds=dict(base=base_s, pairs=pair_s),
        path=res["path"],
    )
    description = (
        f"mean rate over {cycles} cycle(s) after a change by +-h ({_steps_text(steps)}) from "
        "states along runs at theta"
    )
    return Gradient("restarts", description, tuple(names), value, se, info)
