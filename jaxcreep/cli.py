"""The ``jaxcreep`` command line."""

from __future__ import annotations

import argparse
import os
import sys
import time


def _x64():
    """float64 is the reference precision; float32 cannot reach the default tolerances."""
    import jax

    jax.config.update("jax_enable_x64", True)


def _tolerances(p: argparse.ArgumentParser, stress: bool = True):
    p.add_argument("--force-tol", type=float, default=1e-8, help="max |F_i| at equilibrium")
    p.add_argument("--max-steps", type=int, default=100_000, help="FIRE steps per relaxation")
    if stress:
        p.add_argument("--stress-tol", type=float, default=1e-8, help="max |sigma_m - sigma|")
        p.add_argument(
            "--flow-strain",
            type=float,
            default=0.5,
            help="strain moved in one relaxation that counts as flowing",
        )


def _solver(p: argparse.ArgumentParser, eta: bool = True):
    p.add_argument(
        "--solver",
        choices=("fire", "overdamped"),
        default="fire",
        help="fire: quasistatic increments (default); overdamped: the paper's dynamics",
    )
    if eta:
        p.add_argument("--eta", type=float, default=0.03, help="overdamped: shift feedback rate")
    p.add_argument("--dt", type=float, default=0.1, help="overdamped: Euler time step")
    p.add_argument("--period", type=float, default=1e4, help="overdamped: cycle duration")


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
        solver=a.solver,
        eta=a.eta,
        dt=a.dt,
        period=a.period,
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

    runs = [io.read(f) for f in a.files]
    scenes = {attrs.get("scene") for attrs, _ in runs}
    if scenes == {"sweep"} and len(runs) == 1:
        fig = plots.sweep_figure(*runs[0])
    elif scenes == {"homogeneous"} and len(runs) == 1:
        fig = plots.homogeneous_figure(*runs[0], cycle=a.cycle, scale=a.scale or 1.0)
    elif scenes == {"layered"}:
        fig = plots.layered_figure(runs, cycle=a.cycle, scale=a.scale or 10.0)
    else:
        raise ValueError(
            "files must be one homogeneous or sweep file, or one or more layered files; "
            f"got scenes {sorted(map(str, scenes))} in {len(runs)} file(s)"
        )
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")


def _cpu_devices(count):
    """One CPU device per core (or ``count``), set before the XLA backend starts."""
    from ._checks import integer

    cores = integer("cpu_devices", count, lo=0) or os.cpu_count() or 1
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={cores}"


def _cmd_sensitivity(a):
    _cpu_devices(a.cpu_devices)
    _x64()
    from . import sensitivity
    from .scenes import homogeneous as hom

    config = hom.HomogeneousConfig(n=a.n, increments=a.increments, max_steps=a.max_steps)
    tol = dict(force_tol=a.force_tol, stress_tol=a.force_tol)
    t0 = time.perf_counter()
    if a.estimator == "smoothed":
        evaluate = sensitivity.homogeneous_rates(
            a.out, a.n, a.cycles, a.transient, {}, config=config, progress=not a.quiet, **tol
        )
        g = sensitivity.smoothed(
            evaluate, [a.sigma, a.delta], [a.width_sigma, a.width_delta], a.pairs, a.seed
        )
        print(f"smoothed mean delta eps = {g.info['mean']:.5g} +- {g.info['mean_se']:.2g}")
    else:
        packing, state, nb, config = hom.prepare(a.seed, a.n, config)
        params = hom.make_params(sigma=a.sigma, delta=a.delta, **tol)
        state, nb, *_, status = hom.relax_state(state, packing, config, params, nb)
        if status:
            from .status import SimulationError

            raise SimulationError(status, f"relaxation at sigma = {a.sigma}")
        if a.estimator == "implicit":
            g = sensitivity.implicit(state, nb, packing, params, config, phase=0.0)
        else:
            g = sensitivity.pathwise(state, nb, packing, params, config, a.cycles, a.steps)
    print(f"time {time.perf_counter() - t0:.1f} s")
    print(g)


