"""The compiled relaxation engine (jaxcreep/native/fire.h with each scene's terms) against
the reference: the XLA loop (relax.relax) on the scene's own relax.System, on the same lists,
for both scenes."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import requires_native

from jaxcreep import disks, protocol, relax, schedules
from jaxcreep.status import Status

pytestmark = requires_native


def _relax(scene, state, nb, packing, params, phase, compiled, status0=0):
    context = scene.context(state, packing, params)
    system = scene.system(packing, params, context, phase, state, compiled)
    fire = relax.fire_params(params.dt_max, params.v0)
    return relax.relax(system, state, nb, fire, scene.max_steps, status0)


relax_jit = jax.jit(_relax, static_argnames=("scene", "compiled"))


def _periodic_gap(a, b):
    d = np.asarray(a) - np.asarray(b)
    return np.abs(d - np.round(d)).max()


@pytest.fixture(params=["homogeneous", "layered"])
def case(request, small, slope):
    """(scene, packing, state, nb, params, phase) of a breathing stage of each scene:
    homogeneous at sigma = 0.003, scale 1.03; the slope at g_x = 0.0007, Delta(y) at phase 0.7."""
    if request.param == "homogeneous":
        scene, packing, state, nb = small
        return scene, packing, state, nb, scene.make_params(sigma=0.003, delta=0.03), 1.0
    scene, packing, state, nb = slope
    return scene, packing, state, nb, scene.make_params(gx=0.0007, delta0=0.1, y0=30.0), 0.7


@pytest.mark.parametrize("steps, atol", [(5, 1e-14), (60, 1e-12), (100_000, 1e-8)])
def test_same_steps_as_fire_in_xla(case, steps, atol):
    """The same FIRE steps: capped runs agree to round-off (float64, 1e-16 relative, grown
    over 60 steps to far below 1e-12); converged runs (max|F| < 1e-8) reach the same
    equilibrium with the same number of steps, with rebuilds of the list on the way."""
    scene, packing, state, nb, params, phase = case
    scene = dataclasses.replace(scene, max_steps=steps)
    ref = relax_jit(scene, state, nb, packing, params, phase, False)
    out = relax_jit(scene, state, nb, packing, params, phase, True)
    capped = steps < 1000
    assert int(out.status) == int(ref.status) == (Status.NOT_CONVERGED if capped else 0)
    assert abs(int(out.steps) - int(ref.steps)) <= (0 if capped else 0.01 * int(ref.steps))
    assert _periodic_gap(out.x.s, ref.x.s) < atol
    for a, b in zip(out.x[1:], ref.x[1:], strict=True):  # shift and wraps, or image counts
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=100 * atol)
    for a, b in zip(out.info, ref.info, strict=True):
        np.testing.assert_allclose(float(a), float(b), rtol=0, atol=100 * atol)
    if not capped:  # the list was rebuilt by the engine where the relaxation moved
        assert not np.array_equal(np.asarray(out.aux.nbrs.reference_position), state.s)


def test_failures_are_the_same_as_in_xla(case):
    """Flowing, NaN, neighbor overflow inside the kernel, and an incoming status: the same
    status bits as the XLA loop, and no step where nothing may be done."""
    scene, packing, state, nb, params, phase = case
    if scene.name == "homogeneous":
        flowing = params._replace(sigma=jnp.asarray(0.05))
    else:  # far above the rest angle, and a short flow distance
        flowing = params._replace(gx=jnp.asarray(0.004), flow_distance=jnp.asarray(0.5))
    ref = relax_jit(scene, state, nb, packing, flowing, phase, False)
    out = relax_jit(scene, state, nb, packing, flowing, phase, True)
    assert int(out.status) == int(ref.status) == Status.FLOWING
    assert abs(int(out.steps) - int(ref.steps)) <= 0.05 * int(ref.steps)

    bad = packing._replace(radii=packing.radii.at[70].set(jnp.nan))
    out = relax_jit(scene, state, nb, bad, params, phase, True)
    assert int(out.status) == int(relax_jit(scene, state, nb, bad, params, phase, False).status)
    assert int(out.status) & Status.NAN and int(out.steps) == 0

    # A list of 50 slots whose reference positions are far away: the kernel builds at once
    # and overflows; the list says so, as the XLA refresh's does.
    short = disks.with_layout(nb, 50, nb.nbrs.cell_list_capacity)
    moved = dataclasses.replace(short.nbrs, reference_position=(state.s + 0.2) % 1.0)
    short = short._replace(nbrs=moved)
    out = relax_jit(scene, state, short, packing, params, phase, True)
    ref = relax_jit(scene, state, short, packing, params, phase, False)
    assert int(out.status) == int(ref.status) == Status.NEIGHBOR_OVERFLOW
    assert int(disks.neighbor_status(out.aux.nbrs)) == Status.NEIGHBOR_OVERFLOW
    assert int(out.steps) == 0

    out = relax_jit(scene, state, nb, packing, params, phase, True, Status.FLOWING.value)
    assert int(out.status) == Status.FLOWING and int(out.steps) == 0
    np.testing.assert_array_equal(out.x.s, state.s)


def test_escape_through_the_top_is_reported(slope):
    """The layered engine flags a disk that leaves the box in y (ESCAPED), as the XLA loop."""
    scene, packing, state, nb = slope
    params = scene.make_params()
    top = int(np.argmax(np.asarray(state.s[:, 1])))
    out_of_box = state._replace(s=state.s.at[top, 1].set(1.2))
    for compiled in (False, True):
        out = relax_jit(scene, out_of_box, nb, packing, params, 0.0, compiled)
        assert int(out.status) & Status.ESCAPED and int(out.steps) == 0


def test_batch_relaxes_each_replica_as_alone(small):
    """Under vmap one call relaxes every replica to its own end (spread over threads): each
    result is the single run's, bit for bit, a flowing replica included."""
    scene, packing, state, nb = small
    sigmas = jnp.array([0.001, 0.05, 0.003, 0.002, 0.004])

    def one(sigma):
        params = scene.make_params(delta=0.03)._replace(sigma=sigma)
        return _relax(scene, state, nb, packing, params, 1.0, True)

    batch = jax.jit(jax.vmap(one))(sigmas)
    single = jax.jit(one)
    for k, sigma in enumerate(sigmas):
        alone = single(sigma)
        for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(batch), strict=True):
            np.testing.assert_array_equal(a, b[k])
    assert int(batch.status[1]) == Status.FLOWING and int(batch.status[0]) == 0


