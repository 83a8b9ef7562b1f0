"""What the command line and the figures show of the homogeneous scene
(:attr:`jaxcreep.scene.Scene.views`; :data:`jaxcreep.scene.VIEWS` lists the entries)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .. import boxes
from ..scene import HELP_SHARED

SUMMARY = (
    "one run of the homogeneous scene: a periodic box of N disks at fixed shear stress "
    "sigma, breathing with amplitude Delta; prints the strain and the creep rate delta "
    "eps per cycle"
)

FLOW_HINT = (
    "sigma is at or above this packing's yield stress; `jaxcreep critical-stress --n {n} "
    "--seed {seed}` measures its sigma_c (descending from flow), below which a run holds"
)

HELP: dict[str, str] = dict(
    HELP_SHARED,
    sigma="applied shear stress (V0 / r_min^2)",
    delta="breathing amplitude Delta (the box goes l_x / (1 + Delta), l_y (1 + Delta))",
    stress_tol="and |sigma_m - sigma| < stress_tol",
    flow_strain="strain moved in one relaxation that counts as flowing",
    packing_fraction="nominal packing fraction of the random placement",
    critical="also measure sigma_c of every seed (descending stress, from flow)",
    critical_start="stress that descent starts from (it must flow there)",
    critical_step="stress step of that descent",
    critical_solver="solver of that descent: fire, slow-shift or quasistatic (their defaults)",
    from_above="start every point from the state arrested at its seed's sigma_c (the "
    "paper's preparation), loaded from there to sigma; implies --critical",
    direction="first-half deformation of the box",
)

CLI_DEFAULTS: dict[str, dict] = dict(
    run=dict(n=500, sigma=0.007, delta=0.06, cycles=12, chunk=4, transient=2),
    sweep=dict(sigma="0.002:0.008:4", delta="0.03,0.06", cycles=6, chunk=2, transient=2),
)


def report(summary: dict) -> list[str]:
    """The strain's change over the run and delta eps per cycle with its standard error."""
    strain = summary["cycles"]["strain"]
    done = summary["completed_cycles"]
    lines = [f"strain: {strain[0]:.5f} -> {strain[done]:.5f} over {done} cycles"]
    err = summary["summary"]["deps_err"]
    err_text = f"{err:.2g}" if np.isfinite(err) else "(one cycle: no error estimate)"
    lines.append(
        f"deps per cycle (after {summary['transient']} transient cycles) = "
        f"{summary['summary']['deps']:.5g} +- {err_text}"
    )
    return lines


def frame(attrs: dict, data: dict, cycle: int | None = None):
    """One configuration in the Lees-Edwards box [[l_x, shift], [0, l_y]] (the square box
    at a cycle's end): (positions (N, 2) wrapped into it, radii (N,), box (2, 2))."""
    lx, ly = (float(v) for v in data["packing/lengths"])
    if cycle is None:
        positions, shift = data["state/positions"], float(data["state/shift"])
    else:
        positions, shift = data["cycles/positions"][cycle], float(data["cycles/shift"][cycle])
    box = np.array([[lx, shift], [0.0, ly]])
    wrapped = np.asarray(boxes.fractional(jnp.asarray(positions), jnp.asarray(box)))
    return wrapped @ box.T, np.asarray(data["packing/radii"]), box


def figure(runs: list, cycle: int | None = None, scale: float | None = None):
    """The figure of one homogeneous file: a run's (:func:`jaxcreep.plots.homogeneous_figure`,
    displacements drawn ``scale`` times, default 1) or a sweep's
    (:func:`jaxcreep.plots.sweep_figure`).

    Raises:
      ValueError: for several files.
    """
    from .. import plots

    (attrs, data), *rest = runs
    if "points" in attrs and not rest:
        return plots.sweep_figure(attrs, data)
    if rest or "points" in attrs:
        raise ValueError("plot takes one homogeneous file (a run or a sweep)")
    return plots.homogeneous_figure(attrs, data, cycle=cycle, scale=1.0 if scale is None else scale)
