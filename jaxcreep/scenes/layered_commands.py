"""The layered scene's measurement commands (``Layered.commands``): ``jaxcreep rest-angle``,
the largest stable g_x/g_y of a deposited slope
(:func:`jaxcreep.scenes.layered_measurements.rest_angle`).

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
}
