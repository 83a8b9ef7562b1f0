"""Configurations out to other tools: a LAMMPS data file, or extended XYZ (OVITO, ASE).

Both take one configuration of a single-run file (:meth:`jaxcreep.Scene.frame`): the disks'
positions in the box, their radii, and the box matrix ``[[l_x, xy], [0, l_y]]`` (the
Lees-Edwards shift is LAMMPS's ``xy`` tilt). Units are jaxcreep's (r_min = 1, V0 = 1).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

FORMATS = ("lammps-data", "extxyz")
#: File name endings that choose extended XYZ when no format is given (otherwise LAMMPS data).
XYZ_SUFFIXES = (".xyz", ".extxyz")


def lammps_data(
    path: str | os.PathLike[str],
    positions: np.ndarray,
    radii: np.ndarray,
    box: np.ndarray,
    title: str = "jaxcreep configuration",
) -> None:
    """A LAMMPS data file for ``atom_style sphere`` in 2D (``dimension 2``).

    One atom type; each disk its diameter 2 R_i and a density 1 / (pi R_i^2), so that every
    mass is 1 (jaxcreep's FIRE and overdamped dynamics give every disk unit mass and
    mobility). The box is triclinic with the tilt ``xy`` = ``box[0, 1]`` (LAMMPS requires
    |xy| <= l_x / 2: a remapped shift), z in [-0.5, 0.5].

    Args:
      path: the file to write.
      positions: (N, 2) Cartesian positions inside the box.
      radii: (N,).
      box: (2, 2) upper-triangular box matrix.
    """
    positions, radii, box = (np.asarray(a, np.float64) for a in (positions, radii, box))
    lx, xy, ly = (float(v) for v in (box[0, 0], box[0, 1], box[1, 1]))
    lines = [
        f"# {title}",
        "",
        f"{len(radii)} atoms",
        "1 atom types",
        "",
        f"0.0 {lx!r} xlo xhi",
        f"0.0 {ly!r} ylo yhi",
        "-0.5 0.5 zlo zhi",
        f"{xy!r} 0.0 0.0 xy xz yz",
        "",
        "Atoms # sphere",
        "",
    ]
    density = 1.0 / (np.pi * radii**2)
    for k, ((x, y), r, rho) in enumerate(
        zip(positions.tolist(), radii.tolist(), density.tolist(), strict=True), start=1
    ):
        lines.append(f"{k} 1 {2.0 * r!r} {rho!r} {x!r} {y!r} 0.0")
    Path(path).write_text("\n".join(lines) + "\n")


def extxyz(
    path: str | os.PathLike[str],
    positions: np.ndarray,
    radii: np.ndarray,
    box: np.ndarray,
    comment: str = "",
) -> None:
    """An extended XYZ file: ``Lattice`` from the box (its columns the lattice vectors),
    ``Properties=species:S:1:pos:R:3:radius:R:1``, periodic in x and y."""
    positions, radii, box = (np.asarray(a, np.float64) for a in (positions, radii, box))
    lattice = [box[0, 0], 0.0, 0.0, box[0, 1], box[1, 1], 0.0, 0.0, 0.0, 1.0]  # columns
    header = (
        f'Lattice="{" ".join(repr(float(v)) for v in lattice)}" '
        'Properties=species:S:1:pos:R:3:radius:R:1 pbc="T T F"' + (f" {comment}" if comment else "")
    )
    rows = [
        f"D {x!r} {y!r} 0.0 {r!r}"
        for (x, y), r in zip(positions.tolist(), radii.tolist(), strict=True)
    ]
    Path(path).write_text("\n".join([str(len(radii)), header, *rows]) + "\n")


def format_of(out: str | os.PathLike[str]) -> str:
    """The format an output path asks for: ``"extxyz"`` if its name ends in one of
    :data:`XYZ_SUFFIXES` (any case), ``"lammps-data"`` otherwise."""
    return "extxyz" if Path(out).suffix.lower() in XYZ_SUFFIXES else "lammps-data"


def export(
    source: str | os.PathLike[str],
    out: str | os.PathLike[str],
    fmt: str | None = None,
    cycle: int | None = None,
) -> None:
    """Write one configuration of the run file ``source`` to ``out`` in ``fmt``.

    Args:
      source: a single run's file.
      out: the file to write.
      fmt: one of :data:`FORMATS`; None: from the name of ``out`` (:func:`format_of`).
      cycle: the end of this cycle (0: after loading); None: the last checkpoint.

    Raises:
      ValueError: an unknown format, a sweep file, or a cycle out of range.
    """
    from . import _checks, io
    from .scene import views_of
    from .scenes import from_attrs

    fmt = format_of(out) if fmt is None else _checks.choice("format", fmt, FORMATS)
    attrs, data = io.read(source)
    if attrs.get("kind") == "sweep":
        raise ValueError("a sweep file holds no per-cycle configurations; export a single run")
    if cycle is not None:
        cycle = _checks.integer("cycle", cycle, lo=0, hi=int(attrs["completed_cycles"]))
    positions, radii, box = views_of(type(from_attrs(attrs))).frame(attrs, data, cycle)
    title = f"{attrs['scene']} run {Path(source).name}, " + (
        "last checkpoint" if cycle is None else f"end of cycle {cycle}"
    )
    if fmt == "lammps-data":
        lammps_data(out, positions, radii, box, title)
    else:
        extxyz(out, positions, radii, box, f'comment="{title}"')
