"""HDF5 files: atomic checkpoints, our own file format, parameter compatibility.

Every write goes to ``FILE.tmp`` and is moved over ``FILE`` with
``os.replace`` (atomic on POSIX), so a run killed at any moment leaves either
the previous checkpoint or the new one, never a torn file.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import h5py
import numpy as np

from ._version import __version__

#: Root attribute marking a file as written by jaxcreep.
MARKER = "jaxcreep_version"


def write_atomic(path, attrs: dict, datasets: dict) -> None:
    """Write a whole file atomically.

    Args:
      path: destination.
      attrs: root attributes (str, int, float or bool values).
      datasets: ``{"group/name": array}``.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with h5py.File(tmp, "w") as f:
        f.attrs[MARKER] = __version__
        for k, v in attrs.items():
            f.attrs[k] = v
        for name, value in datasets.items():
            f.create_dataset(name, data=np.asarray(value))
        f.flush()
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def read(path) -> tuple[dict, dict]:
    """Read every root attribute and dataset of one of our files.

    Raises:
      ValueError: if the file is not HDF5 or was not written by jaxcreep.
    """
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise ValueError(f"file {str(path)!r} is not an HDF5 file written by jaxcreep ({e})") from e
    with f:
        if MARKER not in f.attrs:
            raise ValueError(
                f"file {str(path)!r} was not written by jaxcreep (no {MARKER!r} attribute)"
            )
        attrs = {k: _plain(v) for k, v in f.attrs.items()}
        data = {}
        f.visititems(
            lambda name, obj: (
                data.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None
            )
        )
    return attrs, data


def _plain(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _same(a, b) -> bool:
    """Exact equality of two attribute values; floats compare exactly, NaN equals NaN."""
    if isinstance(a, float) or isinstance(b, float):
        try:
            a, b = float(a), float(b)
        except (TypeError, ValueError):
            return False
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def check_compatible(path, run_attrs: dict) -> dict:
    """Check that an existing file holds a run of the same scene, kind and parameters.

    Args:
      path: existing file.
      run_attrs: the attributes of the run asked for (``scene`` and ``kind`` first).

    Returns:
      The file's attributes.

    Raises:
      ValueError: naming every parameter that differs (the file is never
        overwritten).
    """
    attrs, _ = read(path)
    for key in ("scene", "kind"):
        if attrs.get(key) != run_attrs[key]:
            raise ValueError(
                f"{str(path)!r} holds a {attrs.get('scene')!r} {attrs.get('kind')!r}, not a "
                f"{run_attrs['scene']!r} {run_attrs['kind']!r}; choose another --out"
            )
    diff = [
        f"{k}: file has {attrs.get(k)!r}, asked {v!r}"
        for k, v in run_attrs.items()
        if k not in attrs or not _same(attrs[k], v)
    ]
    if diff:
        raise ValueError(
            f"{str(path)!r} holds a run with other parameters ({'; '.join(diff)}); "
            "it is not overwritten: choose another --out or the same parameters to resume"
        )
    return attrs


def resume(path, run_attrs: dict):
    """(file attributes, datasets) of a compatible existing file to resume, or None.

    Raises:
      ValueError: an incompatible file (:func:`check_compatible`).
      SimulationError: the file records a failure (a failed run is not resumed).
    """
    from .status import SimulationError

    path = Path(path)
    if not path.exists():
        return None
    check_compatible(path, run_attrs)
    attrs, data = read(path)
    if attrs.get("failure"):
        raise SimulationError(int(attrs["failure_status"]), attrs["failure"])
    return attrs, data