def _cmd_sweep(a):
    _cpu_devices(a.cpu_devices)
    _x64()
    if a.coordinator or a.distributed:  # before jax-md is imported (it starts the backend)
        import jax

        jax.distributed.initialize(a.coordinator, a.num_processes, a.process_id)
    from . import sweep
    from .scenes.homogeneous import HomogeneousConfig
    from .status import describe

    config = HomogeneousConfig(
        n=a.n, increments=a.increments, max_steps=a.max_steps, direction=a.direction
    )
    t0 = time.perf_counter()
    res = sweep.run(
        a.out,
        n=a.n,
        sigma=sweep.parse_values(a.sigma, "sigma"),
        delta=sweep.parse_values(a.delta, "delta"),
        seeds=a.seeds,
        cycles=a.cycles,
        chunk=a.chunk,
        transient=a.transient,
        packing_fraction=a.phi,
        critical=a.critical,
        config=config,
        progress=not a.quiet,
        force_tol=a.force_tol,
        stress_tol=a.stress_tol,
        flow_strain=a.flow_strain,
    )
    print(f"wrote {res['path']} in {time.perf_counter() - t0:.1f} s")
    g = res["grid"]
    print("  seed   delta     sigma    deps/cycle      s.e.  status")
    for i in range(len(g.sigma)):
        text = "ok" if res["status"][i] == 0 else describe(res["status"][i]).split(" (")[0]
        print(
            f"{g.seed[i]:6d} {g.delta[i]:7.4f} {g.sigma[i]:9.5f} {res['deps'][i]:13.5g} "
            f"{res['deps_err'][i]:9.2g}  {text}"
        )
    if res["sigma_c"] is not None:
        print(f"sigma_c per seed: {', '.join(f'{v:.5g}' for v in res['sigma_c'])}")


def _cmd_layered(a):
    _x64()
    from . import runner
    from .scenes.layered import LayeredConfig

    config = LayeredConfig(n=a.n, increments=a.increments, max_steps=a.max_steps)
    t0 = time.perf_counter()
    res = runner.layered(
        a.out,
        n=a.n,
        lx=a.lx,
        gx=a.gx,
        gy=a.gy,
        delta0=a.delta0,
        y0=a.y0,
        yb=a.yb,
        cycles=a.cycles,
        seed=a.seed,
        chunk=a.chunk,
        transient=a.transient,
        bin_width=a.bin_width,
        config=config,
        progress=not a.quiet,
        force_tol=a.force_tol,
        flow_distance=a.flow_distance,
        solver=a.solver,
        dt=a.dt,
        period=a.period,
    )
    print(f"wrote {res['path']} in {time.perf_counter() - t0:.1f} s")
    if res["profile"] is not None:
        y, du, err = res["profile"]
        print("height   du/cycle   s.e.")
        for yi, d, e in zip(y, du, err, strict=True):
            print(f"{yi:6.1f} {d:10.5f} {e:8.5f}")


def _cmd_rest_angle(a):
    _x64()
    from .scenes import layered as lay

    config = lay.LayeredConfig(n=a.n, max_steps=a.max_steps)
    params = lay.make_params(gy=a.gy, force_tol=a.force_tol, flow_distance=a.flow_distance)
    t0 = time.perf_counter()
    packing, state, nb, config = lay.deposit(a.seed, a.n, a.lx, a.yb, config, params)
    print(f"deposited N={a.n} on lx={a.lx} in {time.perf_counter() - t0:.1f} s")

    def report(ratio, status, steps):
        from .status import describe

        text = "stable" if status == 0 else describe(status).split(" (")[0]
        print(f"  gx/gy={ratio:.4f}: {text}, steps={steps}", flush=True)

    res = lay.rest_angle(packing, state, config, nb, a.gy, a.step, params=params, progress=report)
    print(f"time {time.perf_counter() - t0:.1f} s")
    print(f"gx_over_gy = {res.gx_over_gy:.6g}")


