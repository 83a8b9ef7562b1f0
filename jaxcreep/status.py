"""Failure reasons carried as a bitmask through compiled loops.

Compiled code never raises: every relaxation ORs its failure reasons into an
``int32`` status, which travels in the scan carry, is returned per element
under ``vmap``, and is turned into a message (or an exception) on the host by
:func:`describe` and :func:`check`.
"""

from __future__ import annotations

import enum

import numpy as np


class Status(enum.IntFlag):
    """Bit flags of a relaxation or cycle outcome; ``OK`` (0) means converged."""

    OK = 0
    NOT_CONVERGED = 1 << 0
    FLOWING = 1 << 1
    NAN = 1 << 2
    NEIGHBOR_OVERFLOW = 1 << 3
    CELL_SIZE_TOO_SMALL = 1 << 4
    ESCAPED = 1 << 5
    UNSTABLE = 1 << 6


_ADVICE = {
    Status.NOT_CONVERGED: (
        "a relaxation hit max_steps before reaching its tolerances "
        "(max|F| < force_tol, and |sigma_m - sigma| < stress_tol where a stress is held); "
        "raise max_steps or loosen the tolerances"
    ),
    Status.FLOWING: (
        "the system flowed in one relaxation: it moved farther than its flow limit "
        "(flow_strain, flow_distance), loaded at or above its yield stress or rest angle, "
        "or a packing below jamming"
    ),
    Status.NAN: "a NaN or Inf appeared in positions, forces or shift",
    Status.NEIGHBOR_OVERFLOW: (
        "the neighbor list overflowed its capacity (reallocate and rerun the chunk)"
    ),
    Status.CELL_SIZE_TOO_SMALL: ("the box deformed beyond what the cell list was allocated for"),
    Status.ESCAPED: "a particle left the simulation box in y (through the wall or above the top)",
    Status.UNSTABLE: (
        "the explicit-Euler iteration of the overdamped solver oscillated with growing "
        "amplitude (dt above 2/lambda_max somewhere in the cycle); lower dt"
    ),
}

#: The ``status_codes`` attribute of every result file: "1=NOT_CONVERGED; 2=FLOWING; ...".
STATUS_CODES = "; ".join(f"{int(s)}={s.name}" for s in Status if s)

#: Flags that the host recovers from by reallocating the neighbor list.
RECOVERABLE = Status.NEIGHBOR_OVERFLOW | Status.CELL_SIZE_TOO_SMALL


class SimulationError(RuntimeError):
    """A numerical failure detected inside a compiled protocol."""

    def __init__(self, code: int, where: str = ""):
        self.code = Status(int(code))
        super().__init__(f"{where}{': ' if where else ''}{describe(code)}")


def describe(code: int) -> str:
    """Human-readable reasons of a status bitmask.

    Args:
      code: integer bitmask of :class:`Status` flags.

    Returns:
      ``"converged"`` for 0, else the reasons joined by ``"; "``.
    """
    code = Status(int(code))
    if code == Status.OK:
        return "converged"
    return "; ".join(
        f"{str(flag.name).lower()} ({msg})" for flag, msg in _ADVICE.items() if flag & code
    )


def first_failure(codes) -> int | None:
    """Index of the first nonzero entry of an array of status codes, or None."""
    codes = np.asarray(codes)
    bad = np.flatnonzero(codes != 0)
    return int(bad[0]) if bad.size else None


def check(code: int, where: str = "") -> None:
    """Raise :class:`SimulationError` unless ``code`` is ``Status.OK``."""
    if int(code) != 0:
        raise SimulationError(code, where)
