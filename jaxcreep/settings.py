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

from . import _checks, solver, solvers


def solver_options() -> set:
    """The names of every registered solver's options (what :func:`split` takes loose)."""
    return {k for cls in solvers.SOLVERS.values() for k in cls.DEFAULTS}


@dataclasses.dataclass(frozen=True)
class RunSettings:
    """The settings of a run or sweep (not its physics).

    Attributes:
      cycles: breathing cycles to run, >= 1.
      chunk: cycles per compiled chunk, which is also the checkpoint interval, >= 1.
      transient: first cycles left out of the summary, in [0, cycles - 1].
      solver: the :class:`jaxcreep.solver.Solver` (``jaxcreep.solvers.SlowShift.make(
        period=1e5)``, ...), or a solver's name (``"fire"``, ``"overdamped"``,
        ``"slow-shift"``, ``"quasistatic"``, any of :data:`jaxcreep.solver.SOLVERS`): that
        solver at its defaults; None: the scene's ``default_solver`` at its defaults.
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
    solver: solvers.Solver | None = None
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
        if isinstance(self.solver, str):
            _checks.choice("solver", self.solver, tuple(solvers.SOLVERS))
            object.__setattr__(self, "solver", solvers.SOLVERS[self.solver].make())
        elif self.solver is not None and not isinstance(self.solver, solvers.Solver):
            raise ValueError(
                "solver must be a solver's name, one of "
                f"{tuple(solvers.SOLVERS)}, or a jaxcreep.solver.Solver (Class.make(...)); got "
                f"{self.solver!r}"
            )
        object.__setattr__(self, "repeat_tol", _checks.positive("repeat_tol", self.repeat_tol))

    def solver_for(self, scene) -> solvers.Solver:
        """The run's solver in ``scene``: the one given, checked against what the scene
        offers, or the scene's default.

        Raises:
          ValueError: a solver the scene does not offer (or one needing what it lacks).
        """
        if self.solver is None:
            return solvers.make(scene.default_solver, scene)
        return solver.for_scene(self.solver, scene)


def split(values: dict, settings: RunSettings | None, scene) -> tuple[RunSettings, dict]:
    """``settings`` (None: :class:`RunSettings`'s defaults) with the entries of ``values``
    that name its fields, the solver built from a name and loose solver options
    (``solver="slow-shift", period=1e5``; options alone: the settings' solver, else the
    scene's default), and the other entries (the scene's parameters: a name that is both a
    Params field of ``scene`` and a solver's option is the scene's).

    Raises:
      ValueError: for a field value out of range, or an option the solver does not have.
    """
    names = {f.name for f in dataclasses.fields(RunSettings)}
    given = {k: v for k, v in values.items() if k in names}
    taken = names | set(scene.Params._fields)
    options = {k: v for k, v in values.items() if k in solver_options() and k not in taken}
    settings = dataclasses.replace(settings or RunSettings(), **given)
    if options:
        base = settings.solver_for(scene)
        settings = dataclasses.replace(settings, solver=solver.replace(base, scene, **options))
    rest = {k: v for k, v in values.items() if k not in names and k not in options}
    return settings, rest
