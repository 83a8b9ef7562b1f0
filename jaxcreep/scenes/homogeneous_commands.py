"""The homogeneous scene's measurement commands (``Homogeneous.commands``): ``jaxcreep
critical-stress``, sigma_c from above by the descending-stress protocol
(:func:`jaxcreep.scenes.homogeneous_measurements.critical_stress`).

The command line adds the scene's options (structure, Params, Setup) to each command's
parser; :data:`COMMANDS` gives the rest.
"""

from __future__ import annotations

import argparse
import time

from .. import options as cli_options
from .homogeneous_views import CLI_DEFAULTS


def _options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="seed of the packing")
    p.add_argument("--sigma-start", type=float, default=0.02, help="first (flowing) stress")
    p.add_argument("--sigma-step", type=float, default=0.0005, help="stress decrement")
    from ..physics.homogeneous import DESCENT_SOLVERS
    from .homogeneous import Homogeneous

    options = cli_options.solver_options(
        p,
        Homogeneous,
        names=DESCENT_SOLVERS,
        default="fire",
        only=("shift_step", "move_tol"),
        solver_help="fire: each stress relaxed by FIRE on disks and shift; slow-shift or "
        "quasistatic: by that solver's hold (the shift moved to sigma_m = sigma through "
        "adiabatic disks; quasistatic with coarser moves and loose relaxations between them)",
    )
    p.set_defaults(solver_options=options)


def _critical_stress(a: argparse.Namespace) -> None:
    """Prepare the seed's packing, descend in stress, print each level and sigma_c."""
    from ..status import describe
    from .homogeneous import Homogeneous
    from .homogeneous_measurements import critical_stress

    scene = cli_options.scene_of(Homogeneous, a)
    params = cli_options.params_of(scene, a)
    t0 = time.perf_counter()
    prep = scene.prepare(a.seed, params, cli_options.setup_of(Homogeneous, a))
    print(
        f"prepared N={a.n}, l={float(prep.packing.lengths[0]):.2f} in "
        f"{time.perf_counter() - t0:.1f} s"
    )

    def report(sigma, status, strain, steps):
        state_txt = "arrested" if status == 0 else describe(status).split(" (")[0]
        print(f"  sigma={sigma:.5f}: {state_txt}, strain={strain:.4f}, steps={steps}", flush=True)

    res = critical_stress(
        scene,
        prep.packing,
        prep.state,
        prep.nb,
        a.sigma_start,
        a.sigma_step,
        params,
        progress=report,
        solver=cli_options.solver_of(Homogeneous, a, a.solver_options),
    )
    print(f"time {time.perf_counter() - t0:.1f} s")
    print(f"p = {res.pressure:.6g}")
    print(f"sigma_c = {res.sigma_c:.6g}")


