"""The layered scene's measurement commands (``Layered.commands``): ``jaxcreep rest-angle``,
the largest stable g_x/g_y of a deposited slope
(:func:`jaxcreep.scenes.layered_measurements.rest_angle`), and ``jaxcreep slope-sensitivity``,
the derivatives of the surface advance per cycle (:func:`jaxcreep.sensitivity.gradient`).

The command line adds the scene's options (structure, Params, Setup) to each command's
parser; :data:`COMMANDS` gives the rest.
"""

from __future__ import annotations

import argparse
import time

from .. import options as cli_options


def _options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="seed of the deposit")
    p.add_argument("--step", type=float, default=0.005, help="increment of gx/gy")
    p.add_argument("--max-ratio", type=float, default=0.5, help="largest gx/gy tried")
    from .layered import Layered

    options = cli_options.solver_options(
        p,
        Layered,
        names=("fire", "overdamped"),
        default="fire",
        only=("dt", "hold"),
        solver_help="fire: FIRE relaxes each ratio; overdamped: each ratio held under the "
        "paper's dynamics until nothing moves (at most --hold time units: reaching it is "
        "unstable)",
    )
    p.set_defaults(solver_options=options)


def _rest_angle(a: argparse.Namespace) -> None:
    """Deposit the seed's slope, tilt it step by step, print each ratio and the rest angle."""
    from ..status import describe
    from .layered import Layered
    from .layered_measurements import rest_angle

    scene = cli_options.scene_of(Layered, a)
    params = cli_options.params_of(scene, a)
    t0 = time.perf_counter()
    prep = scene.prepare(a.seed, params, cli_options.setup_of(Layered, a))
    print(f"deposited N={a.n} on lx={a.lx} in {time.perf_counter() - t0:.1f} s")

    def report(ratio, status, steps):
        text = "stable" if status == 0 else describe(status).split(" (")[0]
        print(f"  gx/gy={ratio:.4f}: {text}, steps={steps}", flush=True)

    solver = cli_options.solver_of(Layered, a, a.solver_options)
    res = rest_angle(
        scene,
        prep.packing,
        prep.state,
        prep.nb,
        a.gy,
        a.step,
        a.max_ratio,
        params,
        report,
        solver,
    )
    print(f"time {time.perf_counter() - t0:.1f} s")
    if res.flowed:
        print(f"gx_over_gy = {res.gx_over_gy:.6g}")
    else:
        print(f"gx_over_gy >= {res.gx_over_gy:.6g} (the slope never flowed up to that ratio)")


def _sensitivity_options(p: argparse.ArgumentParser) -> None:
    from .layered import Layered
    from .layered_views import CLI_DEFAULTS

    run = CLI_DEFAULTS["run"]
    p.set_defaults(**{k: run[k] for k in Layered.grid_names if k in run})  # the run's point
    p.add_argument("--wrt", default=",".join(Layered.grid_names),
                   help="the parameters to differentiate, comma-separated")  # fmt: skip
    for name in Layered.grid_names:
        p.add_argument(f"--h-{name}", type=float,
                       help=f"half step in {name} (default: 10 %% of its value)")  # fmt: skip
    p.add_argument(
        "--estimator",
        choices=("factorial", "central"),
        default="factorial",
        help="factorial: every derivative from the runs at the 2^P corners on common "
        "deposits; central: a pair of runs per parameter (docs/sensitivity.md)",
    )
    p.add_argument("--seeds", type=int, default=8, help="K: seeds S .. S+K-1")
    p.add_argument("--seed", type=int, default=0, help="S: the first seed (more seeds for an "
                   "earlier call: S past its last)")  # fmt: skip
    p.add_argument("--cycles", type=int, default=4, help="counted cycles of each run")
    p.add_argument("--transient", type=int, default=2, help="cycles left out of each run")
    p.add_argument("--no-check", action="store_true", help="skip the halved steps")
    p.add_argument("--out", default="slope-sensitivity", help="folder of the sweep files, "
                   "created if missing (a rerun reads them back)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def gradient_of(a: argparse.Namespace):
    """The :func:`jaxcreep.sensitivity.gradient` of a ``slope-sensitivity`` command line
    (``a``, its parsed options): at its point and steps, on its seeds, with its check."""
    from .. import _checks, sensitivity
    from .layered import Layered

    names = [k.strip() for k in a.wrt.split(",") if k.strip()]
    for name in names:
        _checks.choice("--wrt", name, Layered.grid_names)
    scene = cli_options.scene_of(Layered, a)
    at = {k: getattr(a, k) for k in Layered.grid_names}
    steps = sensitivity.steps_of(scene, at, {k: getattr(a, f"h_{k}") for k in names})
    base = {k: getattr(a, k) for k in Layered.DEFAULTS if k not in Layered.grid_names}
    return sensitivity.gradient(
        scene, a.out, at, steps, a.estimator, cli_options.seed_range(a), check=not a.no_check,
        base=base, setup=cli_options.setup_of(Layered, a), progress=not a.quiet,
        cycles=a.cycles, transient=a.transient,
    )  # fmt: skip


def _sensitivity(a: argparse.Namespace) -> None:
    """The gradient of the surface advance per cycle, printed with its check and cost."""
    from .. import sensitivity

    print("\n".join(sensitivity.report(gradient_of(a))))


#: ``{command: Command}``.
COMMANDS = {
    "rest-angle": cli_options.Command(
        "the rest angle of one deposited slope: g_x / g_y raised in steps until it flows; "
        "prints each ratio and the largest stable one",
        _options,
        _rest_angle,
        # The tilt sets gx itself, without breathing and without a creep profile.
        unused=("gx", "delta0", "y0", "increments", "bin_width"),
    ),
    "slope-sensitivity": cli_options.Command(
        "d(surface advance per cycle)/d(g_x, Delta_0, y_0) with standard errors and a check "
        "of the step, at the layered run's point by default",
        _sensitivity_options,
        _sensitivity,
    ),
}
