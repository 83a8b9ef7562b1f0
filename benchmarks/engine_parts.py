"""Where the compiled engine's FIRE step goes: its parts timed outside JAX, with ablations.

Usage:
  python benchmarks/engine_parts.py [--n 2000] [--rounds 15] [--diff FILE [--diff-flags F]]

The inputs of the engine's call on the steps table's homogeneous stage (``throughput.py``:
a relaxed packing of N disks, sigma = 0.004, box scale 1.03, 1000 FIRE steps forced at
tolerance 0) are captured from a real ``relax_at`` and written as raw arrays; the C++ driver
``engine_parts.cc`` is compiled against the package's own headers (``$CXX`` or g++, the
engine's flags) and run, alternating between variants, ``--rounds`` times each:

- step: one relaxation of the engine (``jaxcreep::relax``), microseconds per FIRE step;
- build: one neighbor-list build (``cell_list.h``) on the start, microseconds per build;
  and the same on 20 states of the relaxation in turn, as the engine's loop meets them (a
  build repeated on one state is faster than on new ones);
- pairs: the pair sums of one step on the start (``pair_terms``), nanoseconds per listed pair,
  and the same sums in variants of ``pair_terms.h`` (text patches of a copy; each patch's
  target is checked to exist) or of the data:
  - without the square root and the division (coef from a product: the numbers are wrong,
    only the cost is meant), the divider's share;
  - without the scatter (the gradients summed into two lanes, not added to the disks);
  - disks renumbered by first appearance in the list (the same pairs in the same order, the
    partners close in memory);
- with ``--diff``: step and pairs of the headers with that unified diff applied (for example
  ``benchmarks/experiments/four_lanes.patch --diff-flags=-mavx2``, the pair loop written for four
  lanes; or ``benchmarks/experiments/profile_step.patch``, the step's parts timed by the
  time-stamp counter inside the engine's loop, which the variant writes to stderr: the line
  of its best round is printed), built with ``--diff-flags`` added;
- on x86-64, step and pairs built for wider vector units (``-march=x86-64-v3``: AVX2;
  ``-march=native``), the same code and flags otherwise (``-ffp-contract=off`` keeps the
  numbers the same).

Printed per variant: best and median over the rounds, and the result's digest (equal digests:
the same numbers): a digest of the gradients in disk order, then dU/dB_01 (the renumbered
variant's first digest differs by the order alone; its second is the same). Appends the
output with date and commit to ``benchmarks/results/engine_parts.txt``.
"""

import argparse
import datetime
import os
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import throughput  # noqa: E402
from _results import commit  # noqa: E402

import jaxcreep  # noqa: E402
from jaxcreep import native  # noqa: E402

HERE = Path(__file__).parent
NATIVE = HERE.parent / "jaxcreep" / "native"
ENGINE = HERE.parent / "jaxcreep" / "scenes" / "homogeneous.cc"

#: Variants of pair_terms.h: name -> [(text, replacement)].
PATCHES = {
    "without sqrt and division": [
        ("const L d = pair_lanes::sqrt2<T>(d2);", "const L d = d2 * T(0.5);"),
        ("T(2) * v0 * overlap / d", "T(2) * v0 * overlap * d"),
    ],
    "without the scatter": [
        (
            """    pair_lanes::add_xy<T>(g_r, i0, L{gx[0], gy[0]});
    pair_lanes::add_xy<T>(g_r, j0, -L{gx[0], gy[0]});
    pair_lanes::add_xy<T>(g_r, i1, L{gx[1], gy[1]});
    pair_lanes::add_xy<T>(g_r, j1, -L{gx[1], gy[1]});""",
            "    g10 += gx;\n    g11 += gy;",
        )
    ],
}


