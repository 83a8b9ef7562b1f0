"""The ``jaxcreep`` command line.

One subcommand per scene (a single run), ``sweep --scene S`` (a grid of
points), the scene-specific measurements (``critical-stress``,
``rest-angle``), ``sensitivity`` and ``plot``. The run and sweep options are
made from the scene's own fields (its structure, Params and Setup, with the
scene's help lines and defaults), so a new scene or a new parameter needs no
change here. Every value is validated; a bad one exits with status 2 and a
message naming it and its allowed range.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import functools
import importlib
import json
import os
import sys
import time
from pathlib import Path

from . import options

# Options every run and sweep has: name -> (type, help).
_RUN = dict(
    cycles=(int, "breathing cycles"),
    chunk=(int, "cycles per checkpoint (and per compiled chunk)"),
    transient=(int, "cycles left out of the summary"),
)


def _shared_defaults(cls) -> dict:
    """The scene's command-line defaults every command of it shares: those of its ``run``
    (``CLI_DEFAULTS["run"]``) that are neither a sweep's grid parameters nor run options
    (``n``; for the layered scene also ``gy``), so that ``sweep``, ``critical-stress``,
    ``rest-angle`` and ``sensitivity`` run the system the scene's own command runs."""
    skip = {*cls.grid_names, *_RUN}
    return {k: v for k, v in _views(cls).CLI_DEFAULTS["run"].items() if k not in skip}


def _views(cls):
    from .scene import views_of

    return views_of(cls)


def _x64():
    """float64 is the reference precision; float32 cannot reach the default tolerances."""
    import jax

    jax.config.update("jax_enable_x64", True)


def _scene_options(p, cls, defaults: dict, lists=(), unused=()):
    """Options for the scene's plain structure, Params and Setup fields (``lists``: as value
    lists; ``unused``: left out), with the help lines of its views."""
    from .scene import plain_fields

    help_ = _views(cls).HELP
    fields = {f.name: f for f in dataclasses.fields(cls)}
    for name, kind in plain_fields(cls).items():
        if name in unused:
            continue
        default = defaults.get(name, fields[name].default)
        extra = {"choices": cls.CHOICES[name]} if name in cls.CHOICES else {}
        p.add_argument(options.flag(name), type=kind, default=default, help=help_[name], **extra)
    for name, value in cls.DEFAULTS.items():
        if name in unused:
            continue
        default = defaults.get(name, value)
        if name in lists:
            p.add_argument(
                options.flag(name),
                default=str(default),
                help=help_[name] + ": a,b,c or start:stop:count",
            )
        else:
            p.add_argument(options.flag(name), type=float, default=default, help=help_[name])
    for f in dataclasses.fields(cls.Setup):
        if f.name in unused:
            continue
        default = defaults.get(f.name, f.default)
        if f.type in ("bool", bool):
            p.add_argument(options.flag(f.name), action="store_true", help=help_[f.name])
        else:
            p.add_argument(
                options.flag(f.name), type=type(f.default), default=default, help=help_[f.name]
            )