def test_cycle_of_stages_equals_the_xla_stage_loop(case):
    """relax.relax_stages with the engine (a scan of one call per stage, what the cycles run)
    against its XLA while loop over one breathing cycle: the same state at the end, to the
    solver's tolerance, the same state at maximum expansion, and the same cost to a few
    steps."""
    scene, packing, state, nb, params, _ = case
    if scene.name == "homogeneous":
        params = params._replace(sigma=jnp.asarray(0.002), delta=jnp.asarray(0.01))
    context = scene.context(state, packing, params)
    phases = schedules.breathing_phases(scene.increments)
    fire = relax.fire_params(params.dt_max, params.v0)

    def stages(compiled):
        def system_at(phase, x_start):
            return scene.system(packing, params, context, phase, x_start, compiled)

        def finish(x, aux):
            return scene.finish(packing, x, aux)

        mark = scene.increments - 1
        return relax.relax_stages(
            system_at, finish, state, nb, phases, fire, scene.max_steps, mark=mark
        )

    ref, out = jax.jit(lambda: stages(False))(), jax.jit(lambda: stages(True))()
    assert int(ref.status) == int(out.status) == 0 and int(out.failed_stage) == -1
    assert _periodic_gap(out.x.s, ref.x.s) < 1e-8
    assert _periodic_gap(out.marked.s, ref.marked.s) < 1e-8
    assert _periodic_gap(out.marked.s, state.s) > 1e-6  # the top of the cycle is elsewhere
    assert abs(int(out.steps) - int(ref.steps)) <= 0.05 * int(ref.steps)


def test_tilt_stages_and_their_failure(slope):
    """The layered loading raises g_x / g_y by tilt_step: ceil(ratio / step) stages ending
    on the ratio itself; a slope tilted far above its rest angle flows, and the failing
    stage is named."""
    scene, packing, state, nb = slope
    params = scene.make_params(gx=0.0008, gy=0.01)
    ratio, count = scene.tilt_ratios(params)
    assert int(count) == 16
    np.testing.assert_allclose([float(ratio(k)) for k in (0, 14, 15)], [0.005, 0.075, 0.08])
    out, rec = protocol.load(scene, state, nb, packing, params)
    assert int(out.status) == 0 and int(rec.status) == 0 and int(out.failed_stage) == -1
    steep = scene.make_params(gx=0.004, gy=0.01, tilt_step=0.1, flow_distance=0.5)
    out, _ = protocol.load(scene, state, nb, packing, steep)
    assert int(out.status) & Status.FLOWING and int(out.failed_stage) >= 0
    assert "tilting: the slope flowed at gx/gy" in scene.load_where(steep, int(out.failed_stage))
