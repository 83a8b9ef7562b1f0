"""Figures from result files."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def nonaffine_displacements(
    pos0: np.ndarray,
    pos1: np.ndarray,
    strain0: float,
    strain1: float,
    shift1: float,
    lengths: tuple[float, float],
) -> np.ndarray:
    """Non-affine displacement of each disk over one cycle (box square at both ends).

    The affine part of the Lees-Edwards strain change is ``x -> x + d_eps y``;
    what is left, taken as the minimum image in the final lattice, is the
    non-affine displacement.

    Args:
      pos0, pos1: Cartesian positions at the two cycle boundaries, shape (N, 2).
      strain0, strain1: unwrapped strains at those boundaries.
      shift1: the (remapped) Lees-Edwards shift of the final box.
      lengths: (l_x, l_y).

    Returns:
      Displacements, shape (N, 2).
    """
    lx, ly = lengths
    d = pos1 - pos0
    d[:, 0] -= (strain1 - strain0) * pos0[:, 1]
    # Minimum image in the final lattice, spanned by (l_x, 0) and (shift1, l_y).
    ky = np.round(d[:, 1] / ly)
    d[:, 1] -= ky * ly
    d[:, 0] -= ky * shift1
    d[:, 0] -= np.round(d[:, 0] / lx) * lx
    return d


def checked_cycle(attrs: dict, cycle: int | None) -> int:
    """The 1-based cycle to draw: ``cycle``, or the last completed one by default.

    Raises:
      ValueError: for a cycle outside 1 .. completed cycles (naming the range).
    """
    done = int(attrs["completed_cycles"])
    if cycle is None:
        return done
    if not 1 <= int(cycle) <= done:
        raise ValueError(
            f"cycle must be an integer in [1, {done}] (the completed cycles); got {cycle}"
        )
    return int(cycle)


def moving_cycle(attrs: dict, data: dict) -> int:
    """The cycle a run's figure draws by default: of the cycles after the transient (all
    of them if none is), the one whose strain grew most (1-based; 0 with none done)."""
    done = int(attrs["completed_cycles"])
    if done == 0:
        return 0
    transient = int(attrs.get("transient", 0))
    first = transient if transient < done else 0
    grew = np.diff(np.asarray(data["cycles/strain"][: done + 1]))[first:]
    return first + 1 + int(np.argmax(grew))


def homogeneous_figure(
    attrs: dict, data: dict, cycle: int | None = None, scale: float = 1.0
) -> Figure:
    """Strain against cycle and the non-affine displacement field of one cycle.

    Args:
      attrs, data: a homogeneous file read by :func:`jaxcreep.io.read`.
      cycle: which cycle's displacement field (1-based; default :func:`moving_cycle`, the
        measured cycle with the largest strain increase: one with motion to show).
      scale: arrow length multiplier.

    Returns:
      A matplotlib Figure; its title gives the run's creep rate as the command line prints
      it (the file's ``summary/deps``, after the transient cycles).
    """
    done = int(attrs["completed_cycles"])
    strain = data["cycles/strain"][: done + 1]
    lx, ly = data["packing/lengths"]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.8))
    ax0.plot(np.arange(done + 1), strain, "o-", ms=3)
    ax0.set_xlabel("cycle")
    ax0.set_ylabel(r"strain $\varepsilon = \delta / l_y$")
    deps = float(np.asarray(data["summary/deps"])) if "summary/deps" in data else np.nan
    ax0.set_title(
        rf"N={attrs['n']}, $\sigma$={attrs['sigma']}, $\Delta$={attrs['delta']}: "
        rf"$\delta\varepsilon$ = {deps:.5g} per cycle (after {attrs.get('transient', 0)})",
        fontsize=10,
    )
    ax0.grid(alpha=0.3)
    c = checked_cycle(attrs, cycle) if cycle is not None else moving_cycle(attrs, data)
    if c >= 1:
        p0, p1 = data["cycles/positions"][c - 1].copy(), data["cycles/positions"][c]
        shift1 = data["cycles/shift"][c]
        d = nonaffine_displacements(p0, p1, strain[c - 1], strain[c], shift1, (lx, ly))
        p0[:, 0] %= lx
        seg = np.stack([p0, p0 + scale * d], axis=1)
        mag = np.linalg.norm(d, axis=1)
        lc = LineCollection(list(seg), array=mag, cmap="viridis", linewidths=1.2)
        ax1.add_collection(lc)
        ax1.scatter(p0[:, 0], p0[:, 1], s=2, c="0.6")
        fig.colorbar(lc, ax=ax1, label="|non-affine displacement|")
        which = "" if cycle is not None else " (its largest strain increase)"
        ax1.set_title(
            f"non-affine displacements, cycle {c}{which}"
            + (f" (x{scale:g})" if scale != 1 else ""),
            fontsize=10,
        )
    else:
        ax1.set_title("no completed cycle yet")
    ax1.set_xlim(0, lx)
    ax1.set_ylim(0, ly)
    ax1.set_aspect("equal")
    ax1.set_xlabel("x")
    ax1.set_ylabel("y")
    fig.tight_layout()
    return fig


def _disks(ax, xy, radii, frozen, lx, title):
    from matplotlib.collections import EllipseCollection

    x = np.mod(xy[:, 0], lx)
    colors = np.where(frozen, "0.55", "tab:orange")
    for shift in (-lx, 0.0, lx):  # periodic copies at the edges
        ec = EllipseCollection(
            2 * radii,
            2 * radii,
            0,
            units="xy",
            offsets=np.c_[x + shift, xy[:, 1]],
            offset_transform=ax.transData,
            facecolors=colors,
            edgecolors="k",
            linewidths=0.2,
            alpha=0.8,
        )
        ax.add_collection(ec)
    ax.set_xlim(0, lx)
    ax.set_ylim(0, xy[:, 1].max() + 4)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)


def layered_breathing(
    axes: Sequence[Axes] | np.ndarray,
    attrs: dict,
    data: dict,
    cycle: int | None = None,
    scale: float = 10.0,
) -> None:
    """The packing at a cycle's start, at maximum expansion and after contraction.

    The one-cycle displacements are drawn as segments (magnified by ``scale``)
    on the last panel; frozen disks are grey.

    Args:
      axes: three matplotlib Axes.
      attrs, data: a layered file read by :func:`jaxcreep.io.read`.
      cycle: 1-based cycle (default: the last completed).
      scale: segment magnification.
    """
    from .schedules import depth_profile

    c = checked_cycle(attrs, cycle)
    lx = float(data["packing/lengths"][0])
    radii, frozen = data["packing/radii"], data["packing/frozen"]
    x, y = data["cycles/x"], data["cycles/y"]
    start = np.c_[x[c - 1], y[c - 1]]
    expanded = np.c_[data["cycles/x_max"][c], data["cycles/y_max"][c]]
    end = np.c_[x[c], y[c]]
    delta_i = np.where(
        frozen,
        0.0,
        np.asarray(
            depth_profile(y[c - 1], attrs["delta0"], attrs["y0"], data["cycles/surface"][c])
        ),
    )
    _disks(axes[0], start, radii, frozen, lx, f"cycle {c}: start")
    _disks(axes[1], expanded, radii * (1 + delta_i), frozen, lx, "maximum expansion")
    _disks(axes[2], end, radii, frozen, lx, f"after contraction (displacements x{scale:g})")
    d = (end - start) * scale
    p0 = np.c_[np.mod(start[:, 0], lx), start[:, 1]]
    segments = LineCollection(list(np.stack([p0, p0 + d], axis=1)), colors="navy", lw=1.0)
    segments.set_clip_on(True)  # drawn inside the panel only
    axes[2].add_collection(segments)
    for ax in axes:
        _levels(ax, attrs)
        ax.set_xlabel("x")
    axes[0].set_ylabel("height y")


def _levels(ax, attrs) -> None:
    """The heights y_0 (dashed) and y_b (dotted, the frozen buffer's top) across ``ax``."""
    ax.axhline(attrs["y0"], color="tab:blue", lw=0.8, ls="--", label=r"$y_0$")
    ax.axhline(attrs["yb"], color="0.3", lw=0.8, ls=":", label=r"frozen buffer top $y_b$")


def _profiles(attrs, data):
    """(label, y, du, du_err, delta) of every point of a layered run or sweep file."""
    if "summary/du" not in data:
        return []
    y = data["summary/y"]
    du, err, delta = (np.atleast_2d(data[f"summary/{k}"]) for k in ("du", "du_err", "delta"))
    if "points" in attrs:
        values = [
            {k: data[f"points/{k}"][i] for k in ("gx", "y0", "delta0", "seed")}
            for i in range(du.shape[0])
        ]
    else:
        values = [dict(attrs)]
    out = []
    for i, v in enumerate(values):
        label = f"gx={v['gx']:g}, y0={v['y0']:g}, D0={v['delta0']:g}, seed {int(v['seed'])}"
        keep = np.isfinite(du[i])
        out.append((label, y[keep], du[i][keep], err[i][keep], delta[i][keep]))
    return out


def layered_profiles(axes: Sequence[Axes] | np.ndarray, runs: Sequence[tuple[dict, dict]]) -> None:
    """Creep profiles, the breathing profile, and the local-rheology plot of several runs.

    Args:
      axes: three Axes: du(y) with error bars; Delta(y); d(du)/dy against local Delta.
      runs: list of (attrs, data) of layered run or sweep files (every point drawn).
    """
    for attrs, data in runs:
        for label, y, du, err, delta in _profiles(attrs, data):
            (line,) = axes[0].plot(du, y, "o-", ms=3, label=label)
            axes[0].errorbar(du, y, xerr=err, fmt="none", ecolor=line.get_color(), alpha=0.6)
            axes[1].plot(delta, y, "-", color=line.get_color())
            if len(y) > 2:
                axes[2].plot(delta, np.gradient(du, y), "o", ms=3, color=line.get_color())
    axes[0].set_xlabel(r"$\delta u$ per cycle")
    axes[0].set_ylabel("height y")
    axes[0].axvline(0, color="0.5", lw=0.5)
    axes[0].legend(fontsize=7)
    axes[1].set_xlabel(r"breathing amplitude $\Delta(y)$")
    axes[1].set_ylabel("height y")
    axes[2].set_xlabel(r"local $\Delta$")
    axes[2].set_ylabel(r"$d(\delta u)/dy$")
    for ax in axes:
        ax.grid(alpha=0.3)


def layered_figure(
    runs: Sequence[tuple[dict, dict]], cycle: int | None = None, scale: float = 10.0
) -> Figure:
    """Breathing of the first run (top row) and the profiles of every run and sweep point
    overlaid (bottom row); a sweep alone draws the profiles only."""
    attrs, data = runs[0]
    breathing = "points" not in attrs and int(attrs["completed_cycles"]) >= 1
    fig, axes = plt.subplots(2 if breathing else 1, 3, figsize=(13, 9 if breathing else 4.5))
    axes = np.atleast_2d(axes)
    if breathing:
        layered_breathing(axes[0], attrs, data, cycle, scale)
    layered_profiles(axes[-1], runs)
    if "yb" in attrs and "y0" in attrs:  # a run: its levels, named by the Delta(y) panel
        _levels(axes[-1][1], attrs)
        axes[-1][1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig


def sweep_points(attrs: dict, data: dict) -> dict[float, tuple[np.ndarray, ...]]:
    """Creep rate per (Delta, sigma) of a sweep file, averaged over seeds.

    The error bar is the standard error over seeds when there are several,
    otherwise the point's standard error over cycles. A (Delta, sigma) with
    any seed flowing or failed is reported as not arrested.

    Returns:
      ``{delta: (sigma, mean, err, arrested)}``, arrays sorted by sigma.
    """
    sig, dl = data["points/sigma"], data["points/delta"]
    deps, err = data["summary/deps"], data["summary/deps_err"]
    status = data["points/status"]
    out = {}
    for d in np.unique(dl):
        rows = []
        for s in np.unique(sig[dl == d]):
            m = (dl == d) & (sig == s)
            ok = bool(np.all(status[m] == 0))
            vals = deps[m]
            if not ok:
                rows.append((s, np.nan, np.nan, False))
            elif vals.size > 1:
                rows.append((s, vals.mean(), vals.std(ddof=1) / np.sqrt(vals.size), True))
            else:
                rows.append((s, vals[0], err[m][0], True))
        out[float(d)] = tuple(np.array(c) for c in zip(*rows, strict=True))
    return out


def sweep_figure(attrs: dict, data: dict) -> Figure:
    """The creep-rate figure: mean strain increase per cycle against sigma, one curve per Delta.

    Error bars as in :func:`sweep_points`; points that flowed (or failed) are
    drawn as open triangles at the top; the dashed line is the mean sigma_c
    of the seeds when the sweep measured it. Left: linear axes; right: log y.

    Returns:
      A matplotlib Figure.
    """
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    table = sweep_points(attrs, data)
    top = max([np.nanmax(m) for _, m, _, _ in table.values() if np.any(np.isfinite(m))] + [1e-3])
    floor = 1e-4 * top  # below this on the log panel: no creep (a periodic state)
    for d, (s, m, e, ok) in table.items():
        (line,) = axes[0].plot(s[ok], m[ok], "o-", ms=4, label=rf"$\Delta$={d:g}")
        color = line.get_color()
        axes[0].errorbar(s[ok], m[ok], yerr=e[ok], fmt="none", ecolor=color)
        pos = ok & (m > floor)
        axes[1].plot(s[pos], m[pos], "o-", ms=4, color=color)
        axes[1].errorbar(
            s[pos], m[pos], yerr=np.minimum(e[pos], 0.999 * m[pos]), fmt="none", ecolor=color
        )
        for ax, y in ((axes[0], 1.1 * top), (axes[1], 1.5 * top)):
            if np.any(~ok):
                ax.plot(s[~ok], np.full((~ok).sum(), y), "^", mfc="none", color=color)
    if "seeds/sigma_c" in data:
        sc = np.asarray(data["seeds/sigma_c"])
        for ax in axes:
            ax.axvline(
                sc.mean(),
                color="k",
                ls="--",
                lw=1,
                label=rf"$\sigma_c$={sc.mean():.4g}" + (f" (K={sc.size})" if sc.size > 1 else ""),
            )
    axes[1].set_yscale("log")
    axes[1].set_ylim(floor, 3 * top)
    axes[1].set_title(rf"log scale; $\delta\varepsilon$ < {floor:.1g} not shown", fontsize=9)
    for ax in axes:
        ax.set_xlabel(r"$\sigma$")
        ax.set_ylabel(r"$\delta\varepsilon$ per cycle")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(
        f"N={attrs['n']}, {attrs['cycles']} cycles (first {attrs['transient']} left out), "
        f"{len(np.unique(data['points/seed']))} seed(s); triangles: flowing",
        fontsize=9,
    )
    fig.tight_layout()
    return fig
