"""Where the FIRE steps of a quasistatic cycle go (counts, not times: independent of load).

Usage: python benchmarks/fire_steps.py [--n 2000] [--seed 0] [--sigma 0.005] [--delta 0.06]
       python benchmarks/fire_steps.py --sizes 500 2000 8000
       python benchmarks/fire_steps.py --constants [--seeds 2]

One homogeneous cycle of 2 x 20 increments at the defaults (force_tol = stress_tol = 1e-8),
each increment relaxed by the compiled engine (``jaxcreep.relax_at``) from the previous
increment's end, as the cycle does. Per increment: the FIRE steps to the default tolerance,
and from the same start the steps to a loose tolerance (1e-3: the share of the steps spent
in the convergence tail). From each loose end also an L-BFGS tail (optax.lbfgs, memory 20,
its zoom line search; coordinates: the real-space displacements and the shift change, the
energy H = U - sigma A eps on the loose end's neighbor list) to the default tolerance,
counted in energy and gradient evaluations (iterations plus line-search steps; at most 5000
iterations). Then the same cycle with each increment started from a linear extrapolation of
the last two relaxed states (fractional positions by minimum image, and the shift; scaled by
the ratio of the phase increments, so -1 at the turn), the warm start that removes the
linear elastic response of an increment when no plastic event intervenes.
Appends the output, with date and commit, to benchmarks/results/fire_steps.txt.

With ``--constants``: FIRE's constants scanned instead (the compiled engine's, read from
``relax.FIRE_CONSTANTS`` when a relaxation is traced, so the caches are cleared for each):
for each setting, one plain cycle of each of ``--seeds`` seeds from its relaxed packing,
the FIRE steps and the cycle's shift change (chaotic: any change of the steps moves it by
the seed-to-seed spread). Appends to benchmarks/results/fire_constants.txt.

With ``--sizes``: one plain cycle for each N (``--seed``'s packing), the steps per cycle and
per increment the steps to 1e-3 and from there to 1e-8: how the convergence tail grows with
the box (steps per decade against l_x). Appends to benchmarks/results/fire_steps.txt.
"""

import argparse
import datetime
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from _results import commit  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import boxes, relax  # noqa: E402
from jaxcreep.scenes import homogeneous as hom  # noqa: E402

PHASES = np.concatenate([np.arange(1, 21), np.arange(19, -1, -1)]) / 20.0


def _predicted(history, phase):
    """Linear extrapolation of the last two relaxed states to ``phase`` (None: no history,
    or the shift was remapped in between)."""
    if len(history) < 2:
        return None
    (l1, x1), (l0, x0) = history[-1], history[-2]
    if int(x1.wraps) != int(x0.wraps):
        return None
    c = (phase - l1) / (l1 - l0)
    ds = x1.s - x0.s
    s = x1.s + c * (ds - jnp.round(ds))
    return x1._replace(s=s - jnp.floor(s), shift=x1.shift + c * (x1.shift - x0.shift))


def lbfgs_tail(scene, packing, params, phase, start, nb, max_iterations=5000):
    """Energy and gradient evaluations of L-BFGS from ``start`` to the default tolerances
    (None: not converged in ``max_iterations`` iterations)."""
    stretch = boxes.deformation(1.0 + params.delta * phase, scene.direction)
    work = packing.lengths[0] * stretch[0] / stretch[1]
    system = scene.system(packing, params, (), jnp.asarray(phase), start, False)

    def energy(w):
        u, dshift = w
        shift = start.shift + dshift
        box = boxes.box_matrix(packing.lengths, shift, stretch)
        s = start.s + boxes.apply(boxes.inverse(box), u)
        return system.energy(start._replace(s=s, shift=shift), nb)

    opt = optax.lbfgs(memory_size=20)

    @jax.jit
    def step(w, state):
        value, grad = optax.value_and_grad_from_state(energy)(w, state=state)
        updates, state = opt.update(grad, state, w, value=value, grad=grad, value_fn=energy)
        w = optax.apply_updates(w, updates)
        g_u, g_shift = jax.grad(energy)(w)
        done = (jnp.sqrt(jnp.max(jnp.sum(g_u**2, -1))) < params.force_tol) & (
            jnp.abs(g_shift) / work < params.stress_tol
        )
        return w, state, optax.tree_utils.tree_get(state, "num_linesearch_steps"), done

    w = (jnp.zeros_like(start.s), jnp.zeros_like(start.shift))
    state, evaluations = opt.init(w), 0
    for _ in range(max_iterations):
        w, state, searched, done = step(w, state)
        evaluations += 1 + int(searched)
        if done:
            return evaluations
    return None