def _run_options(p, cls, defaults: dict):
    from .settings import RunSettings

    for name, (kind, text) in _RUN.items():
        if name == "transient":
            text += f" (default: {defaults[name]}, or cycles - 1 if fewer)"
            p.add_argument(options.flag(name), type=kind, default=None, help=text)
        else:
            p.add_argument(options.flag(name), type=kind, default=defaults[name], help=text)
    p.add_argument("--out", required=True, help="HDF5 file (resumed if it exists)")
    p.set_defaults(solver_options=options.solver_options(p, cls))
    p.add_argument(
        "--allow-kernel-change",
        action="store_true",
        help="resume a file written with the other kernels (compiled or XLA); the resumed run "
        "then does not repeat an uninterrupted one bit for bit",
    )
    p.add_argument(
        "--integrate-repeats",
        action="store_true",
        help="integrate every cycle of a point whose state repeats exactly after a chunk "
        "(by default its later cycles are copied from the repeating chunk: the same numbers)",
    )
    p.add_argument(
        "--repeat-tol",
        type=float,
        default=RunSettings.repeat_tol,
        help="largest change of a disk's position over a chunk (r_min) that counts as none",
    )
    p.add_argument(
        "--preparations",
        metavar="DIR",
        help="folder of prepared packings: each seed's preparation (and descent from above) "
        "is read from there where it was made with the same inputs, else made and written "
        "there (default: none, every seed prepared anew)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _settings_of(cls, a, kind: str):
    """The run settings of a ``run`` or ``sweep`` command line: cycles, chunk, the
    ``--transient`` given (or the scene's default capped at cycles - 1), the solver and its
    options, progress, the kernel-change permission, the repeat handling and the store of
    preparations."""
    from .settings import RunSettings

    transient = a.transient
    if transient is None:
        transient = max(0, min(_views(cls).CLI_DEFAULTS[kind]["transient"], a.cycles - 1))
    return RunSettings(
        cycles=a.cycles,
        chunk=a.chunk,
        transient=transient,
        solver=options.solver_of(cls, a, a.solver_options),
        progress=not a.quiet,
        allow_kernel_change=a.allow_kernel_change,
        stop_repeats=not a.integrate_repeats,
        repeat_tol=a.repeat_tol,
        preparations=a.preparations,
    )


def _cmd_run(cls, a):
    _x64()
    from . import runner

    scene = options.scene_of(cls, a)
    params = {k: getattr(a, k) for k in cls.DEFAULTS}
    t0 = time.perf_counter()
    res = runner.run(
        scene, a.out, a.seed, options.setup_of(cls, a), _settings_of(cls, a, "run"), **params
    )
    print(f"wrote {res['path']} in {time.perf_counter() - t0:.1f} s")
    for line in _views(cls).report(res):
        print(line)


def _cpu_devices(count):
    """One CPU device per core (or ``count``), set before the XLA backend starts.

    Raises:
      ValueError: if ``XLA_FLAGS`` already sets another device count (it would win).
    """
    from ._checks import integer

    cores = integer("cpu_devices", count, lo=0) or os.cpu_count() or 1
    flags = os.environ.get("XLA_FLAGS", "")
    key = "--xla_force_host_platform_device_count="
    if key in flags:
        given = int(flags.split(key)[1].split()[0])
        if count and given != cores:
            raise ValueError(
                f"cpu_devices = {cores} conflicts with XLA_FLAGS, which sets {given} CPU "
                "devices: unset that flag or drop --cpu-devices"
            )
        return
    os.environ["XLA_FLAGS"] = f"{flags} {key}{cores}"


def _before_backend(argv) -> None:
    """What must happen before the XLA backend starts (importing jax-md starts it): the CPU
    device count, and ``jax.distributed.initialize`` for several processes."""
    if argv[:1] not in (["sweep"], ["sensitivity"]):
        return
    p = argparse.ArgumentParser(add_help=False)
    p.add_argument("--cpu-devices", type=int, default=0)
    p.add_argument("--distributed", action="store_true")
    p.add_argument("--coordinator")
    p.add_argument("--num-processes", type=int)
    p.add_argument("--process-id", type=int)
    a, _ = p.parse_known_args(argv[1:])
    _cpu_devices(a.cpu_devices)
    if a.coordinator or a.distributed:
        import jax

        jax.distributed.initialize(a.coordinator, a.num_processes, a.process_id)


def _cmd_sweep(cls, a):
    _x64()
    from . import sweep
    from .status import describe

    scene = options.scene_of(cls, a)
    values = {k: getattr(a, k) for k in cls.DEFAULTS}
    for k in cls.grid_names:
        values[k] = sweep.parse_values(values[k], k)
    t0 = time.perf_counter()
    res = sweep.run(
        scene, a.out, a.seeds, options.setup_of(cls, a), _settings_of(cls, a, "sweep"), **values
    )
    print(f"wrote {res['path']} in {time.perf_counter() - t0:.1f} s")
    g = res["grid"]
    scalars = [k for k, v in res["summary"].items() if v.ndim == 1 and v.shape[0] == len(g.seed)]
    print(" ".join(f"{k:>10}" for k in ["seed", *cls.grid_names, *scalars]) + "  status")
    for i in range(len(g.seed)):
        code = int(res["status"][i])
        text = "ok" if code == 0 else describe(code).split(" (")[0]
        if res["repeat_cycle"][i] >= 0:
            text += f", repeats from cycle {int(res['repeat_cycle'][i])}"
        cells = [f"{int(g.seed[i]):>10d}", *(f"{g.params[k][i]:>10.5g}" for k in cls.grid_names)]
        cells += [f"{res['summary'][k][i]:>10.4g}" for k in scalars]
        print(" ".join(cells) + f"  {text}")
    for name, v in res["seeds"].items():
        print(f"{name} per seed: {', '.join(f'{x:.5g}' for x in v)}")


def _cmd_plot(a):
    from . import io
    from .scenes import from_attrs

    runs = [io.read(f) for f in a.files]
    scenes = {attrs.get("scene") for attrs, _ in runs}
    if len(scenes) != 1:
        raise ValueError(
            f"files must hold runs of one scene; got scenes {sorted(map(str, scenes))}"
        )
    if a.scale is not None:
        from ._checks import positive

        positive("scale", a.scale)
    fig = _views(type(from_attrs(runs[0][0]))).figure(runs, cycle=a.cycle, scale=a.scale)
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")


def _cmd_export(a):
    from .export import export

    export(a.file, a.out, a.format, a.cycle)
    print(f"wrote {a.out}")


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each option's default after its help line, once: not for a required option, nor for
    one whose default is None (its help line says what happens when it is not given)."""

    def _get_help_string(self, action):
        if action.required or action.default is None:
            return action.help
        return super()._get_help_string(action)


_FMT = _Formatter

#: What ``jaxcreep --help`` says the program is.
DESCRIPTION = (
    "Granular creep under breathing cycles (E. A. Jagla's model): soft polydisperse disks "
    "that swell and shrink, in a sheared periodic box (homogeneous) or on a slope "
    "(layered). Each scene's command makes one run into an HDF5 file, resumable; sweep "
    "runs a grid of points; critical-stress, rest-angle and sensitivity measure; plot and "
    "export read the files. 'jaxcreep COMMAND --help' lists a command's options."
)


def _add_scene_commands(sub) -> None:
    """One command per scene: a single run."""
    from .scenes import SCENES

    for name, cls in SCENES.items():
        text = _views(cls).SUMMARY
        s = sub.add_parser(name, help=text, description=text, formatter_class=_FMT)
        defaults = _views(cls).CLI_DEFAULTS["run"]
        _scene_options(s, cls, defaults)
        s.add_argument("--seed", type=int, default=0, help="seed of the packing")
        _run_options(s, cls, defaults)
        s.set_defaults(func=lambda a, cls=cls: _cmd_run(cls, a))


def _add_sweep(sub, sweep_scene: str) -> None:
    """``sweep``, with the options of ``sweep_scene``."""
    from .scenes import SCENES

    cls = SCENES[sweep_scene]
    w = sub.add_parser(
        "sweep",
        help="a grid of points as one vmapped, sharded batch (--scene S --help: its options)",
        formatter_class=_FMT,
    )
    w.add_argument("--scene", choices=sorted(SCENES), default="homogeneous", help="the scene")
    defaults = _views(cls).CLI_DEFAULTS["sweep"]
    _scene_options(w, cls, dict(_shared_defaults(cls), **defaults), lists=cls.grid_names)
    w.add_argument("--seeds", type=int, default=1, help="seeds 0 .. K-1 per point")
    _run_options(w, cls, defaults)
    w.add_argument(
        "--distributed",
        action="store_true",
        help="multi-host: jax.distributed.initialize() detects the cluster (SLURM, ...)",
    )
    w.add_argument("--coordinator", help="multi-host by hand: host:port of process 0")
    w.add_argument("--num-processes", type=int, help="multi-host by hand: number of processes")
    w.add_argument("--process-id", type=int, help="multi-host by hand: this process's rank")
    w.add_argument(
        "--cpu-devices",
        type=int,
        default=0,
        help="CPU devices to shard the points over (0: one per core)",
    )
    w.set_defaults(func=lambda a, cls=cls: _cmd_sweep(cls, a))


def _run_measurement(run, a) -> None:
    _x64()
    run(a)


def _add_measurements(sub) -> None:
    """Each scene's measurement commands (``Scene.commands``: a module whose ``COMMANDS``
    maps a command to its :class:`jaxcreep.options.Command`), with the scene's options."""
    from .scenes import SCENES

    for cls in SCENES.values():
        if cls.commands is None:
            continue
        for name, command in importlib.import_module(cls.commands).COMMANDS.items():
            c = sub.add_parser(name, help=command.help, formatter_class=_FMT)
            if command.scene_options:
                _scene_options(c, cls, _shared_defaults(cls), unused=command.unused)
            command.add_options(c)
            c.set_defaults(func=functools.partial(_run_measurement, command.run))


