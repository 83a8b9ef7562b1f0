"""The ``jaxcreep`` command line."""

from __future__ import annotations

import argparse
import sys
import time


def _x64():
    """float64 is the reference precision; float32 cannot reach the default tolerances."""
    import jax

    jax.config.update("jax_enable_x64", True)


def _tolerances(p: argparse.ArgumentParser):
    p.add_argument("--force-tol", type=float, default=1e-8, help="max |F_i| at equilibrium")
    p.add_argument("--stress-tol", type=float, default=1e-8, help="max |sigma_m - sigma|")
    p.add_argument("--max-steps", type=int, default=100_000, help="FIRE steps per relaxation")
    p.add_argument(
        "--flow-strain",
        type=float,
        default=0.5,
        help="strain moved in one relaxation that counts as flowing",
    )


def _cmd_homogeneous(a):
    _x64()
    from . import runner
    from .scenes.homogeneous import HomogeneousConfig

    config = HomogeneousConfig(
        n=a.n, increments=a.increments, max_steps=a.max_steps, direction=a.direction
    )
    t0 = time.perf_counter()
    res = runner.homogeneous(
        a.out,
        n=a.n,
        sigma=a.sigma,
        delta=a.delta,
        cycles=a.cycles,
        seed=a.seed,
        chunk=a.chunk,
        packing_fraction=a.phi,
        config=config,
        progress=not a.quiet,
        force_tol=a.force_tol,
        stress_tol=a.stress_tol,
        flow_strain=a.flow_strain,
    )
    deps = res["deps"]
    skip = min(a.transient, len(deps) - 1)
    tail = deps[skip:]
    print(f"wrote {res['path']} in {time.perf_counter() - t0:.1f} s")
    print(f"strain: {res['strain'][0]:.5f} -> {res['strain'][-1]:.5f} over {len(deps)} cycles")
    print(
        f"deps per cycle (after {skip} transient cycles) = {tail.mean():.5g} "
        f"+- {tail.std(ddof=1) / len(tail) ** 0.5 if len(tail) > 1 else float('nan'):.2g}"
    )


def _cmd_critical(a):
    _x64()
    from .scenes import homogeneous as hom

    config = hom.HomogeneousConfig(n=a.n, max_steps=a.max_steps)
    params = hom.make_params(
        force_tol=a.force_tol,
        stress_tol=a.stress_tol,
        flow_strain=a.flow_strain,
    )
    t0 = time.perf_counter()
    packing, state, nb, config = hom.prepare(a.seed, a.n, config, a.phi, params=params)
    print(
        f"prepared N={a.n}, l={float(packing.lengths[0]):.2f} in {time.perf_counter() - t0:.1f} s"
    )

    def report(sigma, status, strain, steps):
        from .status import describe

        state_txt = "arrested" if status == 0 else describe(status).split(" (")[0]
        print(f"  sigma={sigma:.5f}: {state_txt}, strain={strain:.4f}, steps={steps}", flush=True)

    res = hom.critical_stress(
        packing, state, config, nb, a.sigma_start, a.sigma_step, params, progress=report
    )
    print(f"time {time.perf_counter() - t0:.1f} s")
    print(f"sigma_c = {res.sigma_c:.6g}")


def _cmd_plot(a):
    from . import io, plots

    attrs, data = io.read(a.file)
    if attrs.get("scene") != "homogeneous":
        raise SystemExit(f"plot: scene {attrs.get('scene')!r} is not supported yet")
    fig = plots.homogeneous_figure(attrs, data, cycle=a.cycle, scale=a.scale)
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")


def build_parser() -> argparse.ArgumentParser:
    from .disks import PAPER_PACKING_FRACTION

    p = argparse.ArgumentParser(prog="jaxcreep", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    h = sub.add_parser("homogeneous", help="breathing cycles in a Lees-Edwards box at fixed sigma")
    h.add_argument("--n", type=int, default=500, help="number of disks")
    h.add_argument("--sigma", type=float, default=0.007, help="applied shear stress")
    h.add_argument("--delta", type=float, default=0.06, help="breathing amplitude Delta")
    h.add_argument("--cycles", type=int, default=12)
    h.add_argument("--seed", type=int, default=0)
    h.add_argument("--out", required=True, help="HDF5 file (resumed if it exists)")
    h.add_argument("--increments", type=int, default=20, help="increments per half cycle")
    h.add_argument("--direction", choices=("compress_x", "stretch_x"), default="compress_x")
    h.add_argument("--chunk", type=int, default=4, help="cycles per checkpoint")
    h.add_argument("--transient", type=int, default=2, help="cycles left out of the mean")
    h.add_argument("--phi", type=float, default=PAPER_PACKING_FRACTION, help="packing fraction")
    h.add_argument("--quiet", action="store_true")
    _tolerances(h)
    h.set_defaults(func=_cmd_homogeneous)

    c = sub.add_parser("critical-stress", help="sigma_c from above (descending stress)")
    c.add_argument("--n", type=int, default=500)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--sigma-start", type=float, default=0.02)
    c.add_argument("--sigma-step", type=float, default=0.0005)
    c.add_argument("--phi", type=float, default=PAPER_PACKING_FRACTION)
    _tolerances(c)
    c.set_defaults(func=_cmd_critical)

    q = sub.add_parser("plot", help="figure from a result file")
    q.add_argument("file")
    q.add_argument("--out", required=True, help="PNG path")
    q.add_argument("--cycle", type=int, default=None, help="cycle of the displacement field")
    q.add_argument("--scale", type=float, default=1.0, help="arrow length multiplier")
    q.set_defaults(func=_cmd_plot)
    return p


def main(argv=None) -> int:
    """Entry point of the ``jaxcreep`` console script."""
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except ValueError as e:
        print(f"jaxcreep {args.command}: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        print(f"jaxcreep {args.command}: failed: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
