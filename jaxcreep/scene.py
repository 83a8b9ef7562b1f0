"""The scene interface: what a scene provides, so that everything else is written once.

A scene is a frozen dataclass of its static structure (the number of disks,
increments per half cycle, neighbor-list settings, ...): hashable, it is the
static argument of every compiled protocol (:mod:`jaxcreep.protocol`), so a
new value of a traced parameter compiles nothing and a new structure
compiles once. Its methods are the model: traced parameters with defaults
and validation (:meth:`Scene.make_params`), preparation of a packing
(:meth:`Scene.prepare`), its :class:`jaxcreep.relax.System` at a breathing
phase (:meth:`Scene.system`), the loading before the cycles
(:meth:`Scene.load`), the per-cycle record (:meth:`Scene.record`), and what
its files hold (:meth:`Scene.summarize`, :meth:`Scene.positions`). What the
command line and the figures show of it (help lines, defaults, the printed
report, a configuration's frame, the figure) lives beside it, in the module
that :attr:`Scene.views` names (:func:`views_of`). The run driver with
checkpoints (:mod:`jaxcreep.runner`), sweeps, the overdamped solver, the
command line, the plots' dispatch and the gradient estimators use only this
interface. Each scene compiles only its own terms: no wall or
gravity in the homogeneous program, no Lees-Edwards shift in the layered one.

Three kinds of settings, kept apart:

- the scene itself: static structure (changing it recompiles);
- ``Params``: traced physical and numerical parameters (a NamedTuple of
  scalars; vmap over any of them compiles once);
- ``Setup``: host-side settings of a run that are neither (packing fraction,
  strip width, profile bins), a frozen dataclass stored in the file.
"""

from __future__ import annotations

import abc
import dataclasses
import importlib
from typing import Any, ClassVar, NamedTuple

import jax.numpy as jnp

from . import boxes, disks, native, relax
from .status import Status


class Prepared(NamedTuple):
    """A prepared packing of one seed (host side).

    Attributes:
      packing: the scene's Packing (fixed during a run).
      state: the scene's State, relaxed.
      nb: its :class:`jaxcreep.disks.Neighbors`.
      seed_data: per-seed measurements (e.g. ``sigma_c``), ``{name: float}``.
    """

    packing: Any
    state: Any
    nb: Any
    seed_data: dict


class ShiftFeedback(NamedTuple):
    """What the shift-feedback solvers (:mod:`jaxcreep.solvers.slow_shift`) read of a scene
    with a Lees-Edwards shift (:meth:`Scene.shift_feedback`).

    Attributes:
      sigma: the shear stress the feedback holds (V0 / r_min^2).
      stress_tol: |sigma_m - sigma| below which it is held.
      length: l_y, the shift per unit strain (r_min).
      flow_strain: the strain change of one relaxation past which it is FLOWING.
      v0: the energy scale.
      force_tol: max |F| below which the disks are relaxed.
    """

    sigma: Any
    stress_tol: Any
    length: Any
    flow_strain: Any
    v0: Any
    force_tol: Any


#: The fields the shared code (protocols, driver, solvers) reads by name in each of a
#: scene's NamedTuple classes; checked when a scene is defined.
REQUIRED_FIELDS = dict(
    Params=("force_tol", "dt_max", "v0"),
    Packing=("lengths",),
    State=("s",),
    Record=("status", "failed_increment"),
)

#: The help lines of the fields every scene has, for a scene's HELP.
HELP_SHARED: dict = dict(
    force_tol="equilibrium when max |F_i| < force_tol (V0 / r_min)",
    dt_max="largest FIRE step (time at V0 = 1; scaled by V0^-1/2)",
    v0="energy scale V0 of the pair potential",
    n="number of disks",
    increments="quasistatic increments per half cycle",
    max_steps="FIRE steps allowed per relaxation",
    radius_ratio="r_max / r_min",
    skin="neighbor-list skin (r_min)",
    capacity_multiplier="neighbor-list headroom at allocation",
)

