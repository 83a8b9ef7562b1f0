"""LAMMPS side by side: the same packing, the same pair energy, the same machine, the same run.

Usage (LAMMPS from PyPI: ``pip install ".[peers]"``; without it the script says so and
stops):
  python benchmarks/vs_lammps.py check [--n 500]
  python benchmarks/vs_lammps.py speed [--sizes 500 2000 8000] [--steps 1000]
  python benchmarks/vs_lammps.py iterations [--n 2000] [--tol 1e-8]
  python benchmarks/vs_lammps.py shear [--n 500] [--sigma 0.001] [--tol 1e-8]

The packing is jaxcreep's relaxed homogeneous packing of seed 0 (throughput.py's: for
N > 2000, k x k tiles of the N = 2000 one) in its Lees-Edwards box, every disk then moved
by 0.1 r_min in a random direction, written with ``jaxcreep.export.lammps_data`` (the
shift is LAMMPS's xy tilt). LAMMPS's pair style is ``gran/hooke`` with k_n = 2 V0 and no
damping, tangential force or friction: F = 2 V0 (R_i + R_j - d) along the line of centres,
the force of V0 (d - R_i - R_j)^2, jaxcreep's pair energy; every disk has mass 1; the
skin is 1 r_min on both sides.

check: forces, the shear stress (from LAMMPS's pair virial) and the energy (summed from
LAMMPS's own pair list, ``compute pair/local``; gran/hooke tallies none) against jaxcreep's.
speed: microseconds per force evaluation (LAMMPS: ``run`` with no integrator, so nothing
moves and the list is never rebuilt; jaxcreep: ``disks.energy_and_gradients`` in a compiled
loop, on the CPU the compiled engine's C++ pair sums, printed as "XLA pair sums") and
per FIRE iteration (LAMMPS ``minimize 0 0 K 10K``, ``min_style fire`` (FIRE 2.0), at its
default constants and at jaxcreep's; jaxcreep: the compiled engine forced to K steps at
sigma = 0, positions and Lees-Edwards shift), best of three, one core each.
iterations: the displaced packing relaxed to max |F_i| < tol: LAMMPS in its fixed box
(``min_modify norm max``), jaxcreep's engine at sigma = 0 (the shift also relaxes; the
stress criterion left out).
shear: the relaxed packing (not displaced) relaxed at shear stress sigma with the shift free:
jaxcreep's engine (FIRE, the shift a degree of freedom of H = U - sigma A eps) against
LAMMPS's ``fix box/relax xy -sigma`` (pxy = -sigma_m) with ``min_style cg``: LAMMPS's FIRE
refuses a box degree of freedom ("Cannot use a damped dynamics min style with fix
box/relax"), so the two sides here run different minimizers; compared: the shift's change,
the energy and the stress reached, iterations and seconds.

Each subcommand prints one block and appends it, with the machine, date, commit and LAMMPS
version, to benchmarks/results/lammps_<subcommand>.txt.
"""

import argparse
import ctypes
import dataclasses
import datetime
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from _results import commit  # noqa: E402
from throughput import _homogeneous, _loop_us  # noqa: E402  (this folder's throughput.py)

import jaxcreep  # noqa: E402
from jaxcreep import boxes, disks  # noqa: E402
from jaxcreep.export import lammps_data  # noqa: E402

RESULTS = Path(__file__).parent / "results"


def _lammps():
    """A LAMMPS instance, or None with the reason printed (the peers extra not installed)."""
    # The PyPI wheel links MPICH's libmpi.so.12; the ``mpich`` wheel puts it in sys.prefix/lib.
    for lib in (Path(sys.prefix) / "lib").glob("libmpi.so.12*"):
        ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
        break
    try:
        from lammps import lammps
    except ImportError:
        print('LAMMPS is not installed: pip install ".[peers]" (the lammps and mpich wheels)')
        return None
    try:
        return lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    except OSError as e:
        print(f"LAMMPS cannot be loaded ({e}): pip install mpich, or install MPICH")
        return None


def _packing(n, steps=100_000):
    """jaxcreep's relaxed packing (throughput.py's: k x k tiles above N = 2000):
    (scene, packing, state, nb)."""
    scene, packing, state, nb, *_ = _homogeneous(n, steps)
    return scene, packing, state, nb