def _sensitivity_options(p: argparse.ArgumentParser) -> None:
    from .homogeneous import Homogeneous

    run = CLI_DEFAULTS["run"]
    p.add_argument(
        "--estimator",
        choices=tuple(Homogeneous.gradients),
        default="factorial",
        help="factorial: both derivatives of the creep rate from runs at the four corners "
        "(sigma +- h, Delta +- k) on common packings, with the steps halved as a check; "
        "central: central differences, one pair of runs per parameter; restarts: the rate's "
        "response over the first cycles after a change, from states along one run per seed; "
        "implicit: the elastic response of one equilibrium; pathwise: one trajectory's "
        "derivative (docs/sensitivity.md)",
    )
    p.add_argument("--n", type=int, default=run["n"], help="number of disks")
    p.add_argument("--sigma", type=float, default=run["sigma"], help="applied shear stress")
    p.add_argument("--delta", type=float, default=run["delta"], help="breathing amplitude Delta")
    p.add_argument("--h-sigma", type=float, help="half step in sigma "
                   "(default: 10 %% of sigma)")  # fmt: skip
    p.add_argument("--h-delta", type=float, help="half step in Delta "
                   "(default: 10 %% of Delta)")  # fmt: skip
    p.add_argument("--h-packing-fraction", type=float, help="factorial, central: also the "
                   "derivative in the packing fraction (a property of the material) at this "
                   "half step, two more runs per seed (default: not taken)")  # fmt: skip
    p.add_argument("--seeds", type=int, default=8, help="K: seeds S .. S+K-1 (not implicit, "
                   "pathwise)")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="S: the first seed (more seeds "
                   "for an earlier call: S past its last); implicit, pathwise: the "
                   "packing")  # fmt: skip
    p.add_argument(
        "--cycles",
        type=int,
        default=4,
        help="factorial, central: counted cycles of each run; restarts: cycles after each "
        "restart; "
        "pathwise: cycles differentiated through",
    )
    p.add_argument(
        "--transient",
        type=int,
        default=2,
        help="factorial, central: cycles left out of each run; restarts: cycles before the "
        "first state",
    )
    p.add_argument("--samples", type=int, default=4, help="restarts: states taken per seed")
    p.add_argument("--spacing", type=int, default=2, help="restarts: cycles between the states")
    p.add_argument("--no-check", action="store_true", help="skip the halved steps "
                   "(not implicit, pathwise)")  # fmt: skip
    p.add_argument("--increments", type=int, default=20, help="increments per half cycle")
    p.add_argument("--steps", type=int, default=2000, help="pathwise: FIRE steps per increment")
    p.add_argument(
        "--out",
        default="sensitivity",
        help="folder of the sweep files, created if missing (a rerun reads them back; not "
        "implicit, pathwise)",
    )
    p.add_argument(
        "--cpu-devices",
        type=int,
        default=0,
        help="CPU devices to shard the runs over (0: one per core; not implicit, pathwise)",
    )
    p.add_argument("--force-tol", type=float, default=1e-8, help="force and stress tolerance")
    p.add_argument("--max-steps", type=int, default=100_000, help="FIRE steps per relaxation")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _sensitivity(a: argparse.Namespace) -> None:
    """The gradient of delta eps by the estimator asked for, printed with its cost."""
    from .. import protocol, sensitivity
    from ..status import SimulationError
    from .homogeneous import Homogeneous

    scene = Homogeneous(n=a.n, increments=a.increments, max_steps=a.max_steps)
    tol = dict(force_tol=a.force_tol, stress_tol=a.force_tol)
    t0 = time.perf_counter()
    if a.estimator in sensitivity.ESTIMATORS:
        at = dict(sigma=a.sigma, delta=a.delta)
        steps = sensitivity.steps_of(scene, at, {"sigma": a.h_sigma, "delta": a.h_delta})
        if a.h_packing_fraction is not None:
            steps["packing_fraction"] = a.h_packing_fraction
        extra: dict = dict(cycles=a.cycles, transient=a.transient)
        if a.estimator == "restarts":
            extra = dict(cycles=a.cycles, states=(a.transient, a.samples, a.spacing))
        g = sensitivity.gradient(
            scene, a.out, at, steps, a.estimator, cli_options.seed_range(a),
            check=not a.no_check, base=tol, progress=not a.quiet, **extra,
        )  # fmt: skip
        print("\n".join(sensitivity.report(g)[:-1]))
    else:
        params = scene.make_params(sigma=a.sigma, delta=a.delta, **tol)
        prep = scene.prepare(a.seed, params)
        state, nb, *_, status = protocol.relax_state(
            scene, prep.state, prep.packing, params, prep.nb
        )
        if status:
            raise SimulationError(status, f"relaxation at sigma = {a.sigma}")
        if a.estimator == "implicit":
            g = sensitivity.implicit(scene, state, nb, prep.packing, params, phase=0.0)
        else:
            g = sensitivity.pathwise(scene, state, nb, prep.packing, params, a.cycles, a.steps)
    print(f"time {time.perf_counter() - t0:.1f} s")
    print(g)


#: ``{command: Command}``.
COMMANDS = {
    "critical-stress": cli_options.Command(
        "sigma_c of one packing: the stress lowered from flow in steps until the shift "
        "arrests (the paper's descending protocol); prints each level and sigma_c",
        _options,
        _critical_stress,
        # The descent sets sigma itself, holds the box square and measures nothing else.
        unused=(
            "sigma",
            "delta",
            "increments",
            "direction",
            "critical",
            "critical_start",
            "critical_step",
            "critical_solver",
            "from_above",
        ),
    ),
    "sensitivity": cli_options.Command(
        "d(delta eps)/d(sigma, Delta) with standard errors and a check of the step: a "
        "factorial stencil of runs by default, or one of four other estimators",
        _sensitivity_options,
        _sensitivity,
        scene_options=False,
    ),
}
