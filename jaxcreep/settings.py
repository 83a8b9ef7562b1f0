"""How a run or a sweep is carried out: one frozen settings object.

The physics of a run is its scene (static structure), its Params (traced
numbers) and its Setup (the preparation). Everything else, how many cycles,
how often to checkpoint, which solver and with which options, whether to
show progress, is a :class:`RunSettings`, given once and passed unchanged
from the command line or the Python API to :func:`jaxcreep.runner.execute`
(in the spirit of diffrax's ``saveat`` / ``stepsize_controller`` objects).
"""

from __future__ import annotations

import dataclasses

from . import _checks, overdamped, slow_shift

SOLVERS = ("fire", "overdamped", "slow-shift")

#: The solver options of :class:`RunSettings` (None: the solver's default).
SOLVER_OPTIONS = ("eta", "dt", "period", "hold", "shift_step", "hold_shift_step")


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """The settings of a run or sweep (not its physics).

    Attributes:
      cycles: breathing cycles to run, >= 1.
      chunk: cycles per compiled chunk, which is also the checkpoint interval, >= 1.
      transient: first cycles left out of the summary, in [0, cycles - 1].
      solver: ``"fire"`` (quasistatic increments relaxed by FIRE), ``"overdamped"`` (the
        paper's dynamics, explicit Euler) or ``"slow-shift"`` (quasistatic increments, the
        paper's shift feedback with the disks adiabatic; homogeneous scene only); None: the
        scene's ``default_solver``.
      eta, dt, period, hold, hold_shift_step: overdamped options
        (:func:`jaxcreep.overdamped.make_dynamics`); ``eta`` and ``period`` also the
        slow-shift solver's. None: the solver's default.
      shift_step: slow-shift option (:func:`jaxcreep.slow_shift.make_slow_shift`).
      progress: show a tqdm bar.
      allow_kernel_change: resume a file written with the other kernels (compiled or XLA).
      stop_repeats: a point whose state at the end of a whole chunk is its state at the
        chunk's start (:func:`jaxcreep.runner.repeated`: positions and shift within
        ``repeat_tol``, counts equal) repeats that chunk for ever: its later cycles are not
        integrated but their records copied from the repeating chunk; the file's
        ``points/repeat_cycle`` and ``points/repeat_period`` say from where (-1 and 0:
        never). False integrates every cycle.
      repeat_tol: largest change of a disk's position (r_min) over a chunk that counts as
        none, > 0 (the default, 1e-9, lies far above the round-off of a periodic state and
        far below any creep the package resolves: docs/finite-size.md).
      preparations: a folder of prepared packings (:mod:`jaxcreep.preparations`): each seed's
        preparation (with the homogeneous ``Setup.from_above``, its descent) is read from
        there where it holds the same inputs, and written there where not. None: every
        seed prepared anew.

    Raises:
      ValueError: (at construction) for cycles, chunk or transient out of range or an
        unknown solver name.
    """

    cycles: int = 10
    chunk: int = 5
    transient: int = 0
    solver: str | None = None
    eta: float | None = None
    dt: float | None = None
    period: float | None = None
    hold: float | None = None
    shift_step: float | None = None
    hold_shift_step: float | None = None
    progress: bool = True
    allow_kernel_change: bool = False
    stop_repeats: bool = True
    repeat_tol: float = 1e-9
    preparations: str | None = None

    def __post_init__(self):
        cycles = _checks.integer("cycles", self.cycles, lo=1)
        object.__setattr__(self, "cycles", cycles)
        object.__setattr__(self, "chunk", _checks.integer("chunk", self.chunk, lo=1))
        transient = _checks.integer("transient", self.transient, lo=0, hi=cycles - 1)
        object.__setattr__(self, "transient", transient)
        if self.solver is not None:
            _checks.choice("solver", self.solver, SOLVERS)
        object.__setattr__(self, "repeat_tol", _checks.positive("repeat_tol", self.repeat_tol))

    def solver_for(self, scene) -> str:
        """The solver's name in ``scene``: the one given or the scene's default."""
        return scene.default_solver if self.solver is None else self.solver

    def dynamics(self, scene):
        """The solver's settings in ``scene``: None for FIRE, a validated
        :class:`jaxcreep.overdamped.Dynamics` or :class:`jaxcreep.slow_shift.SlowShift`.

        Raises:
          ValueError: a solver the scene does not offer, or a bad option value.
        """
        options = {k: getattr(self, k) for k in SOLVER_OPTIONS}
        return dynamics_for(self.solver_for(scene), scene, **options)


def split(values: dict, settings: RunSettings | None = None) -> tuple[RunSettings, dict]:
    """``settings`` (default: :class:`RunSettings`'s defaults) with the entries of ``values``
    that name its fields, and the other entries (the scene's parameters).

    Raises:
      ValueError: for a field value out of range.
    """
    names = {f.name for f in dataclasses.fields(RunSettings)}
    given = {k: v for k, v in values.items() if k in names}
    settings = dataclasses.replace(settings or RunSettings(), **given)
    return settings, {k: v for k, v in values.items() if k not in names}


def solver_name(dynamics) -> str:
    """The ``--solver`` name of a solver's settings (None: quasistatic FIRE)."""
    if dynamics is None:
        return "fire"
    return "overdamped" if isinstance(dynamics, overdamped.Dynamics) else "slow-shift"


def dynamics_for(
    solver: str,
    scene,
    eta: float | None = None,
    dt: float | None = None,
    period: float | None = None,
    hold: float | None = None,
    shift_step: float | None = None,
    hold_shift_step: float | None = None,
):
    """The settings of a solver: None for ``"fire"`` (quasistatic FIRE), a validated
    :class:`jaxcreep.overdamped.Dynamics` for ``"overdamped"``, a
    :class:`jaxcreep.slow_shift.SlowShift` for ``"slow-shift"``. Unset values take
    the defaults.

    Raises:
      ValueError: an unknown solver, one the scene does not offer, or a bad value.
    """
    _checks.choice("solver", solver, SOLVERS)
    if solver not in scene.solvers:
        raise ValueError(
            f"solver must be one of {', '.join(scene.solvers)} in the {scene.name} scene; got "
            f"{solver!r} (the slow-shift solver needs a Lees-Edwards shift)"
        )
    if solver == "fire":
        return None
    if solver == "slow-shift":
        given = dict(shift_step=shift_step, eta=eta, period=period)
        return slow_shift.make_slow_shift(**{k: v for k, v in given.items() if v is not None})
    given = dict(eta=eta, dt=dt, period=period, hold=hold)
    values = {k: v for k, v in given.items() if v is not None and k in scene.dynamics_fields}
    if hold_shift_step is not None:
        if "slow-shift" not in scene.solvers:
            raise ValueError(
                f"hold_shift_step needs a Lees-Edwards shift: the {scene.name} scene has none"
            )
        values["hold_shift_step"] = hold_shift_step
    return overdamped.make_dynamics(**values)
