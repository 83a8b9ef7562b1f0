"""HDF5 files: atomic checkpoints, our own file format, locks, compatibility on resume.

Every write goes to ``FILE.tmp.<pid>``, is flushed and fsynced, and is moved
over ``FILE`` with ``os.replace`` (atomic on POSIX), after which the directory
is fsynced: a run killed at any moment, or a write that fails, leaves the
previous checkpoint or the new one, never a torn file. A run holds an
exclusive lock on ``FILE.lock`` for its whole length (:func:`exclusive`), so a
second run on the same file is refused instead of overwriting the first
one's checkpoints. Every problem with a file is reported as what it is
(missing, unreadable, locked, damaged, not ours, another file format) with
what to do.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import math
import os
import warnings
from collections.abc import Collection, Iterable, Iterator
from pathlib import Path

import h5py
import numpy as np

from ._version import __version__

#: Root attribute marking a file as written by jaxcreep (its value: the package version).
MARKER = "jaxcreep_version"
#: Root attribute with the version of the file layout; a file of another layout is refused.
FORMAT_KEY = "jaxcreep_format"
#: The file layout this package writes and reads (2: jaxcreep 0.2, the scene interface).
FORMAT = 2


class FileProblem(ValueError):
    """A file that cannot be used as asked: missing, unreadable, locked, damaged, not written
    by jaxcreep, or of another file format. The message says which, and what to do."""


class WriteFailed(RuntimeError):
    """A checkpoint could not be written (disk full, permissions, ...); the last good
    checkpoint on disk is intact."""


def write_atomic(path: str | os.PathLike[str], attrs: dict, datasets: dict) -> None:
    """Write a whole file atomically.

    Args:
      path: destination.
      attrs: root attributes (str, int, float or bool values).
      datasets: ``{"group/name": array}``.

    Raises:
      OSError: if the write fails; the destination is then untouched and the
        temporary file removed.
    """
    path = Path(path)
    tmp = path.with_name(f"{path.name}.tmp.{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs[MARKER] = __version__
            f.attrs[FORMAT_KEY] = FORMAT
            for k, v in attrs.items():
                f.attrs[k] = v
            for name, value in datasets.items():
                f.create_dataset(name, data=np.asarray(value))
            f.flush()
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    # The rename is durable only once the directory is on disk too.
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fields_datasets(group: str, fields) -> dict:
    """``{"group/<field>": array}`` of a NamedTuple's fields (the layout of ``state/`` and
    ``packing/`` in our files)."""
    return {f"{group}/{k}": np.asarray(v) for k, v in fields._asdict().items()}


def fields_names(group: str, cls) -> list:
    """The datasets ``group/<field>`` that hold a NamedTuple class ``cls``."""
    return [f"{group}/{k}" for k in cls._fields]


def fields_read(group: str, cls, data: dict, convert=np.asarray):
    """The NamedTuple ``cls`` rebuilt from the ``group/<field>`` datasets of ``data`` (as
    :func:`read` returns them), each through ``convert``.

    Raises:
      KeyError: a field's dataset is missing.
    """
    return cls(*(convert(data[name]) for name in fields_names(group, cls)))


def _opened(path: Path) -> h5py.File:
    """The open h5py file, or a FileProblem that says why it cannot be opened."""
    if not path.exists():
        raise FileProblem(f"{str(path)!r} does not exist")
    try:
        return h5py.File(path, "r")
    except PermissionError as e:
        raise FileProblem(
            f"{str(path)!r} cannot be read ({e.strerror}): check its permissions"
        ) from e
    except OSError as e:
        text = str(e)
        if "signature" in text:
            raise FileProblem(
                f"{str(path)!r} is not an HDF5 file written by jaxcreep ({text}); choose another "
                "file or --out"
            ) from e
        if "unable to lock" in text.lower() or "file locking" in text.lower():
            raise FileProblem(
                f"{str(path)!r} is locked by another process that has it open ({text}); wait for "
                "it to finish"
            ) from e
        raise FileProblem(
            f"{str(path)!r} is damaged ({text}): an HDF5 file that cannot be read, truncated or "
            "corrupt; delete it to start again, or restore it from a copy"
        ) from e


def read(path: str | os.PathLike[str]) -> tuple[dict, dict]:
    """Read every root attribute and dataset of one of our files.

    Raises:
      FileProblem: the file is missing, unreadable, locked, damaged, not written by
        jaxcreep, or of another file format (the message says which).
    """
    path = Path(path)
    with _opened(path) as f:
        if MARKER not in f.attrs:
            raise FileProblem(
                f"{str(path)!r} was not written by jaxcreep (no {MARKER!r} attribute)"
            )
        fmt = f.attrs.get(FORMAT_KEY, 1)
        if int(fmt) != FORMAT:
            raise FileProblem(
                f"{str(path)!r} was written by jaxcreep {_plain(f.attrs[MARKER])} in file format "
                f"{int(fmt)}; this jaxcreep {__version__} reads format {FORMAT} "
                "(docs/file-format.md): read it with that version, or start a new file"
            )
        try:
            attrs = {k: _plain(v) for k, v in f.attrs.items()}
            data: dict = {}
            f.visititems(
                lambda name, obj: (
                    data.__setitem__(name, obj[()]) if isinstance(obj, h5py.Dataset) else None
                )
            )
        except (OSError, KeyError, RuntimeError) as e:
            raise FileProblem(
                f"{str(path)!r} is damaged: its contents cannot be read ({e}); delete it to "
                "start again"
            ) from e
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


#: Attributes that files gained after some were written, with the value a file without one
#: was made with, so that such a file still resumes: the layered scene's weight convention
#: (pi R_i^2 before it could be chosen), the homogeneous descent's start, step and solver and
#: the from-above preparation.
IMPLIED = {
    "weight": "pi_r2",
    "critical_step": 0.0005,
    "from_above": False,
    "critical_solver": "fire",
    "critical_start": 0.02,
}


def check_compatible(
    path: str | os.PathLike[str], run_attrs: dict, ignore: Collection[str] = ()
) -> dict:
    """Check that an existing file holds a run of the same scene, kind and parameters.

    Args:
      path: existing file.
      run_attrs: the attributes of the run asked for (``scene`` and ``kind`` first).
      ignore: attribute names not compared (the caller checks them).

    Returns:
      The file's attributes.

    Raises:
      ValueError: naming every parameter that differs (the file is never
        overwritten).
      FileProblem: for a file that cannot be read (:func:`read`).
    """
    attrs, _ = read(path)
    for key in ("scene", "kind"):
        if attrs.get(key) != run_attrs[key]:
            raise ValueError(
                f"{str(path)!r} holds a {attrs.get('scene')!r} {attrs.get('kind')!r}, not a "
                f"{run_attrs['scene']!r} {run_attrs['kind']!r}; choose another --out"
            )
    attrs = {**{k: v for k, v in IMPLIED.items() if k in run_attrs}, **attrs}
    diff = [
        f"{k}: file has {attrs.get(k)!r}, asked {v!r}"
        for k, v in run_attrs.items()
        if k not in ignore and (k not in attrs or not _same(attrs[k], v))
    ]
    if diff:
        raise ValueError(
            f"{str(path)!r} holds a run with other parameters ({'; '.join(diff)}); "
            "it is not overwritten: choose another --out or the same parameters to resume"
        )
    return attrs


def resume(
    path: str | os.PathLike[str],
    run_attrs: dict,
    required: Iterable[str] = (),
    ignore: Collection[str] = (),
) -> tuple[dict, dict] | None:
    """(file attributes, datasets) of a compatible existing file to resume, or None.

    Args:
      path: the run's file.
      run_attrs: the attributes of the run asked for.
      required: datasets a resume needs; a file without one of them is damaged.
      ignore: attribute names not compared (the caller checks them).

    Raises:
      ValueError: an incompatible file (:func:`check_compatible`).
      FileProblem: a file that cannot be read or lacks a required dataset.
      SimulationError: the file records a failure (a failed run is not resumed).
    """
    from .status import SimulationError

    path = Path(path)
    if not path.exists():
        return None
    check_compatible(path, run_attrs, ignore)
    attrs, data = read(path)
    missing = [k for k in required if k not in data]
    if missing or "completed_cycles" not in attrs:
        what = ", ".join(missing) or "the completed_cycles attribute"
        raise FileProblem(f"{str(path)!r} is damaged: it lacks {what}; delete it to start again")
    if attrs.get("failure"):
        raise SimulationError(int(attrs["failure_status"]), attrs["failure"])
    return attrs, data


@contextlib.contextmanager
def exclusive(path: str | os.PathLike[str], enabled: bool = True) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` (its ``.lock`` beside it) while the block runs.

    Leftover temporary files of an interrupted write (``path.tmp.*``) are removed
    once the lock is held, with a warning: the checkpoint itself is intact.

    Args:
      path: the file a run writes.
      enabled: False does nothing (a process that does not write).

    Raises:
      FileProblem: if another process holds the lock.
    """
    if not enabled:
        yield
        return
    path = Path(path)
    lock = path.with_name(path.name + ".lock")
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as e:
        raise FileProblem(
            f"cannot create {str(lock)!r} to lock {str(path)!r} ({e.strerror}): check that its "
            "folder exists and is writable"
        ) from e
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        holder = os.read(fd, 64).decode(errors="replace").strip() or "another process"
        os.close(fd)
        if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            raise FileProblem(
                f"{str(path)!r} is being written by another run (process {holder} holds "
                f"{lock.name}); wait for it to finish or choose another --out"
            ) from e
        raise
    os.ftruncate(fd, 0)
    os.write(fd, str(os.getpid()).encode())
    for tmp in path.parent.glob(path.name + ".tmp*"):
        warnings.warn(
            f"jaxcreep: removed {tmp.name}, left by an interrupted write; the checkpoint "
            f"{path.name} is intact",
            stacklevel=3,
        )
        tmp.unlink()
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            lock.unlink()
        os.close(fd)