def _displaced(scene, packing, state, amount=0.1, seed=1):
    """The packing with every disk moved by ``amount`` r_min in a random direction."""
    angle = np.random.default_rng(seed).uniform(0.0, 2.0 * np.pi, state.s.shape[0])
    move = amount * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    box = _box(state, packing)
    r = np.asarray(boxes.cartesian(state.s, jnp.asarray(box))) + move
    s = jnp.mod(jnp.asarray(r @ np.linalg.inv(box).T), 1.0)
    state = state._replace(s=s)
    return state, scene.allocate(state, packing, scene.make_params())


def _box(state, packing):
    return np.asarray(boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2)))


def _setup(lmp, state, packing, skin=1.0, v0=1.0, per_disk=False):
    """The packing in LAMMPS (a data file in a temporary folder), 2D.

    The pair style is ``gran/hooke`` (forces only: it tallies no energy), or with
    ``per_disk`` ``harmonic/cut`` with one atom type per disk and r_c = R_i + R_j for each
    pair of types (the energy V0 (d - R_i - R_j)^2 too; N^2 / 2 coefficients, so small N).
    """
    box = _box(state, packing)
    r = np.asarray(boxes.cartesian(state.s, jnp.asarray(box)))
    radii = np.asarray(packing.radii)
    n = radii.shape[0]
    folder = Path(tempfile.mkdtemp(prefix="jaxcreep-lammps-"))
    lammps_data(folder / "packing.data", r, radii, box)
    data = f"read_data {folder / 'packing.data'}"
    head = [
        "units lj",
        "dimension 2",
        "atom_style sphere",
        "boundary p p p",
        "atom_modify map array sort 0 0.0",
        "comm_modify vel yes",
        "newton off",
    ]
    if per_disk:
        lmp.commands_list([*head, f"{data} extra/atom/types {n - 1}", "pair_style harmonic/cut"])
        lmp.commands_list([f"set atom {i + 1} type {i + 1}" for i in range(n)])
        lmp.commands_list(
            [
                f"pair_coeff {i + 1} {j + 1} {v0!r} {float(radii[i] + radii[j])!r}"
                for i in range(n)
                for j in range(i, n)
            ]
        )
    else:
        lmp.commands_list(
            [*head, data, f"pair_style gran/hooke {2.0 * v0!r} 0.0 0.0 0.0 0.0 0", "pair_coeff * *"]
        )
    lmp.commands_list(
        [
            f"neighbor {skin!r} bin",
            "neigh_modify delay 0 every 1 check yes",
            "fix flat all enforce2d",
            "compute p all pressure NULL virial",
            "thermo_style custom step pe c_p[4]",
        ]
    )
    return box


def _forces(lmp):
    """Per-atom forces (N, 2) in the data file's order (ghost atoms dropped)."""
    n = lmp.get_natoms()
    ids = np.array(lmp.numpy.extract_atom("id")[:n]) - 1
    f = np.empty((n, 2))
    f[ids] = lmp.numpy.extract_atom("f")[:n, :2]
    return f


def _jaxcreep_forces(scene, state, nb, packing, sigma=0.0):
    params = scene.make_params(sigma=sigma)
    system = scene.system(packing, params, (), 0.0, state, False)
    (f, _), info = jax.jit(system.forces)(state, nb, True)
    return np.asarray(f), info


def _record(name, lines, lmp):
    RESULTS.mkdir(exist_ok=True)
    head = [
        f"# python benchmarks/vs_lammps.py {' '.join(sys.argv[1:])}",
        f"# {datetime.date.today()}, commit {commit()}, LAMMPS {lmp.version()}, jax "
        f"{jax.__version__}, {os.cpu_count()} cores ({_cpu()}), one core per side",
    ]
    text = "\n".join(head + lines) + "\n"
    print(text)
    with (RESULTS / f"lammps_{name}.txt").open("a") as f:
        f.write(text + "\n")


def _cpu():
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown CPU"


def _fresh(state, packing, per_disk=False):
    """A new LAMMPS instance holding the packing; (lmp, box) or None."""
    lmp = _lammps()
    if lmp is None:
        return None
    return lmp, _setup(lmp, state, packing, per_disk=per_disk)