def cycle(scene, packing, params, state, nb, predict=False, loose=None, lbfgs_tails=True):
    """Steps per increment; with ``loose`` params also, from the same start, the steps to
    them and (``lbfgs_tails``) the L-BFGS evaluations from there to ``params``' tolerances."""
    history, steps, tail, lbfgs = [(0.0, state)], [], [], []
    for phase in PHASES:
        start = (_predicted(history, phase) if predict else None) or state
        if loose is not None:
            first = jaxcreep.relax_at(scene, start, nb, packing, loose, phase)
            tail.append(int(first.steps))
            if lbfgs_tails:
                lbfgs.append(lbfgs_tail(scene, packing, params, phase, first.x, first.aux))
        out = jaxcreep.relax_at(scene, start, nb, packing, params, phase)
        if int(out.status):
            raise RuntimeError(f"increment at phase {phase}: status {int(out.status)}")
        state, nb = out.x, out.aux
        history.append((float(phase), state))
        steps.append(int(out.steps))
    return np.array(steps), np.array(tail), lbfgs, state


#: The settings of --constants: changes from relax.FIRE_CONSTANTS, at two step caps.
CONSTANTS = [
    {},
    dict(n_delay=10),
    dict(n_delay=20),
    dict(alpha_start=0.05),
    dict(alpha_start=0.25),
    dict(n_delay=20, alpha_start=0.25),
    dict(f_alpha=0.98),
    dict(f_inc=1.2),
    dict(f_dec=0.7),
]


def constants_scan(scene, seeds, sigma, delta):
    """Steps and shift change of one cycle per seed for every setting of CONSTANTS at
    dt_max 0.4 (the default) and 0.5; returns the printed lines."""
    base, lines = dict(relax.FIRE_CONSTANTS), []
    starts = []
    for seed in seeds:
        packing, state, nb, _ = scene.prepare(seed)
        params = scene.make_params(sigma=sigma, delta=delta)
        out = jaxcreep.relax_at(scene, state, nb, packing, params, 0.0)
        starts.append((packing, out.x, out.aux, params))
    try:
        for dt_max in (0.4, 0.5):
            for change in CONSTANTS:
                relax.FIRE_CONSTANTS.update(base, **change)
                jax.clear_caches()
                steps, shifts = [], []
                for packing, state, nb, params in starts:
                    p = params._replace(dt_max=jnp.asarray(dt_max))
                    try:
                        per, _, _, end = cycle(scene, packing, p, state, nb)
                        steps.append(int(per.sum()))
                        shifts.append(f"{float(end.shift - state.shift):.3f}")
                    except RuntimeError as e:  # a failed increment: say so, go on
                        steps.append(0)
                        shifts.append(str(e))
                lines.append(
                    f"dt_max {dt_max}, {change or 'defaults'}: steps per seed {steps} "
                    f"(sum {sum(steps)}), shift change per seed {shifts}"
                )
                print(lines[-1], flush=True)
    finally:
        relax.FIRE_CONSTANTS.update(base)
    return lines


def sizes_scan(sizes, seed, sigma, delta):
    """One plain cycle per N in ``sizes``: steps per cycle, and per increment the steps to
    1e-3 and from there to 1e-8 (median, and per decade of force); returns the lines."""
    lines = []
    for n in sizes:
        scene = hom.Homogeneous(n=n)
        packing, state, nb, _ = scene.prepare(seed)
        params = scene.make_params(sigma=sigma, delta=delta)
        loose = scene.make_params(sigma=sigma, delta=delta, force_tol=1e-3, stress_tol=1e-3)
        out = jaxcreep.relax_at(scene, state, nb, packing, params, 0.0)
        full, head, _, _ = cycle(
            scene, packing, params, out.x, out.aux, loose=loose, lbfgs_tails=False
        )
        tail = np.median(full - head)
        lines.append(
            f"N = {n}, l_x {float(packing.lengths[0]):.1f}: steps per cycle {full.sum()}, "
            f"median per increment {np.median(full):.0f}; to 1e-3 {head.sum()} in all; "
            f"1e-3 to 1e-8 median {tail:.0f} per increment ({tail / 5:.0f} per decade)"
        )
        print(lines[-1], flush=True)
    return lines