def capture(n, out: Path):
    """Run the steps table's homogeneous stage once and write the engine call's inputs."""
    seen = {}
    original = native.fire

    def spy(engine, s, q, counts, nbrs, box_ref, reach, radii, disk, p, status0, **attrs):
        def save(*arrays):
            names = ("s", "q", "ref", "box_ref", "reach", "radii", "p")
            for name, a in zip(names, arrays[:-1], strict=True):
                np.asarray(a, np.float64).tofile(out / name)
            np.asarray(arrays[-1], np.int32).tofile(out / "idx")

        keys = ("max_steps", "n_delay", "r_int", "cutoff", "f_inc", "f_dec", "alpha_start")
        keys += ("f_alpha", "nan_bit", "flowing_bit", "overflow_bit", "escaped_bit")
        np.array([attrs[k] for k in keys], np.float64).tofile(out / "constants")
        seen["names"] = ",".join(type(p)._fields)
        dtype = s.dtype
        values = jnp.stack([jnp.asarray(v, dtype) for v in p])
        floats = [jnp.asarray(a, dtype) for a in (q, nbrs.reference_position, box_ref, reach)]
        jax.debug.callback(save, s, *floats, jnp.asarray(radii, dtype), values, nbrs.idx)
        args = (engine, s, q, counts, nbrs, box_ref, reach, radii, disk, p, status0)
        return original(*args, **attrs)

    native.fire = spy
    try:
        scene, packing, state, nb, values, phase, _ = throughput.CASES["homogeneous"](n, 1000)
        params = scene.make_params(**values, force_tol=1e-30)
        params = params._replace(stress_tol=jnp.asarray(1e-30))
        out_relax = jaxcreep.relax_at(scene, state, nb, packing, params, jnp.asarray(phase))
        jax.block_until_ready(out_relax.x.s)
    finally:
        native.fire = original
    expected = "sigma,v0,force_tol,stress_tol,flow_strain,dt_start,dt_max,lx,ly,ax,ay"
    if seen.get("names") != expected:
        raise SystemExit(f"engine parameters {seen.get('names')}: update engine_parts.cc")
    return int(out_relax.steps)


def renumber(src: Path, dst: Path):
    """The captured inputs with the disks renumbered by first appearance in the list."""
    dst.mkdir()
    radii = np.fromfile(src / "radii")
    n = radii.size
    idx = np.fromfile(src / "idx", np.int32).reshape(2, -1)
    live = idx[0] < n
    first = dict.fromkeys(int(k) for k in idx[:, live].T.reshape(-1))
    order = np.array(list(first) + [k for k in range(n) if k not in first])
    label = np.empty(n, np.int64)
    label[order] = np.arange(n)
    i, j = label[np.minimum(idx, n - 1)]
    new = np.where(live, np.stack([np.minimum(i, j), np.maximum(i, j)]), n).astype(np.int32)
    new.tofile(dst / "idx")
    for name in ("s", "ref", "reach", "radii"):
        a = np.fromfile(src / name)
        a.reshape(n, -1)[order].tofile(dst / name)
    for name in ("q", "box_ref", "p", "constants"):
        (dst / name).write_bytes((src / name).read_bytes())