#: What a scene's views module (:attr:`Scene.views`) provides: name -> what it is.
VIEWS = dict(
    SUMMARY="one sentence for a user: what the scene's command does (its --help)",
    HELP="a help line (with units) for every Params, Setup and plain structure field",
    CLI_DEFAULTS="the command line's defaults that differ from DEFAULTS, {'run': {...}, "
    "'sweep': {...}} (also cycles, chunk, transient; a sweep's grid parameters as value "
    "lists, 'a,b' or 'start:stop:count'); the entries of 'run' that are neither grid "
    "parameters nor run options (n, ...) are every command's defaults, given once there",
    report="report(summary) -> list[str]: the lines the command line prints for a run",
    frame="frame(attrs, data, cycle=None) -> (positions (N, 2), radii (N,), box (2, 2)): "
    "one configuration of a single-run file, cycle None the last checkpoint (export)",
    figure="figure(runs, cycle=None, scale=None) -> Figure of the files [(attrs, data)] (plot)",
    FLOW_HINT="what a run that flowed tells the user (where the yield point is and the command "
    "that measures it), with {n} and {seed} filled from the command line",
)


class Scene(abc.ABC):
    """A scene: static structure (a frozen dataclass, in subclasses) and the model's terms.

    Class attributes a scene defines:
      name: its name in files and on the command line.
      Params, Packing, State, Record: the NamedTuple types of its traced
        parameters, fixed packing, configuration (FIRE's coordinates) and
        per-cycle record, with at least the fields in :data:`REQUIRED_FIELDS` (the
        shared code reads them by name: ``Params`` ``force_tol``, ``dt_max``, ``v0``;
        ``Packing.lengths``, whose dtype is the run's; ``State.s``, the fractional
        positions; ``Record.status`` and ``Record.failed_increment``). The first Params
        field's dtype is the file's ``dtype``.
      Setup: frozen dataclass of host-side run settings, constructible with no arguments.
      DEFAULTS: default values of every Params field.
      CHOICES: the allowed values of the structure fields that take one of a few.
      grid_names: the Params a sweep varies, in order.
      sweep_records: the Record fields a sweep keeps per point and cycle (every field
        :meth:`summarize` reads: a sweep's summary sees only these).
      dynamics_fields: the overdamped solver's parameters the scene uses.
      default_solver: the one a run or sweep uses unless told otherwise: the solver that
        gives the paper's dynamics at an affordable cost (docs/solvers.md).
      gradients: the gradient estimators (:mod:`jaxcreep.sensitivity`) the scene serves,
        ``{estimator: observable}``; for the finite differences (``"factorial"``,
        ``"central"``, ``"restarts"``) the observable is the per-point summary entry whose
        per-cycle advances :meth:`advances` gives. An estimator not listed refuses the scene
        at its call.
      materials: the float fields of ``Setup`` that set a property of the material, in
        which :func:`jaxcreep.sensitivity.preparation` differentiates; () : none.
      commands: the module (dotted name) of the scene's measurement commands, whose
        ``COMMANDS`` maps a command name to a :class:`jaxcreep.options.Command`; None: none.
      keeps_top: whether the record needs the state at maximum expansion.
      views: the module (dotted name) of what the command line and the figures show of
        the scene (:data:`VIEWS`, checked by :func:`views_of`); None: none (the scene is
        then used from Python only: no command, ``plot`` or ``export``).

    Dataclass fields every scene has: ``n`` (disks), ``increments`` (quasistatic
    increments per half cycle), ``max_steps`` (FIRE steps per relaxation), ``skin`` and
    ``capacity_multiplier`` (its neighbor list); and the properties ``interaction_range``
    (the largest contact distance it reaches) and ``cutoff`` (that plus the skin).
    """

    name: ClassVar[str]
    # NamedTuple classes (pytrees with ``_fields``), typed Any: typing has no type for "a
    # NamedTuple class".
    Params: ClassVar[Any]
    Packing: ClassVar[Any]
    State: ClassVar[Any]
    Record: ClassVar[Any]
    Setup: ClassVar[type]
    DEFAULTS: ClassVar[dict]
    CHOICES: ClassVar[dict] = {}
    grid_names: ClassVar[tuple]
    sweep_records: ClassVar[tuple]
    dynamics_fields: ClassVar[tuple]
    gradients: ClassVar[dict] = {}
    materials: ClassVar[tuple] = ()
    commands: ClassVar[str | None] = None
    default_solver: ClassVar[str] = "fire"
    keeps_top: ClassVar[bool] = False
    views: ClassVar[str | None] = None

    n: int
    increments: int
    max_steps: int
    skin: float

    @property
    @abc.abstractmethod
    def interaction_range(self) -> float:
        """The largest contact distance the scene reaches (r_min)."""

    @property
    @abc.abstractmethod
    def cutoff(self) -> float:
        """The neighbor list's cutoff: the interaction range plus the skin (r_min)."""

    def __init_subclass__(cls, **kwargs):
        """Check, when a scene is defined, that it sets every class attribute listed above
        (those without a default here), that DEFAULTS has one value per Params field in
        their order and that its types have the fields the shared code reads, so that a
        scene missing one fails at its definition with the name, not later with an
        AttributeError."""
        super().__init_subclass__(**kwargs)
        required = [
            name
            for name, kind in Scene.__annotations__.items()
            if "ClassVar" in str(kind) and not hasattr(Scene, name)
        ]
        missing = [name for name in required if not hasattr(cls, name)]
        if missing:
            raise TypeError(
                f"scene {cls.__name__} does not set the class attribute(s) {', '.join(missing)} "
                "(jaxcreep.Scene lists what a scene provides)"
            )
        fields = tuple(cls.Params._fields)
        if tuple(cls.DEFAULTS) != fields:
            raise TypeError(
                f"scene {cls.__name__}: DEFAULTS names ({', '.join(cls.DEFAULTS)}) but its Params "
                f"has ({', '.join(fields)}): one default per field, in the fields' order"
            )
        for kind, names in REQUIRED_FIELDS.items():
            lacking = [k for k in names if k not in getattr(cls, kind)._fields]
            if lacking:
                raise TypeError(
                    f"scene {cls.__name__}: its {kind} has no field {', '.join(lacking)} "
                    "(jaxcreep.scene.REQUIRED_FIELDS: the shared code reads it by name)"
                )

    # ------------------------------------------------------------------ parameters

    @abc.abstractmethod
    def make_params(self, dtype=jnp.float64, **values):
        """Validated Params as ``dtype`` scalars; unspecified fields take DEFAULTS.

        Raises:
          ValueError: naming the parameter and its allowed range.
        """

    @abc.abstractmethod
    def validate(self, params, setup) -> None:
        """Check a point's parameters against the run's setup before anything is computed.

        Raises:
          ValueError: naming the parameter and its allowed range.
        """

    # ------------------------------------------------------------------ preparation (host)

    @abc.abstractmethod
    def prepare(self, seed: int, params=None, setup=None) -> Prepared:
        """A relaxed packing of seed ``seed`` (the state the loading starts from).

        Raises:
          SimulationError: if its relaxation fails.
        """

    def preparation_params(self, params):
        """``params`` as :meth:`prepare` reads them: two Params with the same image prepare
        the same packing (:mod:`jaxcreep.preparations` keys its store by it). Default: all
        of them; a scene whose preparation ignores some overrides this."""
        return params

    @abc.abstractmethod
    def allocate(self, state, packing, params, extra_capacity: int = 0) -> disks.Neighbors:
        """A neighbor list sized for every box and radius the protocol of ``params`` reaches.

        ``params`` may hold a batch of values (a sweep): the list serves them all.
        """

    @abc.abstractmethod
    def neighbor_reach(self, packing):
        """Per-disk reach of the list (:func:`jaxcreep.disks.pair_reach`), batch axes kept."""

    def cycle_reach(self, packing, context):
        """The list's reach for a cycle of ``context`` (the list is then rebuilt with it at
        the cycle's start), or None to keep the list's own (:meth:`neighbor_reach`).

        Any reach works that is at least ``R_i + skin / 2`` with ``R_i`` the largest
        contact radius disk i reaches in the cycle, while the pair contact distances stay
        below the structure's interaction range (the rebuild test's bound).
        """
        return None

    @abc.abstractmethod
    def occupied_area(self, packing) -> float:
        """Area the disks fill (the box, or the layer), for sizing a shared list."""

    def positions(self, state, packing):
        """Cartesian positions (N, 2) of ``state``, for the file."""
        return boxes.cartesian(state.s, self.box(state, packing))

    # ------------------------------------------------------------------ compiled physics

    @abc.abstractmethod
    def box(self, state, packing):
        """The box matrix (2, 2) of ``state`` at phase 0 (a neighbor list is rebuilt in it)."""

    @abc.abstractmethod
    def context(self, state, packing, params):
        """What a cycle fixes at its start (a pytree; e.g. the depth profile of the amplitude)."""

    @abc.abstractmethod
    def system(self, packing, params, context, phase, x_start, compiled: bool) -> relax.System:
        """The scene's :class:`jaxcreep.relax.System` at breathing phase ``phase`` in [0, 1].

        Args:
          packing, params, context: the packing, parameters and cycle context.
          phase: lambda, 0 undeformed, 1 at maximum expansion (traced scalar).
          x_start: the state at the start of the relaxation (flow detection).
          compiled: give the System the compiled engine (the lists are native).
        """

    def finish(self, packing, state, nb):
        """After each stage (e.g. a remap of the shift); returns (state, nb)."""
        return state, nb

    def relax_stage(self, packing, params, context, state, nb, phase, compiled, status0=0):
        """One relaxation at ``phase`` from ``state``, finished (:meth:`finish`).

        Returns:
          :class:`jaxcreep.relax.Relaxed`.
        """
        system = self.system(packing, params, context, phase, state, compiled)
        fire = relax.fire_params(params.dt_max, params.v0)
        out = relax.relax(system, state, nb, fire, self.max_steps, status0)
        state, nb = self.finish(packing, out.x, out.aux)
        return out._replace(x=state, aux=nb, marked=state)

    def relax_in_engine(self, x, aux, max_steps, status0, given, info_type):
        """One relaxation from ``x`` in the compiled engine of this scene (``native/fire.h``
        with the terms of ``physics/<name>.cc``), for :attr:`System.engine`.

        Args:
          x, aux: the state (its ``s``) and the Neighbors.
          max_steps: FIRE steps allowed (static).
          status0: incoming status; nonzero takes no step.
          given: the engine's parameters (in the order of the C++ ``Params``), extra
            coordinates, per-disk counts, contact radii and per-disk data
            (:class:`jaxcreep.native.EngineInput`).
          info_type: the scene's Info NamedTuple, the fields of the C++ ``kInfoNames`` in
            order (checked at import), one of them ``finite`` (written as 1 or 0).

        Returns:
          (s, q, counts, Neighbors, info (an ``info_type``, ``finite`` a bool), steps, status).
        """
        status0 = jnp.asarray(status0, jnp.int32) | disks.neighbor_status(aux.nbrs)
        s, q, counts, idx, ref, box_ref, info, steps, status, _ = native.fire(
            self.name,
            x.s,
            aux,
            given,
            status0,
            info_size=len(info_type._fields),
            max_steps=max_steps,
            r_int=float(self.interaction_range),
            cutoff=float(self.cutoff),
            nan_bit=Status.NAN.value,
            flowing_bit=Status.FLOWING.value,
            overflow_bit=Status.NEIGHBOR_OVERFLOW.value,
            escaped_bit=Status.ESCAPED.value,
            **relax.FIRE_CONSTANTS,
        )
        overflow = (status & Status.NEIGHBOR_OVERFLOW.value) != 0
        nb = disks.Neighbors(disks.with_pairs(aux.nbrs, idx, ref, overflow), box_ref, aux.reach)
        info = info_type(*info)
        return s, q, counts, nb, info._replace(finite=info.finite > 0), steps, status

    @abc.abstractmethod
    def load(self, state, nb, packing, params, compiled: bool) -> relax.Relaxed:
        """From a prepared state to the start of the cycles at ``params`` (compiled):
        the stress applied, or the slope tilted."""

    @abc.abstractmethod
    def load_where(self, params, stage: int) -> str:
        """Where a failure in stage ``stage`` of :meth:`load` happened, in words."""

    @abc.abstractmethod
    def record(self, packing, params, context, state, nb, top, info, status, steps, failed):
        """The Record of a cycle that ended at ``state`` with neighbors ``nb`` (a valid list
        there, for observables of the end state) and ``top`` at maximum expansion.

        ``status``, ``steps`` and ``failed`` (the increment or Euler step of a failure
        new in this cycle, else -1) are the cycle's.
        """

    @abc.abstractmethod
    def rate(self, params, dynamics, f, info):
        """The overdamped solver's dx/dt from the forces (shaped like them)."""

    @abc.abstractmethod
    def euler_bound(self, state, nb, packing, params) -> float:
        """2 / lambda_max of the pair Hessian for the coming cycle (host side)."""

    # ------------------------------------------------------------------ optional: a shift
    # The solvers' ``needs`` (jaxcreep.solver): a scene offers a solver whose needs it
    # overrides. These two are the shift-feedback solvers' (slow-shift, quasistatic).

    def fixed_shift_system(
        self, packing, params, context, phase, x_start, compiled
    ) -> relax.System:
        """The System at ``phase`` with the Lees-Edwards shift held where it is (zero force
        on it): the disks relax alone, converged on max |F| alone. State has a ``shift``
        field, the info a ``sigma_m`` field (the measured shear stress).

        Raises:
          NotImplementedError: in a scene without a shift.
        """
        raise NotImplementedError(f"the {self.name} scene has no Lees-Edwards shift")

    def shift_feedback(self, packing, params) -> ShiftFeedback:
        """The stress the shift's feedback holds, and the lengths it moves on.

        Raises:
          NotImplementedError: in a scene without a shift.
        """
        raise NotImplementedError(f"the {self.name} scene has no Lees-Edwards shift")

    def force_floor(self, packing, params) -> float:
        """Smallest force tolerance the dtype can resolve in this box: 4 V0 l eps.

        Fractional positions in [0, 1) resolve real positions to l eps (eps the
        dtype's machine epsilon, l the larger box side); a contact of stiffness
        2 V0 turns that into a force error of 2 V0 l eps, and a disk with several
        contacts about twice that. float64 at l = 125: 1.1e-13; float32: 6e-5.
        """
        eps = float(jnp.finfo(packing.lengths.dtype).eps)
        return 4.0 * float(params.v0) * float(jnp.max(packing.lengths)) * eps

    # ------------------------------------------------------------------ files

    @abc.abstractmethod
    def summarize(self, rows: dict, done: int, transient: int, packing, params, setup):
        """The run's observables from its records (host side, numpy).

        Args:
          rows: record fields, each (P, C + 1, ...), rows past ``done`` unset.
          done: completed cycles.
          transient: cycles left out at the start.
          packing, params: batched over the P points.
          setup: the run's Setup.

        Returns:
          (per_point, common): ``{name: array}`` with a leading axis P, and
          ``{name: array}`` shared by every point.
        """

    def advances(self, rows: dict, packing):
        """The creep observable's advance in each cycle (host side, numpy): what the scene's
        rate is the mean of (the homogeneous strain increase, the layered surface advance).
        Optional: the finite-difference gradients (:mod:`jaxcreep.sensitivity`) need it.

        Args:
          rows: record fields, each (P, C + 1, ...).
          packing: batched over the P points.

        Returns:
          shape (P, C): cycle c's advance in column c - 1.

        Raises:
          NotImplementedError: in a scene that does not define it.
        """
        raise NotImplementedError(
            f"the {self.name} scene defines no advances: the finite-difference gradients need it"
        )

    # ------------------------------------------------------------------ helpers

    def attrs(self) -> dict:
        """The structure as file attributes (plain str, int, float, bool)."""
        return plain_attrs(self)


