"""The compiled relaxation of the homogeneous scene (jaxcreep/native/shear_fire.cc) against
the reference: relax.fire_relax on the scene's relax.System, in XLA, on the same lists."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcreep import disks, relax, schedules
from jaxcreep.scenes import homogeneous as hom
from jaxcreep.status import Status


def _xla(state, nb, packing, params, scale, config, status0=0):
    system = hom._system(packing, params, scale, state.shift, config)
    fire = relax.fire_params(params.dt_max, params.v0)
    x = (state.s, state.shift)
    return relax.fire_relax(system, x, nb, fire, config.max_steps, status0)


def _native(state, nb, packing, params, scale, config, status0=0):
    x = (state.s, state.shift)
    return hom._relax_native(x, nb, packing, params, scale, config, status0)


xla = jax.jit(_xla, static_argnames="config")
native = jax.jit(_native, static_argnames="config")


def _periodic_gap(a, b):
    d = np.asarray(a) - np.asarray(b)
    return np.abs(d - np.round(d)).max()


@pytest.mark.parametrize("steps, atol", [(5, 1e-14), (60, 1e-12), (100_000, 1e-8)])
def test_same_steps_as_fire_in_xla(small, steps, atol):
    """The same FIRE steps: capped runs agree to round-off (float64, 1e-16 relative, grown
    over 60 steps to far below 1e-12); converged runs (max|F| < 1e-8) reach the same
    equilibrium, stage 1.03 of a breathing cycle, with rebuilds of the list on the way."""
    packing, state, nb, config = small
    config = dataclasses.replace(config, max_steps=steps)
    params = hom.make_params(sigma=0.003)
    ref = xla(state, nb, packing, params, 1.03, config)
    out, builds = native(state, nb, packing, params, 1.03, config)
    capped = steps < 1000
    assert int(out.status) == int(ref.status) == (Status.NOT_CONVERGED if capped else 0)
    assert int(out.steps) == int(ref.steps) and (capped or int(builds) >= 1)
    assert _periodic_gap(out.x[0], ref.x[0]) < atol
    assert abs(float(out.x[1] - ref.x[1])) < 100 * atol  # the shift is in units of l (28)
    for a, b in zip(out.info, ref.info, strict=True):
        np.testing.assert_allclose(float(a), float(b), rtol=0, atol=100 * atol)


def test_failures_are_the_same_as_in_xla(small):
    """Flowing, NaN, neighbor overflow inside the kernel, and an incoming status: the same
    status bits as the XLA loop, and no step where nothing may be done."""
    packing, state, nb, config = small
    flowing = hom.make_params(sigma=0.05)
    ref = xla(state, nb, packing, flowing, 1.0, config)
    out, _ = native(state, nb, packing, flowing, 1.0, config)
    assert int(out.status) == int(ref.status) == Status.FLOWING
    assert abs(int(out.steps) - int(ref.steps)) <= 0.05 * int(ref.steps)

    params = hom.make_params(sigma=0.003)
    bad = packing._replace(radii=packing.radii.at[7].set(jnp.nan))
    out, _ = native(state, nb, bad, params, 1.0, config)
    assert int(out.status) == int(xla(state, nb, bad, params, 1.0, config).status)
    assert int(out.status) & Status.NAN and int(out.steps) == 0

    # A list of 50 slots whose reference positions are far away: the kernel builds at once
    # and overflows; the list says so, as the XLA refresh's does.
    short = disks.with_layout(nb, 50, nb.nbrs.cell_list_capacity)
    moved = dataclasses.replace(short.nbrs, reference_position=(state.s + 0.2) % 1.0)
    short = short._replace(nbrs=moved)
    out, _ = native(state, short, packing, params, 1.0, config)
    ref = xla(state, short, packing, params, 1.0, config)
    assert int(out.status) == int(ref.status) == Status.NEIGHBOR_OVERFLOW
    assert int(disks.neighbor_status(out.aux.nbrs)) == Status.NEIGHBOR_OVERFLOW
    assert int(out.steps) == 0

    out, _ = native(state, nb, packing, params, 1.03, config, Status.FLOWING.value)
    assert int(out.status) == Status.FLOWING and int(out.steps) == 0
    np.testing.assert_array_equal(out.x[0], state.s)


def test_batch_relaxes_each_replica_as_alone(small):
    """Under vmap one call relaxes every replica to its own end (spread over threads): each
    result is the single run's, bit for bit, a flowing replica included."""
    packing, state, nb, config = small
    sigmas = jnp.array([0.001, 0.05, 0.003, 0.002, 0.004])

    def one(sigma):
        params = hom.make_params(sigma=0.0)._replace(sigma=sigma)
        return _native(state, nb, packing, params, 1.03, config)[0]

    batch = jax.jit(jax.vmap(one))(sigmas)
    single = jax.jit(one)
    for k, sigma in enumerate(sigmas):
        alone = single(sigma)
        for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(batch), strict=True):
            np.testing.assert_array_equal(a, b[k])
    assert int(batch.status[1]) == Status.FLOWING and int(batch.status[0]) == 0


def test_cycle_of_stages_equals_fire_stages(small):
    """relax.relax_stages with the kernel (what run_cycles uses) against relax.fire_stages in
    XLA over one breathing cycle (sigma = 0.002, Delta = 0.01, 12 stages): the same state at
    the end, to the solver's tolerance, and the same cost to a few steps."""
    packing, state, nb, config = small
    params = hom.make_params(sigma=0.002, delta=0.01)
    scales = schedules.breathing_scales(params.delta, config.increments)
    finish = hom._finish(packing)
    x0 = (state.s, state.shift)

    def by_xla():
        def system_at(scale, x_start):
            return hom._system(packing, params, scale, x_start[1], config)

        fire = relax.fire_params(params.dt_max, params.v0)
        return relax.fire_stages(
            system_at, finish, x0, nb, state.wraps, scales, fire, config.max_steps
        )

    def by_kernel():
        def relax_one(scale, x, nb, status):
            return hom._relax_native(x, nb, packing, params, scale, config, status)[0]

        return relax.relax_stages(relax_one, finish, x0, nb, state.wraps, scales)

    ref, out = jax.jit(by_xla)(), jax.jit(by_kernel)()
    assert int(ref.status) == int(out.status) == 0 and int(out.failed_stage) == -1
    assert _periodic_gap(out.x[0], ref.x[0]) < 1e-8
    assert abs(float(out.x[1] - ref.x[1])) < 1e-6
    np.testing.assert_allclose(float(out.info.sigma_m), 0.002, atol=1e-8)
    assert abs(int(out.steps) - int(ref.steps)) <= 0.05 * int(ref.steps)
