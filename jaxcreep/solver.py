"""The solver interface: how a scene's coordinates follow a breathing cycle and settle.

A solver is a value (in the spirit of diffrax's ``AbstractSolver`` passed as
``diffeqsolve(solver=...)``): a frozen dataclass registered as a pytree, whose array
fields are traced (a new eta or period compiles nothing, a sweep batches them) and
whose structure (which optional fields are None) is static, part of the tree. The
protocols (:mod:`jaxcreep.protocol`), the batch and the run driver call only the
methods below and never ask which solver they hold:

- :meth:`Solver.cycle`: one breathing cycle of a scene, compiled;
- :meth:`Solver.equilibrate`: the equilibrium at a fixed phase and load (a hold);
- :meth:`Solver.check`: host-side checks before a run (a time step, ...);
- :meth:`Solver.attrs`: what a result file stores of it.

A solver names the scene methods it calls beyond the :class:`jaxcreep.scene.Scene`
interface in ``needs`` (declared, optional methods of the scene); a scene offers every
registered solver whose needs it implements (:func:`offered`). Defining a subclass with a
``name`` registers it (:data:`SOLVERS`): a new solver is one module, known by name to
runs, sweeps and the command line once imported.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple, dataclass_transform

import jax
import jax.numpy as jnp

from . import schedules

if TYPE_CHECKING:
    from . import relax
    from .scene import Scene


class Frame(NamedTuple):
    """What a solver reads of a cycle's fixed inputs.

    Attributes:
      packing, params: the scene's Packing and Params.
      context: the cycle's context (:meth:`Scene.context`).
      compiled: whether the neighbor list is the compiled engine's (a Python bool: static).
    """

    packing: Any
    params: Any
    context: Any
    compiled: bool


#: Every solver class defined, by its ``name`` (filled by :meth:`Solver.__init_subclass__`).
SOLVERS: dict[str, type[Solver]] = {}


@dataclass_transform(frozen_default=True, eq_default=False)
class Solver(abc.ABC):
    """A solver: a frozen, pytree-registered dataclass of its options (subclasses).

    Class attributes a solver defines:
      name: its name in ``--solver``, :class:`jaxcreep.RunSettings` and files.
      DEFAULTS: every option's default value, ``{option: float or None}`` (None: off, a
        static choice), each option a dataclass field.
      HELP: a help line (with units) for every option.
      needs: the scene methods it calls beyond the Scene interface (optional methods the
        :class:`jaxcreep.scene.Scene` base declares); default none.
      summary: one sentence of what it integrates (the command line's help).
    """

    name: ClassVar[str]
    DEFAULTS: ClassVar[dict]
    HELP: ClassVar[dict]
    needs: ClassVar[tuple] = ()
    summary: ClassVar[str]

    def __init_subclass__(cls, **kwargs):
        """Register a concrete solver (one that sets ``name``) and make it a pytree.

        Raises:
          TypeError: a name taken, or DEFAULTS and HELP not naming its fields.
        """
        super().__init_subclass__(**kwargs)
        if "name" not in cls.__dict__:
            return
        known = SOLVERS.get(cls.name)
        if known is not None and (known.__module__, known.__qualname__) != (
            cls.__module__,
            cls.__qualname__,
        ):  # the same class defined again (a notebook cell rerun) replaces it
            raise TypeError(f"solver name {cls.name!r} is taken by {known.__qualname__}")
        own = cls.__dict__.get("__annotations__", {})
        fields = tuple(k for k, v in own.items() if "ClassVar" not in str(v))
        if set(cls.DEFAULTS) != set(fields) or set(cls.HELP) != set(fields):
            raise TypeError(
                f"solver {cls.name!r}: DEFAULTS and HELP must name its fields {fields}; got "
                f"{sorted(cls.DEFAULTS)} and {sorted(cls.HELP)}"
            )
        dataclasses.dataclass(frozen=True, eq=False, repr=False)(cls)
        jax.tree_util.register_dataclass(cls, data_fields=list(fields), meta_fields=[])
        SOLVERS[cls.name] = cls

    @classmethod
    def make(cls, dtype=jnp.float64, **options) -> Solver:
        """The solver with ``options`` (the rest, and those given as None, at DEFAULTS),
        validated, as ``dtype`` arrays.

        Raises:
          ValueError: an option it does not have, or a value out of range (naming both).
        """
        options = {k: v for k, v in options.items() if v is not None}  # None: the default
        unknown = sorted(set(options) - set(cls.DEFAULTS))
        if unknown:
            allowed = ", ".join(cls.DEFAULTS) or "none"
            raise ValueError(
                f"solver {cls.name!r} has no option {', '.join(unknown)}; its options: {allowed}"
            )
        values = {**cls.DEFAULTS, **options}
        cls.validate(values)
        arrays = {k: None if v is None else jnp.asarray(v, dtype) for k, v in values.items()}
        return cls(**arrays)

    @classmethod  # noqa: B027 (a hook: by default nothing to check)
    def validate(cls, values: dict) -> None:
        """Check every option's range (host side, plain numbers; None: off).

        Raises:
          ValueError: naming the option and its allowed range.
        """

    @classmethod
    def options_for(cls, scene: type[Scene] | Scene) -> tuple:
        """The options that act in ``scene`` (default: all)."""
        return tuple(cls.DEFAULTS)

    def requires(self) -> tuple:
        """The scene methods this instance calls (default: the class's ``needs``)."""
        return self.needs

    def options(self) -> dict:
        """``{option: float or None}``: the values (host side)."""
        return {k: _plain(getattr(self, k)) for k in self.DEFAULTS}

    def __eq__(self, other) -> bool:
        return type(other) is type(self) and self.options() == other.options()

    def __hash__(self) -> int:
        return hash((self.name, tuple(self.options().items())))

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={v}" for k, v in self.options().items() if v is not None)
        return f"{type(self).__name__}({shown})"

    def attrs(self, scene: Scene) -> dict:
        """What a result file stores of the solver: ``solver`` (its name) and every option
        that acts in ``scene`` and is set, as floats."""
        values = self.options()
        out: dict[str, Any] = dict(solver=self.name)
        out.update({k: values[k] for k in self.options_for(scene) if values[k] is not None})
        return out

    def check(self, scene: Scene, points, settling: bool = False) -> None:  # noqa: B027
        """Host-side checks before a run (default: none).

        Args:
          scene: the scene.
          points: an iterable of the points' ``(state, nb, packing, params)``, made as it is
            read (a solver that checks nothing per point costs nothing).
          settling: the checks of :meth:`equilibrate` (a hold) rather than of cycles.

        Raises:
          ValueError: an option unsafe for a point (naming it and its bound).
        """

    @abc.abstractmethod
    def cycle(self, scene: Scene, frame: Frame, state, nb, status):
        """One breathing cycle of ``scene`` from ``state`` (compiled).

        Args:
          scene: the scene (static); frame: the cycle's :class:`Frame`.
          state, nb: the start and its :class:`jaxcreep.disks.Neighbors` (built for the
            cycle).
          status: incoming status; nonzero (a failure, or :data:`jaxcreep.relax.SKIP`) does
            nothing.

        Returns:
          :class:`jaxcreep.relax.Relaxed`: ``x``, ``aux`` at the end (finished), ``info``
          there, ``steps`` of the cycle, ``status``, ``failed_stage`` (the increment or step
          where a failure appeared, else -1), ``marked`` (the state at maximum expansion).
        """

    @abc.abstractmethod
    def equilibrate(self, scene: Scene, frame: Frame, phase, state, nb) -> relax.Relaxed:
        """The equilibrium at breathing ``phase`` and the load of ``params`` reached from
        ``state`` by this solver (a hold until nothing moves; compiled).

        Returns:
          :class:`jaxcreep.relax.Relaxed`, finished (:meth:`Scene.finish`).
        """


def schedule(scene: Scene, dtype) -> tuple:
    """The quasistatic schedule of a cycle: the phases of its ``2 scene.increments``
    increments (:func:`jaxcreep.schedules.breathing_phases`) and the increment whose end is
    kept as the top of the cycle (None: the last; ``scene.keeps_top``: the first half's)."""
    mark = scene.increments - 1 if scene.keeps_top else None
    return schedules.breathing_phases(scene.increments, dtype), mark


def offered(scene: type[Scene] | Scene) -> tuple:
    """The names of the registered solvers whose ``needs`` ``scene`` implements."""
    return tuple(name for name, s in SOLVERS.items() if implements(scene, s.needs))


def implements(scene: type[Scene] | Scene, needs: tuple) -> bool:
    """Whether ``scene`` (a scene or its class) overrides every optional Scene method in
    ``needs``."""
    from .scene import Scene

    return all(getattr(scene_class(scene), k) is not getattr(Scene, k) for k in needs)


def make(name: str, scene: type[Scene] | Scene, dtype=jnp.float64, **options) -> Solver:
    """Solver ``name`` with ``options`` (the rest at its defaults) for ``scene``, validated.

    Raises:
      ValueError: an unknown solver, one the scene does not offer, an option given that
        does not act in the scene, or a bad value.
    """
    cls = solver_class(name, scene)
    _refuse_idle(cls, scene, options)
    return for_scene(cls.make(dtype, **options), scene)


def replace(solver: Solver, scene: type[Scene] | Scene, **options) -> Solver:
    """``solver`` with ``options`` changed (None: unchanged), validated for ``scene``.

    Raises:
      ValueError: as :func:`make`.
    """
    _refuse_idle(type(solver), scene, options)
    given = {k: v for k, v in options.items() if v is not None}
    values = {**solver.options(), **given}
    leaves = jax.tree.leaves(solver)
    dtype = leaves[0].dtype if leaves else jnp.float64
    return for_scene(type(solver).make(dtype, **values), scene)


def for_scene(solver: Solver, scene: type[Scene] | Scene) -> Solver:
    """``solver``, checked to be one ``scene`` offers, with every method it needs there.

    Raises:
      ValueError: naming the solvers the scene offers, or the methods it lacks.
    """
    solver_class(solver.name, scene)
    lacking = [k for k in solver.requires() if not implements(scene, (k,))]
    if lacking:
        raise ValueError(
            f"{solver!r} needs the scene method(s) {', '.join(lacking)}, which the "
            f"{scene.name} scene does not have (a Lees-Edwards shift)"
        )
    return solver


def _refuse_idle(cls: type[Solver], scene, options: dict) -> None:
    """Refuse an option given (not None) that does not act in ``scene`` with ``cls``."""
    acting = cls.options_for(scene)
    idle = sorted(k for k, v in options.items() if v is not None and k not in acting)
    if idle:
        owners = [n for n in offered(scene) if set(idle) <= set(SOLVERS[n].options_for(scene))]
        takes = f"; solver {' or '.join(map(repr, owners))} takes {', '.join(idle)}"
        hint = takes if owners else ""
        raise ValueError(
            f"{', '.join(idle)}: no option of solver {cls.name!r} in the {scene.name} scene; "
            f"its options there: {', '.join(acting) or 'none'}{hint}"
        )


def solver_class(name: str, scene: type[Scene] | Scene) -> type[Solver]:
    """The class of solver ``name`` where ``scene`` offers it.

    Raises:
      ValueError: naming the solvers the scene offers.
    """
    names = offered(scene)
    if name not in names:
        raise ValueError(
            f"solver must be one of {', '.join(names)} in the {scene.name} scene; got {name!r}"
            + ("" if name not in SOLVERS else f" (it needs {', '.join(SOLVERS[name].needs)})")
        )
    return SOLVERS[name]


def scene_class(scene: type[Scene] | Scene) -> type:
    """The class of a scene given as its class or an instance."""
    return scene if isinstance(scene, type) else type(scene)


def _plain(v) -> Any:
    """An option's value on the host: None (off), a float, or (a batched or traced value) its
    shape and dtype."""
    if v is None:
        return None
    if getattr(v, "shape", ()) != () or isinstance(v, jax.core.Tracer):
        return f"{v.dtype}{list(v.shape)}"
    return float(v)