def compile_driver(tmp: Path, name: str, patches=(), extra=(), diff=None) -> Path:
    """engine_parts.cc against a copy of the engine's headers and the homogeneous engine
    (a header includes its neighbours from its own folder, so a variant needs all of them),
    with the unified ``diff`` (paths a/<file>, b/<file>; ``patch -p1``) and then ``patches``
    applied to the copy, and ``extra`` compiler flags; returns the executable."""
    folder = tmp / f"src_{len(list(tmp.glob('src_*')))}"
    folder.mkdir()
    for path in (*NATIVE.glob("*.h"), ENGINE):
        (folder / path.name).write_text(path.read_text())
    if diff is not None:
        res = subprocess.run(
            ["patch", "-p1", "-d", str(folder), "-i", str(diff.resolve())],
            capture_output=True,
            text=True,
        )
        if res.returncode:
            raise SystemExit(f"variant {name!r}: {diff} does not apply: {res.stdout}")
    text = (folder / "pair_terms.h").read_text()
    for old, new in patches:
        if old not in text:
            raise SystemExit(f"variant {name!r}: its target is gone from pair_terms.h")
        text = text.replace(old, new)
    (folder / "pair_terms.h").write_text(text)
    flags = [f for f in native._FLAGS if f not in ("-shared", "-fPIC")]
    cmd = [os.environ.get("CXX", "g++"), *flags, *extra, "-w", "-I", str(folder)]
    cmd += ["-I", jax.ffi.include_dir(), str(HERE / "engine_parts.cc"), "-o", str(folder / "exe")]
    subprocess.run(cmd, check=True)
    return folder / "exe"


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--diff", type=Path, help="also time the headers with this diff applied")
    ap.add_argument("--diff-flags", default="", help="extra compiler flags for --diff")
    a = ap.parse_args()
    if a.rounds < 1:
        ap.error("--rounds must be >= 1")
    if a.diff is not None and not a.diff.is_file():
        ap.error(f"--diff {a.diff}: no such file")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        case = tmp / "case"
        case.mkdir()
        steps = capture(a.n, case)
        renumber(case, tmp / "renumbered")
        as_is = compile_driver(tmp, "as is")
        runs = {"step": (as_is, case, "step"), "build": (as_is, case, "build")}
        runs["build, 20 states of the run in turn"] = (as_is, case, "build-run")
        runs["pairs"] = (as_is, case, "pairs")
        runs["pairs, disks renumbered"] = (as_is, tmp / "renumbered", "pairs")
        isas = ("-march=x86-64-v3", "-march=native") if platform.machine() == "x86_64" else ()
        for isa in isas:  # x86-64 only: other compilers do not know these names
            exe = compile_driver(tmp, isa, extra=(isa,))
            runs[f"step, {isa}"] = (exe, case, "step")
            runs[f"pairs, {isa}"] = (exe, case, "pairs")
        if a.diff is not None:
            name = f"{a.diff.name} {a.diff_flags}".strip()
            exe = compile_driver(tmp, name, extra=a.diff_flags.split(), diff=a.diff)
            runs[f"step, {name}"] = (exe, case, "step")
            runs[f"pairs, {name}"] = (exe, case, "pairs")
        for name, patches in PATCHES.items():
            runs[f"pairs, {name}"] = (compile_driver(tmp, name, patches), case, "pairs")
        results = {k: [] for k in runs}
        for _ in range(a.rounds):
            for name, (exe, data, mode) in runs.items():
                res = subprocess.run([str(exe), str(data), mode], capture_output=True, text=True)
                if res.returncode:
                    raise SystemExit(f"{name}: {res.stderr}")
                results[name].append((res.stdout.strip(), res.stderr.strip()))
    lines = [
        f"# python benchmarks/engine_parts.py {' '.join(sys.argv[1:])}",
        f"# {datetime.datetime.now():%Y-%m-%d %H:%M}, commit {commit()}, "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        f"homogeneous N = {a.n}, the steps table's stage ({steps} forced steps); "
        f"{a.rounds} alternating rounds; best / median",
    ]
    for name, runs_out in results.items():
        outs = [o for o, _ in runs_out]
        values = np.array([float(o.split()[0]) for o in outs])
        unit = outs[0].split()[1]
        tail = outs[0].split(" ", 2)[2]
        lines.append(f"{name:>38}: {values.min():8.3f} / {np.median(values):8.3f} {unit}  {tail}")
        said = runs_out[int(values.argmin())][1]  # what a variant writes to stderr, best round
        if said:
            lines.append(f"{'':>38}  (best round's stderr) {said.splitlines()[-1]}")
    text = "\n".join(lines)
    print(text)
    with (HERE / "results" / "engine_parts.txt").open("a") as f:
        f.write(text + "\n\n")


if __name__ == "__main__":
    main()