def build_parser() -> argparse.ArgumentParser:
    from .paper import PAPER_PACKING_FRACTION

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
    _solver(h)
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

    w = sub.add_parser("sweep", help="a (sigma, Delta, seed) grid as one vmapped, sharded batch")
    w.add_argument("--n", type=int, default=200, help="disks per point")
    w.add_argument("--sigma", default="0.002:0.008:4", help="stresses: a,b,c or start:stop:count")
    w.add_argument("--delta", default="0.03,0.06", help="amplitudes: a,b,c or start:stop:count")
    w.add_argument("--seeds", type=int, default=1, help="seeds 0 .. K-1 per (sigma, Delta)")
    w.add_argument("--cycles", type=int, default=6)
    w.add_argument("--out", required=True, help="HDF5 file (resumed if it exists)")
    w.add_argument("--increments", type=int, default=20, help="increments per half cycle")
    w.add_argument("--direction", choices=("compress_x", "stretch_x"), default="compress_x")
    w.add_argument("--chunk", type=int, default=2, help="cycles per checkpoint")
    w.add_argument("--transient", type=int, default=2, help="cycles left out of the mean")
    w.add_argument("--phi", type=float, default=PAPER_PACKING_FRACTION, help="packing fraction")
    w.add_argument("--critical", action="store_true", help="also measure sigma_c of every seed")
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
        help="CPU devices to shard the points over (default: one per core; ignored on GPU)",
    )
    w.add_argument("--quiet", action="store_true")
    _tolerances(w)
    w.set_defaults(func=_cmd_sweep)

    g = sub.add_parser(
        "sensitivity", help="d(delta eps)/d(sigma, Delta) by one of three estimators"
    )
    g.add_argument("--estimator", choices=("smoothed", "implicit", "pathwise"), required=True)
    g.add_argument("--n", type=int, default=200, help="number of disks")
    g.add_argument("--sigma", type=float, default=0.0013, help="applied shear stress")
    g.add_argument("--delta", type=float, default=0.1, help="breathing amplitude Delta")
    g.add_argument("--seed", type=int, default=0, help="packing (smoothed: direction seed)")
    g.add_argument("--cycles", type=int, default=4, help="cycles per run (pathwise: through)")
    g.add_argument("--transient", type=int, default=1, help="smoothed: cycles left out")
    g.add_argument("--increments", type=int, default=20, help="increments per half cycle")
    g.add_argument("--steps", type=int, default=2000, help="pathwise: FIRE steps per increment")
    g.add_argument("--pairs", type=int, default=16, help="smoothed: antithetic pairs")
    g.add_argument("--width-sigma", type=float, default=0.0005, help="smoothed: width in sigma")
    g.add_argument("--width-delta", type=float, default=0.015, help="smoothed: width in Delta")
    g.add_argument("--out", default="sensitivity", help="smoothed: folder of its sweep files")
    g.add_argument("--cpu-devices", type=int, default=0, help="smoothed: CPU devices (0: cores)")
    g.add_argument("--force-tol", type=float, default=1e-8, help="force and stress tolerance")
    g.add_argument("--max-steps", type=int, default=100_000, help="FIRE steps per relaxation")
    g.add_argument("--quiet", action="store_true")
    g.set_defaults(func=_cmd_sensitivity)

    s = sub.add_parser("layered", help="breathing cycles of a slope on a wall under gravity")
    s.add_argument("--n", type=int, default=500, help="number of disks")
    s.add_argument("--lx", type=float, default=31.25, help="width of the periodic strip")
    s.add_argument("--gx", type=float, default=0.0008, help="downslope gravity")
    s.add_argument("--gy", type=float, default=0.01, help="vertical gravity")
    s.add_argument("--delta0", type=float, default=0.1, help="breathing amplitude at the surface")
    s.add_argument("--y0", type=float, default=45.0, help="height where breathing stops")
    s.add_argument("--yb", type=float, default=10.0, help="height of the frozen buffer")
    s.add_argument("--cycles", type=int, default=10)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", required=True, help="HDF5 file (resumed if it exists)")
    s.add_argument("--increments", type=int, default=20, help="increments per half cycle")
    s.add_argument("--chunk", type=int, default=2, help="cycles per checkpoint")
    s.add_argument("--transient", type=int, default=2, help="cycles left out of the profile")
    s.add_argument("--bin-width", type=float, default=5.0, help="height bins of the profile")
    s.add_argument(
        "--flow-distance",
        type=float,
        default=50.0,
        help="mean distance moved in one relaxation that counts as flowing",
    )
    s.add_argument("--quiet", action="store_true")
    _solver(s, eta=False)
    _tolerances(s, stress=False)
    s.set_defaults(func=_cmd_layered)

    r = sub.add_parser("rest-angle", help="largest stable gx/gy of a deposited slope")
    r.add_argument("--n", type=int, default=500)
    r.add_argument("--lx", type=float, default=31.25)
    r.add_argument("--gy", type=float, default=0.01)
    r.add_argument("--yb", type=float, default=10.0)
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--step", type=float, default=0.005, help="increment of gx/gy")
    r.add_argument(
        "--flow-distance",
        type=float,
        default=50.0,
        help="mean distance moved in one relaxation that counts as flowing",
    )
    _tolerances(r, stress=False)
    r.set_defaults(func=_cmd_rest_angle)

    q = sub.add_parser("plot", help="figure from result files")
    q.add_argument("files", nargs="+", help="one homogeneous file, or layered files to overlay")
    q.add_argument("--out", required=True, help="PNG path")
    q.add_argument("--cycle", type=int, default=None, help="cycle of the displacement field")
    q.add_argument(
        "--scale",
        type=float,
        default=None,
        help="displacement magnification (default: 1 homogeneous, 10 layered)",
    )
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