def _scan(results_file, setting, run):
    """Print the command, date, commit and ``setting``, then ``run()``'s lines (printed as
    they come), and append them all to ``benchmarks/results/<results_file>``."""
    head = [
        f"# python benchmarks/fire_steps.py {' '.join(sys.argv[1:])}",
        f"# {datetime.date.today()}, commit {commit()}, jax {jax.__version__}",
        setting,
    ]
    print("\n".join(head))
    lines = run()
    with (Path(__file__).parent / "results" / results_file).open("a") as f:
        f.write("\n".join(head + lines) + "\n\n")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--n", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sigma", type=float, default=0.005)
    p.add_argument("--delta", type=float, default=0.06)
    p.add_argument("--constants", action="store_true", help="scan FIRE's constants instead")
    p.add_argument("--seeds", type=int, default=2, help="--constants: seeds 0 .. K-1")
    p.add_argument("--sizes", type=int, nargs="+", help="the convergence tail against N instead")
    a = p.parse_args()
    if a.sizes:
        setting = (
            f"seed {a.seed}, sigma {a.sigma}, Delta {a.delta}, 2 x 20 increments, one cycle per N"
        )
        _scan("fire_steps.txt", setting, lambda: sizes_scan(a.sizes, a.seed, a.sigma, a.delta))
        return
    scene = hom.Homogeneous(n=a.n)
    if a.constants:
        setting = (
            f"N = {a.n}, sigma {a.sigma}, Delta {a.delta}, 2 x 20 increments, tolerance 1e-8, "
            f"one cycle per seed; FIRE constants {relax.FIRE_CONSTANTS} unless changed"
        )
        _scan("fire_constants.txt", setting,
              lambda: constants_scan(scene, range(a.seeds), a.sigma, a.delta))  # fmt: skip
        return
    packing, state, nb, _ = scene.prepare(a.seed)
    params = scene.make_params(sigma=a.sigma, delta=a.delta)
    loose = scene.make_params(sigma=a.sigma, delta=a.delta, force_tol=1e-3, stress_tol=1e-3)
    out = jaxcreep.relax_at(scene, state, nb, packing, params, 0.0)
    state, nb = out.x, out.aux
    plain, tail, lbfgs, end = cycle(scene, packing, params, state, nb, loose=loose)
    warm, _, _, end_w = cycle(scene, packing, params, state, nb, predict=True)
    quiet = plain <= np.percentile(plain, 25)
    ok = np.array([v is not None for v in lbfgs])
    lbfgs = np.array([0 if v is None else v for v in lbfgs])
    lines = [
        f"# python benchmarks/fire_steps.py {' '.join(sys.argv[1:])}",
        f"# {datetime.date.today()}, commit {commit()}, jax {jax.__version__}",
        f"N = {a.n}, seed {a.seed}, sigma {a.sigma}, Delta {a.delta}, 2 x 20 increments, "
        "tolerance 1e-8",
        f"steps per increment: {' '.join(map(str, plain))}",
        f"total {plain.sum()}, median {np.median(plain):.0f}, min {plain.min()}, max "
        f"{plain.max()}; the quietest quarter of the increments (<= {np.percentile(plain, 25):.0f}"
        f" steps) holds {plain[quiet].sum() / plain.sum():.0%} of the steps",
        f"steps to 1e-3 from the same starts: total {tail.sum()} "
        f"({tail.sum() / plain.sum():.0%} of the steps to 1e-8)",
        f"FIRE from 1e-3 to 1e-8 (the difference) in the increments where L-BFGS converged: "
        f"{(plain - tail)[ok].sum()} steps; L-BFGS from their 1e-3 ends to 1e-8: "
        f"{lbfgs[ok].sum()} evaluations ({lbfgs[ok].sum() / (plain - tail)[ok].sum():.2f} x); "
        f"L-BFGS not converged in 5000 iterations in {(~ok).sum()} of {ok.size} increments",
        f"extrapolated warm start: total {warm.sum()} ({warm.sum() / plain.sum():.2f} x); per "
        f"increment: {' '.join(map(str, warm))}",
        f"shift change over the cycle: {float(end.shift - state.shift):.4f} (plain), "
        f"{float(end_w.shift - state.shift):.4f} (warm start; mod l_x = "
        f"{float(packing.lengths[0]):.3f})",
    ]
    text = "\n".join(lines) + "\n"
    print(text)
    out_file = Path(__file__).parent / "results" / "fire_steps.txt"
    with out_file.open("a") as f:
        f.write(text + "\n")


if __name__ == "__main__":
    main()
