"""The homogeneous scene's measurement commands (``Homogeneous.commands``): ``jaxcreep
critical-stress``, sigma_c from above by the descending-stress protocol
(:func:`jaxcreep.scenes.homogeneous_measurements.critical_stress`).

The command line adds the scene's options (structure, Params, Setup) to each command's
parser; :data:`COMMANDS` gives the rest.
"""

from __future__ import annotations

import argparse
import time

from .. import cli


def _options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="seed of the packing")
    p.add_argument("--sigma-start", type=float, default=0.02, help="first (flowing) stress")
    p.add_argument("--sigma-step", type=float, default=0.0005, help="stress decrement")
    p.add_argument(
        "--solver",
        choices=("fire", "slow-shift"),
        default="fire",
        help="fire: each stress relaxed by FIRE on disks and shift; slow-shift: by the "
        "slow-shift solver's hold (the paper's dynamics with the disks adiabatic)",
    )
    p.add_argument(
        "--shift-step",
        type=float,
        default=None,
        help="slow-shift: largest strain step of one move of the shift (default: the solver's)",
    )


def _critical_stress(a: argparse.Namespace) -> None:
    """Prepare the seed's packing, descend in stress, print each level and sigma_c."""
    from ..settings import dynamics_for
    from ..status import describe
    from .homogeneous import Homogeneous
    from .homogeneous_measurements import critical_stress

    scene = cli.scene_of(Homogeneous, a)
    params = scene.make_params(**{k: getattr(a, k) for k in Homogeneous.DEFAULTS})
    t0 = time.perf_counter()
    prep = scene.prepare(a.seed, params, Homogeneous.Setup(a.packing_fraction))
    print(
        f"prepared N={a.n}, l={float(prep.packing.lengths[0]):.2f} in "
        f"{time.perf_counter() - t0:.1f} s"
    )

    def report(sigma, status, strain, steps):
        state_txt = "arrested" if status == 0 else describe(status).split(" (")[0]
        print(f"  sigma={sigma:.5f}: {state_txt}, strain={strain:.4f}, steps={steps}", flush=True)

    slow = None
    if a.solver == "slow-shift":
        slow = dynamics_for("slow-shift", scene, shift_step=a.shift_step)
    res = critical_stress(
        scene,
        prep.packing,
        prep.state,
        prep.nb,
        a.sigma_start,
        a.sigma_step,
        params,
        progress=report,
        slow=slow,
    )
    print(f"time {time.perf_counter() - t0:.1f} s")
    print(f"p = {res.pressure:.6g}")
    print(f"sigma_c = {res.sigma_c:.6g}")


#: ``{command: Command}``.
COMMANDS = {
    "critical-stress": cli.Command(
        "sigma_c from above (descending stress)", _options, _critical_stress
    ),
}