def _add_plot(sub) -> None:
    """``plot``: a figure from result files."""
    q = sub.add_parser("plot", help="figure from result files", formatter_class=_FMT)
    q.add_argument("files", nargs="+", help="one run or sweep file, or layered runs to overlay")
    q.add_argument("--out", required=True, help="PNG path")
    q.add_argument("--cycle", type=int, default=None, help="cycle of the displacement field")
    q.add_argument(
        "--scale",
        type=float,
        default=None,
        help="displacement magnification (default: 1 homogeneous, 10 layered)",
    )
    q.set_defaults(func=_cmd_plot)


def _add_export(sub) -> None:
    """``export``: a configuration to LAMMPS or OVITO."""
    from .export import FORMATS, XYZ_SUFFIXES

    e = sub.add_parser(
        "export",
        help="a configuration to LAMMPS (data file) or OVITO (extxyz)",
        formatter_class=_FMT,
    )
    e.add_argument("file", help="a single run's file")
    e.add_argument(
        "--format",
        choices=FORMATS,
        default=None,
        help="lammps-data: atom_style sphere, 2D, triclinic; extxyz: extended XYZ; not given: "
        f"extxyz for an --out ending in {' or '.join(XYZ_SUFFIXES)}, lammps-data otherwise",
    )
    e.add_argument(
        "--cycle",
        type=int,
        default=None,
        help="the end of this cycle (0: after loading); default the last checkpoint",
    )
    e.add_argument("--out", required=True, help="output path")
    e.set_defaults(func=_cmd_export)