def check(a):
    """Energy, forces and shear stress of one displaced packing, both codes."""
    scene, packing, state, _ = _packing(a.n)
    state, nb = _displaced(scene, packing, state)
    made = _fresh(state, packing)
    if made is None:
        return
    lmp, box = made
    lmp.command("compute pd all pair/local dist")
    lmp.command("compute pi all property/local patom1 patom2")
    lmp.command("run 0")
    f_l = _forces(lmp)
    sigma_l = -float(lmp.numpy.extract_compute("p", 0, 1)[3])  # pxy = -sigma_m
    dist = np.array(lmp.numpy.extract_compute("pd", 2, 1)).reshape(-1)
    ij = np.array(lmp.numpy.extract_compute("pi", 2, 2)).astype(int).reshape(-1, 2) - 1
    radii = np.asarray(packing.radii)
    overlap = np.minimum(dist - radii[ij[:, 0]] - radii[ij[:, 1]], 0.0)
    u_l = float(np.sum(overlap**2))
    f_j, info = _jaxcreep_forces(scene, state, nb, packing)
    u_j, sigma_j = float(info.energy), float(info.sigma_m)
    _record(
        "check",
        [
            f"N = {a.n}, box {box[0, 0]:.3f} x {box[1, 1]:.3f}, tilt xy = {box[0, 1]:.4f}, "
            "every disk displaced by 0.1 r_min",
            f"energy: jaxcreep {u_j!r}, LAMMPS pairs {u_l!r}, relative difference "
            f"{abs(u_l - u_j) / u_j:.2e}",
            f"forces: largest |F_i| {np.abs(f_j).max():.3e}; largest difference "
            f"{np.abs(f_l - f_j).max():.2e}",
            f"shear stress: jaxcreep {sigma_j!r}, LAMMPS -pxy {sigma_l!r}, relative "
            f"difference {abs(sigma_l - sigma_j) / abs(sigma_j):.2e}",
        ],
        lmp,
    )


def _lammps_fire(lmp, ours):
    """LAMMPS's FIRE 2.0: its defaults, or (``ours``) jaxcreep's constants (dt 0.1 .. 0.4,
    N_delay 5, f_inc 1.1, f_dec 0.5, alpha 0.1, f_alpha 0.99)."""
    lmp.command("min_style fire")
    lmp.command("min_modify norm max")
    if ours:
        lmp.command("timestep 0.1")
        lmp.command(
            "min_modify tmax 4.0 delaystep 5 dtgrow 1.1 dtshrink 0.5 alpha0 0.1 "
            "alphashrink 0.99 integrator eulerimplicit halfstepback yes"
        )


def _minimize(state, packing, ours, tol, steps):
    """Seconds, iterations and end max |F_i| of one LAMMPS FIRE minimization."""
    made = _fresh(state, packing)
    if made is None:
        return None
    lmp, _ = made
    _lammps_fire(lmp, ours)
    lmp.command("run 0")
    t0 = time.perf_counter()
    lmp.command(f"minimize 0.0 {tol!r} {steps} {10 * steps}")
    wall = time.perf_counter() - t0
    its = int(lmp.get_thermo("step"))
    fmax = float(np.linalg.norm(_forces(lmp), axis=1).max())
    return wall, its, fmax, lmp


def _jaxcreep_relax(scene, state, nb, packing, tol, steps):
    """Seconds (best of three), FIRE steps and status of jaxcreep's relaxation at sigma = 0
    (positions and shift; the stress criterion left out: stress_tol = 1)."""
    scene = dataclasses.replace(scene, max_steps=steps)
    params = scene.make_params(force_tol=tol, stress_tol=1.0)
    fn = jaxcreep.relax_at.lower(scene, state, nb, packing, params, 0.0).compile()
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(state, nb, packing, params, 0.0))
        best = min(best, time.perf_counter() - t0)
    return best, int(out.steps), int(out.status)


def speed(a):
    """Per force evaluation and per FIRE iteration, both codes, one core each."""
    lines = []
    for n in a.sizes:
        scene, packing, state, _ = _packing(n)
        state, nb = _displaced(scene, packing, state)
        made = _fresh(state, packing)
        if made is None:
            return
        lmp, _ = made
        lmp.command(f"run {a.steps}")  # warm: the list built, nothing moves (no integrator)
        t0 = time.perf_counter()
        lmp.command(f"run {a.steps} pre no post no")
        force_l = (time.perf_counter() - t0) / a.steps * 1e6
        box = jnp.asarray(_box(state, packing))
        force_j = _loop_us(
            lambda s, nbrs, box, radii: disks.energy_and_gradients(s, nbrs, box, radii),
            state.s,
            nb.nbrs,
            box,
            packing.radii,
        )
        fire = {}
        for ours in (False, True):
            best = np.inf
            for _ in range(3):
                wall, its, _, lmp = _minimize(state, packing, ours, 0.0, a.steps)
                best = min(best, wall / its)
            fire[ours] = best * 1e6
        wall, its, status = _jaxcreep_relax(scene, state, nb, packing, 1e-30, a.steps)
        fire_j = wall / its * 1e6
        lines.append(
            f"N = {n}: force evaluation: LAMMPS {force_l:.1f} us, jaxcreep (XLA pair sums) "
            f"{force_j:.1f} us, ratio {force_l / force_j:.2f}; FIRE iteration: LAMMPS "
            f"{fire[False]:.1f} us (its defaults), {fire[True]:.1f} us (jaxcreep's "
            f"constants), jaxcreep engine {fire_j:.1f} us ({its} steps), ratio "
            f"{fire[True] / fire_j:.2f}"
        )
    _record("speed", lines, lmp)


