"""Figures from result files."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402


def nonaffine_displacements(pos0, pos1, strain0, strain1, shift1, lengths):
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


def homogeneous_figure(attrs: dict, data: dict, cycle: int | None = None, scale: float = 1.0):
    """Strain against cycle and the non-affine displacement field of one cycle.

    Args:
      attrs, data: a homogeneous file read by :func:`jaxcreep.io.read`.
      cycle: which cycle's displacement field (1-based; default the last done).
      scale: arrow length multiplier.

    Returns:
      A matplotlib Figure.
    """
    done = int(attrs["completed_cycles"])
    strain = data["cycles/strain"][: done + 1]
    lx, ly, _ = data["state/box"]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4.8))
    ax0.plot(np.arange(done + 1), strain, "o-", ms=3)
    ax0.set_xlabel("cycle")
    ax0.set_ylabel(r"strain $\varepsilon = \delta / l_y$")
    ax0.set_title(
        rf"N={attrs['n']}, $\sigma$={attrs['sigma']}, $\Delta$={attrs['delta']}: "
        rf"$\langle\delta\varepsilon\rangle$={np.mean(np.diff(strain)) if done else np.nan:.4g}"
    )
    ax0.grid(alpha=0.3)
    c = done if cycle is None else int(cycle)
    if done >= 1 and 1 <= c <= done:
        p0, p1 = data["cycles/positions"][c - 1].copy(), data["cycles/positions"][c]
        shift1 = data["cycles/shift"][c]
        d = nonaffine_displacements(p0, p1, strain[c - 1], strain[c], shift1, (lx, ly)) * scale
        p0[:, 0] %= lx
        seg = np.stack([p0, p0 + d], axis=1)
        mag = np.linalg.norm(d, axis=1)
        lc = LineCollection(seg, array=mag, cmap="viridis", linewidths=1.2)
        ax1.add_collection(lc)
        ax1.scatter(p0[:, 0], p0[:, 1], s=2, c="0.6")
        fig.colorbar(lc, ax=ax1, label="|non-affine displacement|")
        ax1.set_title(
            f"non-affine displacements, cycle {c}" + (f" (x{scale:g})" if scale != 1 else "")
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