def build_parser(sweep_scene: str = "homogeneous") -> argparse.ArgumentParser:
    """The parser; ``sweep_scene`` chooses the options of ``sweep`` (its ``--scene``)."""
    p = argparse.ArgumentParser(prog="jaxcreep", description=DESCRIPTION, formatter_class=_FMT)
    sub = p.add_subparsers(dest="command", required=True)
    _add_scene_commands(sub)
    _add_sweep(sub, sweep_scene)
    _add_measurements(sub)
    _add_plot(sub)
    _add_export(sub)
    return p


def _sweep_scene(argv) -> str:
    """The ``--scene`` of a ``sweep`` command line (its options depend on it)."""
    for i, arg in enumerate(argv):
        if arg == "--scene" and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith("--scene="):
            return arg.split("=", 1)[1]
    return "homogeneous"


#: The argparse actions a parser's spec holds, by the ``action`` that makes each.
_ACTIONS = {argparse._StoreAction: "store", argparse._StoreTrueAction: "store_true"}
_TYPES = {"int": int, "float": float, "str": str}
_TYPE_NAMES: dict[object, str] = {kind: name for name, kind in _TYPES.items()}


def _spec_of(parser: argparse.ArgumentParser) -> dict:
    """A parser as plain values (its options, and its subcommands' parsers), from which
    :func:`_parser_of` makes one that reads the same command lines and prints the same help,
    without the scenes and solvers (so without JAX) behind it."""
    spec: dict = dict(prog=parser.prog, description=parser.description, args=[], commands=None)
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            helps = {c.dest: c.help for c in a._choices_actions}
            spec["commands"] = [
                dict(name=name, help=helps[name], parser=_spec_of(sub))
                for name, sub in a.choices.items()
            ]
        elif type(a) in _ACTIONS:
            spec["args"].append(
                dict(
                    flags=a.option_strings,
                    dest=a.dest,
                    action=_ACTIONS[type(a)],
                    type=None if a.type is None else _TYPE_NAMES[a.type],
                    default=a.default,
                    help=a.help,
                    choices=None if a.choices is None else list(a.choices),
                    required=a.required,
                    nargs=a.nargs,
                    metavar=a.metavar,
                )
            )
    return spec


def _parser_of(spec: dict, sub=None) -> argparse.ArgumentParser:
    """The parser of a :func:`_spec_of` spec (``sub``: made as a subcommand of it)."""
    made = dict(description=spec["description"], formatter_class=_FMT)
    p = argparse.ArgumentParser(prog=spec["prog"], **made) if sub is None else sub
    for a in spec["args"]:
        kw = dict(dest=a["dest"], help=a["help"], required=a["required"], action=a["action"])
        if a["action"] == "store":
            kw.update(default=a["default"], choices=a["choices"], nargs=a["nargs"])
            kw.update(metavar=a["metavar"])
            kw.update(type=_TYPES[a["type"]] if a["type"] else None)
        if not a["flags"]:
            kw.pop("required")
            kw.pop("dest")
            p.add_argument(a["dest"], **kw)
        else:
            p.add_argument(*a["flags"], **kw)
    if spec["commands"] is not None:
        subs = p.add_subparsers(dest="command", required=True)
        for c in spec["commands"]:
            made = dict(help=c["help"], formatter_class=_FMT, prog=c["parser"]["prog"])
            made.update(description=c["parser"]["description"])
            _parser_of(c["parser"], subs.add_parser(c["name"], **made))
    return p