def iterations(a):
    """FIRE iterations to max |F_i| < tol from one displaced packing, both codes."""
    scene, packing, state, _ = _packing(a.n)
    state, nb = _displaced(scene, packing, state)
    lines = []
    for ours in (False, True):
        made = _minimize(state, packing, ours, a.tol, 1_000_000)
        if made is None:
            return
        wall, its, fmax, lmp = made
        label = "jaxcreep's constants" if ours else "its defaults"
        lines.append(
            f"LAMMPS FIRE ({label}): {its} iterations, {wall:.2f} s, end max |F_i| {fmax:.2e}"
        )
    wall, steps, status = _jaxcreep_relax(scene, state, nb, packing, a.tol, 1_000_000)
    lines.append(f"jaxcreep engine: {steps} steps, {wall:.2f} s, status {status}")
    head = f"N = {a.n}, every disk displaced by 0.1 r_min, tol {a.tol}"
    _record("iterations", [head, *lines], lmp)


def shear(a):
    """One relaxation at shear stress sigma with the shift free, both codes."""
    scene, packing, state, nb = _packing(a.n)
    made = _fresh(state, packing, per_disk=True)
    if made is None:
        return
    lmp, box = made
    lmp.command("run 0")
    energy_0 = float(lmp.get_thermo("pe")) * lmp.get_natoms()  # lj units: pe per atom
    f_j, info_0 = _jaxcreep_forces(scene, state, nb, packing)
    force_diff = np.abs(_forces(lmp) - f_j).max()
    lmp.command("min_style cg")
    lmp.command("min_modify norm max")
    lmp.command(f"fix br all box/relax xy {-a.sigma!r} vmax 0.001")
    lmp.command("run 0")
    t0 = time.perf_counter()
    lmp.command(f"minimize 0.0 {a.tol!r} 1000000 10000000")
    wall_l = time.perf_counter() - t0
    its = int(lmp.get_thermo("step"))
    lmp.command("unfix br")
    lmp.command("run 0")  # the thermo of the end state
    shift_l = float(lmp.extract_box()[2]) - box[0, 1]
    fmax_l = float(np.linalg.norm(_forces(lmp), axis=1).max())
    sigma_l = -float(lmp.numpy.extract_compute("p", 0, 1)[3])
    energy_l = float(lmp.get_thermo("pe")) * lmp.get_natoms()
    params = scene.make_params(sigma=a.sigma, force_tol=a.tol, stress_tol=a.tol)
    fn = jaxcreep.relax_at.lower(scene, state, nb, packing, params, 0.0).compile()
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(state, nb, packing, params, 0.0))
    wall_j = time.perf_counter() - t0
    shift_j = float(out.x.shift - state.shift)
    _record(
        "shear",
        [
            f"N = {a.n}, sigma = {a.sigma}, tol {a.tol} (max |F_i|; jaxcreep also "
            "|sigma_m - sigma|), from the relaxed packing at its own shift",
            f"start: energy LAMMPS harmonic/cut {energy_0!r}, jaxcreep {float(info_0.energy)!r};"
            f" largest force difference {force_diff:.2e}",
            f"LAMMPS CG + fix box/relax xy: {its} iterations, {wall_l:.2f} s, shift change "
            f"{shift_l:.9f}, sigma_m {sigma_l:.6e}, energy {energy_l:.9f}, end max |F_i| "
            f"{fmax_l:.2e}",
            f"jaxcreep engine (FIRE): {int(out.steps)} steps, {wall_j:.2f} s, shift change "
            f"{shift_j:.9f}, sigma_m {float(out.info.sigma_m):.6e}, energy "
            f"{float(out.info.energy):.9f}, status {int(out.status)}",
        ],
        lmp,
    )


def main():
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=("check", "speed", "iterations", "shear"))
    p.add_argument("--n", type=int, default=500)
    p.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000])
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--tol", type=float, default=1e-8)
    p.add_argument("--sigma", type=float, default=0.001)
    a = p.parse_args()
    dict(check=check, speed=speed, iterations=iterations, shear=shear)[a.what](a)


if __name__ == "__main__":
    main()