def plain_attrs(obj) -> dict:
    """The fields of dataclass ``obj`` as file attributes: bool, int, float and str values
    kept, any other written as its ``str``."""
    out = {}
    for k, v in dataclasses.asdict(obj).items():
        out[k] = v if isinstance(v, (bool, int, float, str)) else str(v)
    return out


def plain_fields(cls) -> dict:
    """The structure fields of scene class ``cls`` that take a plain value (int, float, str,
    bool: the command line's options and what a file's attributes rebuild), name -> type."""
    out: dict[str, type] = {}
    for f in dataclasses.fields(cls):
        kind = int if f.default is dataclasses.MISSING else type(f.default)
        if kind in (int, float, str, bool):
            out[f.name] = kind
    return out


def check_views(cls, module) -> None:
    """Check that ``module`` provides every entry of :data:`VIEWS` for scene class ``cls``:
    HELP a line for each Params, Setup and plain structure field, CLI_DEFAULTS its ``run``
    and ``sweep`` dicts, ``report``, ``frame`` and ``figure`` callables.

    Raises:
      TypeError: naming what is missing.
    """
    where = f"scene {cls.__name__}'s views ({getattr(module, '__name__', module)})"
    missing = [k for k in VIEWS if not hasattr(module, k)]
    if missing:
        raise TypeError(f"{where} lack(s) {', '.join(missing)} (jaxcreep.scene.VIEWS)")
    names = (*cls.Params._fields, *(f.name for f in dataclasses.fields(cls.Setup)))
    names += tuple(plain_fields(cls))
    undocumented = [k for k in names if k not in module.HELP]
    if undocumented:
        raise TypeError(
            f"{where}: HELP has no line for {', '.join(undocumented)} (every Params, Setup "
            "and plain structure field has one: the command line's help)"
        )
    lacking = [k for k in ("run", "sweep") if not isinstance(module.CLI_DEFAULTS.get(k), dict)]
    if lacking:
        raise TypeError(f"{where}: CLI_DEFAULTS has no dict {', '.join(lacking)}")
    uncallable = [k for k in ("report", "frame", "figure") if not callable(getattr(module, k))]
    if uncallable:
        raise TypeError(f"{where}: {', '.join(uncallable)} not callable")


_VIEWS_LOADED: dict = {}


def views_of(cls):
    """The views module of scene class ``cls`` (:attr:`Scene.views`), imported and checked
    (:func:`check_views`) the first time.

    Raises:
      ValueError: if the scene declares none.
      TypeError: if its module lacks an entry of :data:`VIEWS`.
    """
    if cls.views is None:
        raise ValueError(
            f"scene {cls.name!r} declares no views (Scene.views): it has no command line, "
            "plot or export; use it from Python"
        )
    if cls not in _VIEWS_LOADED:
        module = importlib.import_module(cls.views)
        check_views(cls, module)
        _VIEWS_LOADED[cls] = module
    return _VIEWS_LOADED[cls]