def _spec_path(sweep_scene: str) -> Path:
    from ._cache import cache_dir, sources_digest

    return cache_dir() / f"cli-{sweep_scene}-{sources_digest()}.json"


def _cached_parser(sweep_scene: str) -> argparse.ArgumentParser | None:
    """The parser from the spec cached by an earlier run of these sources, or None: none
    cached yet, or solvers already loaded in this process (one registered here, as a test's,
    is not in the cache)."""
    if "jaxcreep.solver" in sys.modules:
        return None
    try:
        return _parser_of(json.loads(_spec_path(sweep_scene).read_text()))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _cache_parsers(parser: argparse.ArgumentParser, sweep_scene: str) -> None:
    """Write the spec of ``parser`` (built for ``sweep_scene``) and of the parsers for the
    other scenes' ``sweep`` where :func:`_cached_parser` reads them, atomically; a cache that
    cannot be written is skipped (the next command builds its parser again)."""
    from .scenes import SCENES
    from .solver import SOLVERS

    if any(not s.__module__.startswith("jaxcreep.") for s in SOLVERS.values()):
        return  # a solver registered in this process only: the cache is the package's own
    for name in SCENES:
        path = _spec_path(name)
        if path.exists():
            continue
        spec = _spec_of(parser if name == sweep_scene else build_parser(name))
        tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        try:
            tmp.write_text(json.dumps(spec))
            os.replace(tmp, path)
        except OSError:
            tmp.unlink(missing_ok=True)


def _parse(parser: argparse.ArgumentParser, argv) -> argparse.Namespace:
    """``parser.parse_args(argv)``, but an option the command does not have is reported
    with the command's own usage and the nearest of its options (exit status 2)."""
    args, extra = parser.parse_known_args(argv)
    if extra:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        command = sub.choices[args.command]
        known = [s for a in command._actions for s in a.option_strings]
        hints = [difflib.get_close_matches(x.split("=")[0], known, n=1) for x in extra]
        near = [
            f"{x} (did you mean {h[0]}?)" if h else x for x, h in zip(extra, hints, strict=True)
        ]
        command.error(f"unrecognized arguments: {' '.join(near)}")
    return args


def _flow_hint(args, error) -> str | None:
    """For a run or sweep that flowed: the scene's :data:`FLOW_HINT` (where its yield point
    is and how to measure it), with the command line's ``--n`` and ``--seed``."""
    from .scenes import SCENES
    from .status import SimulationError, Status

    if not isinstance(error, SimulationError) or not error.code & Status.FLOWING:
        return None
    name = args.command if args.command in SCENES else getattr(args, "scene", None)
    if name not in SCENES:
        return None
    n, seed = getattr(args, "n", "N"), getattr(args, "seed", 0)
    return _views(SCENES[name]).FLOW_HINT.format(n=n, seed=seed)


def main(argv=None) -> int:
    """Entry point of the ``jaxcreep`` console script.

    The command line is read first by the parser cached by an earlier run (no JAX import:
    ``--help`` and a wrong option answer at once), then, to run, by the one built from the
    scenes and solvers."""
    argv = sys.argv[1:] if argv is None else list(argv)
    scene = _sweep_scene(argv) if argv[:1] == ["sweep"] else "homogeneous"
    cached = _cached_parser(scene) if scene.isidentifier() else None
    if cached is not None:
        _parse(cached, argv)
    try:
        _before_backend(argv)
    except ValueError as e:
        print(f"jaxcreep {argv[0]}: error: {e}", file=sys.stderr)
        return 2
    from .scenes import SCENES

    scene = scene if scene in SCENES else "homogeneous"
    parser = build_parser(scene)
    _cache_parsers(parser, scene)
    args = _parse(parser, argv)
    try:
        args.func(args)
    except ValueError as e:  # a bad value, an incompatible or unusable file
        print(f"jaxcreep {args.command}: error: {e}", file=sys.stderr)
        return 2
    except (RuntimeError, ArithmeticError, OSError) as e:  # a failure while it ran
        print(f"jaxcreep {args.command}: failed: {e}", file=sys.stderr)
        hint = _flow_hint(args, e)
        if hint:
            print(f"jaxcreep {args.command}: {hint}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(
            f"jaxcreep {args.command}: interrupted; the last checkpoint is kept: run the same "
            "command again to resume",
            file=sys.stderr,
        )
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
