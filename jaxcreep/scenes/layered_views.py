"""What the command line and the figures show of the layered scene
(:attr:`jaxcreep.scene.Scene.views`; :data:`jaxcreep.scene.VIEWS` lists the entries)."""

from __future__ import annotations

import numpy as np

from ..scene import HELP_SHARED

SUMMARY = (
    "one run of the layered scene: a slope of N disks on a wall under gravity (g_x, g_y), "
    "breathing near its surface (Delta0 above y0); prints the creep profile and the "
    "surface advance per cycle"
)

FLOW_HINT = (
    "g_x / g_y is at or above this slope's rest angle; `jaxcreep rest-angle --n {n} --seed "
    "{seed}` (with the same --lx and --gy) measures the largest stable g_x / g_y"
)

HELP: dict[str, str] = dict(
    HELP_SHARED,
    gx="downslope gravity g_x (disk i weighs m_i (g_x, -g_y), m_i set by --weight)",
    gy="vertical gravity g_y (the command line's default is not the paper's 0.01: with "
    "--weight pi_r2 this model's rest angle at 0.01 is g_x/g_y = 0.017, below every g_x "
    "of the paper's figures, and at 0.003 it is 0.093, the paper's 0.09 (N = 2000, "
    "l_x = 125; docs/reproduction.md); --weight r2 runs the paper's 0.01 literally)",
    delta0="breathing amplitude at the free surface",
    y0="height below which the breathing amplitude is 0",
    flow_distance="mean distance moved in one relaxation that counts as flowing",
    wall_stiffness="wall energy k_w V0 (R_i - y_i)^2, k_w",
    tilt_step="step of g_x / g_y while the slope is tilted to g_x",
    lx="width of the periodic strip",
    yb="height of the frozen buffer",
    bin_width="height bins of the creep profile",
    max_delta="largest delta0 the neighbor cutoff is sized for",
    surface_bins="x bins for measuring the surface height",
    weight="mass m_i of disk i, which weighs m_i (g_x, -g_y): pi_r2: pi R_i^2, as the "
    "paper's text writes it; r2: R_i^2, what the paper's layered numbers imply (its rest "
    "angle 0.09 at g_y = 0.01 is this model's at 0.01/pi with pi_r2)",
)

# g_y = 0.003, where this model's rest angle is the paper's 0.09 (see HELP["gy"]), at the
# paper's ratios g_x/g_y = 0.04 ... 0.08 (the run: 0.06), well below it.
CLI_DEFAULTS: dict[str, dict] = dict(
    run=dict(n=500, gy=0.003, gx=0.00018, delta0=0.1, cycles=10, chunk=2, transient=2),
    sweep=dict(gx="0.00012,0.00018", delta0="0.1,0.15", y0="45", cycles=6, chunk=2, transient=2),
)


def report(summary: dict) -> list[str]:
    """The creep profile: height, delta u per cycle and its standard error, a line per bin."""
    profile = summary["summary"]
    if "du" not in profile:
        return ["no creep profile: no cycle after the transient"]
    lines = ["height   du/cycle   s.e."]
    for yi, d, e in zip(profile["y"], profile["du"], profile["du_err"], strict=True):
        lines.append(f"{yi:6.1f} {d:10.5f} {e:8.5f}")
    return lines


def frame(attrs: dict, data: dict, cycle: int | None = None):
    """One configuration in the fixed box diag(l_x, l_y), x wrapped into it: (positions
    (N, 2), radii (N,), box (2, 2))."""
    lx, ly = (float(v) for v in data["packing/lengths"])
    if cycle is None:
        r = np.asarray(data["state/positions"])
    else:
        r = np.stack([data["cycles/x"][cycle], data["cycles/y"][cycle]], axis=1)
    r = np.stack([np.mod(r[:, 0], lx), r[:, 1]], axis=1)
    return r, np.asarray(data["packing/radii"]), np.diag([lx, ly])


def figure(runs: list, cycle: int | None = None, scale: float | None = None):
    """The figure of one or more layered files (:func:`jaxcreep.plots.layered_figure`,
    displacements drawn ``scale`` times, default 10)."""
    from .. import plots

    return plots.layered_figure(runs, cycle=cycle, scale=10.0 if scale is None else scale)
