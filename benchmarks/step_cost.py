"""Cost of one FIRE solver step (force evaluation + neighbor check + update).

Usage: python benchmarks/step_cost.py [--sizes 500 2000 8000] [--steps 2000]

For each N and dtype: prepare a relaxed packing, then time a relaxation that
is forced to take exactly ``--steps`` steps (tolerance 0) at sigma = 0.004,
Delta stage 1.03. Compile time and run time are reported separately.
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from jaxcreep.scenes import homogeneous as hom  # noqa: E402


def cast(tree, dtype):
    return jax.tree.map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--sizes", type=int, nargs="+", default=[500, 2000, 8000])
    p.add_argument("--steps", type=int, default=2000)
    a = p.parse_args()
    print(f"backend: {jax.default_backend()}, devices: {jax.devices()}")
    print(f"{'N':>6} {'dtype':>8} {'compile s':>10} {'us/step':>10} {'ns/particle-step':>17}")
    for n in a.sizes:
        config = hom.HomogeneousConfig(n=n, max_steps=a.steps)
        packing, state, nb, _ = hom.prepare(0, n, hom.HomogeneousConfig(n=n))
        for dtype in (jnp.float64, jnp.float32):
            pk, st = cast(packing, dtype), cast(state, dtype)
            nbd = hom.Neighbors(cast(nb.nbrs, dtype), nb.box_ref.astype(dtype))
            params = hom.make_params(dtype, sigma=0.004, force_tol=0.0 + 1e-30, stress_tol=1e-30)
            scale = jnp.asarray(1.03, dtype)
            t0 = time.perf_counter()
            out = hom.relax_jit.lower(st, nbd, pk, params, scale, config).compile()
            t_compile = time.perf_counter() - t0
            res = out(st, nbd, pk, params, scale)
            jax.block_until_ready(res)
            t0 = time.perf_counter()
            res = out(st, nbd, pk, params, scale)
            jax.block_until_ready(res)
            dt = time.perf_counter() - t0
            steps = int(res[3])
            us = dt / steps * 1e6
            print(
                f"{n:>6} {jnp.dtype(dtype).name:>8} {t_compile:>10.2f} {us:>10.1f} "
                f"{us * 1e3 / n:>17.1f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
