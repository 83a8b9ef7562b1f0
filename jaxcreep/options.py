"""The command line's option builders shared by ``jaxcreep.cli`` and the scenes' measurement
commands (``scenes/<scene>_commands.py``): a command's declaration, the scene, its Setup and
the solver from parsed options. Below the CLI, so that no command module imports it."""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable
from typing import NamedTuple


class Command(NamedTuple):
    """A scene's measurement command: its help line, ``add_options(parser)`` (the options
    beyond the scene's own) and ``run(args)`` (run in float64, the reference precision)."""

    help: str
    add_options: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], None]
    scene_options: bool = True  # the scene's structure, Params and Setup options too
    unused: tuple[str, ...] = ()  # of those, the ones that do not act in it (left out)


def flag(name: str) -> str:
    """``--name-with-dashes`` for an option's field name."""
    return "--" + name.replace("_", "-")


def scene_of(cls, a):
    """The scene ``cls`` built from a command line's structure options (a field the command
    has no option for at its default)."""
    from .scene import plain_fields

    return cls(**{name: getattr(a, name) for name in plain_fields(cls) if hasattr(a, name)})


def params_of(scene, a):
    """The scene's Params from a command line's options (a field without one at its
    default)."""
    return scene.make_params(**{k: getattr(a, k) for k in scene.DEFAULTS if hasattr(a, k)})


def setup_of(cls, a):
    """The scene's Setup from a command line's options (a field without one at its
    default)."""
    fields = dataclasses.fields(cls.Setup)
    return cls.Setup(**{f.name: getattr(a, f.name) for f in fields if hasattr(a, f.name)})


def seed_range(a) -> list[int]:
    """The seeds ``--seed S --seeds K`` name, S .. S+K-1.

    Raises:
      ValueError: naming ``--seed`` if S < 0.
    """
    from . import _checks

    _checks.integer("--seed", a.seed, lo=0)
    return list(range(a.seed, a.seed + a.seeds))


def solver_options(p, cls, names=None, default=None, only=None, solver_help=None) -> tuple:
    """``--solver`` (one of ``names``, default the solvers scene class ``cls`` offers) and
    each option of those solvers that acts in the scene (``only``: just these), once, with
    the solvers it belongs to and each one's default in its help line.

    Returns:
      the option names added (what :func:`solver_of` reads).
    """
    from . import solvers

    names = tuple(names or solvers.offered(cls))
    default = cls.default_solver if default is None else default
    text = "; ".join(f"{n}: {solvers.SOLVERS[n].summary}" for n in names)
    p.add_argument("--solver", choices=names, default=default, help=solver_help or text)
    owners: dict[str, list] = {}
    for n in names:
        for opt in solvers.SOLVERS[n].options_for(cls):
            if only is None or opt in only:
                owners.setdefault(opt, []).append(n)
    for opt, who in owners.items():
        first = solvers.SOLVERS[who[0]]
        values = {solvers.SOLVERS[n].DEFAULTS[opt] for n in who}
        shown = values.pop() if len(values) == 1 else "the solver's"
        help_ = f"{', '.join(who)}: {first.HELP[opt]} (default {shown})"
        p.add_argument(flag(opt), type=float, default=None, help=help_)
    return tuple(owners)


def solver_of(cls, a, options: tuple):
    """The solver of a command line: ``--solver`` with the ``options`` given.

    Raises:
      ValueError: an option the solver does not have, or a bad value.
    """
    from . import solvers

    return solvers.make(a.solver, cls, **{k: getattr(a, k) for k in options})
