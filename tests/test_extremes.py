"""Stiff and extreme cases: a correct result or a clear error, never a hang or a silent NaN."""

import dataclasses
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference

from jaxcreep import boxes, disks, protocol, runner
from jaxcreep.physics.homogeneous import Setup, ShearState
from jaxcreep.scenes.homogeneous import Homogeneous
from jaxcreep.status import SimulationError, Status


def test_large_breathing_amplitude_runs_and_holds_sigma(small):
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.003, delta=0.3)
    nb = scene.allocate(state, packing, params)
    state, nb, info, steps, status = protocol.relax_state(scene, state, packing, params, nb)
    _, _, status, rec = protocol.run_cycles(scene, state, nb, packing, params, 1)
    assert int(status) == 0
    np.testing.assert_allclose(float(rec.stress[0]), 0.003, atol=float(params.stress_tol))


@pytest.mark.parametrize("v0", [0.01, 100.0])
def test_soft_and_stiff_contacts_converge(small, v0):
    """The FIRE step scales as V0^-1/2, so stiffness changes the time scale, not stability."""
    scene, packing, state, nb = small
    # Same stress in units of V0: sigma = 0.003 V0.
    params = scene.make_params(
        sigma=0.003 * v0, delta=0.05, v0=v0, force_tol=1e-8 * v0, stress_tol=1e-8 * v0
    )
    state, nb, info, steps, status = protocol.relax_state(scene, state, packing, params, nb)
    assert status == 0
    assert abs(float(info.sigma_m) - 0.003 * v0) < 1e-8 * v0


def test_nan_inside_the_loop_is_located(small, tmp_path):
    """A NaN radius poisons the forces: reported as NAN, with where it happened."""
    scene, packing, state, nb = small
    bad = packing._replace(radii=packing.radii.at[5].set(jnp.nan))
    params = scene.make_params(sigma=0.003, delta=0.05)
    with pytest.raises(SimulationError, match="nan"):
        protocol.relax_state(scene, state, bad, params, nb)
    _, _, status, rec = protocol.run_cycles(scene, state, nb, bad, params, 1)
    assert int(status) & Status.NAN
    assert int(rec.failed_increment[0]) == 0


def test_below_jamming_cannot_hold_stress(tmp_path):
    """At packing fraction 0.6 there is no rigidity: the shift runs away and it is reported."""
    with pytest.raises(SimulationError, match="flowing|not_converged"):
        runner.run(
            Homogeneous(n=100, increments=6, max_steps=20_000),
            tmp_path / "loose.h5",
            sigma=0.002,
            delta=0.05,
            cycles=1,
            transient=0,
            setup=Setup(packing_fraction=0.6),
            progress=False,
        )


def test_too_few_disks_for_the_box_is_refused():
    """N = 16 at the paper's density: a box of side 10.8 cannot hold the neighbor cutoff
    twice (minimum image); the message gives the smallest N, and that N runs."""
    with pytest.raises(ValueError, match=r"n must be >= (\d+) at packing fraction") as err:
        Homogeneous(n=16).random_packing(0)
    smallest = int(re.search(r">= (\d+)", str(err.value)).group(1))
    assert 16 < smallest < 25
    Homogeneous(n=smallest).random_packing(0)
    with pytest.raises(ValueError, match="n must be >="):
        Homogeneous(n=smallest - 1).random_packing(0)


def test_sixteen_disks_run_in_a_looser_box():
    """N = 16 itself runs where the box allows it (packing fraction 0.8): one cycle that
    holds its stress or reports flowing, nothing silent."""
    scene = Homogeneous(n=16, increments=4)
    packing, state, nb, _ = scene.prepare(0, setup=Setup(packing_fraction=0.8))
    params = scene.make_params(sigma=0.001, delta=0.05)
    state, nb, info, steps, status = protocol.relax_state(scene, state, packing, params, nb)
    assert status in (0, Status.FLOWING)
    if status == 0:
        _, _, code, rec = protocol.run_cycles(scene, state, nb, packing, params, 1)
        assert int(code) in (0, Status.FLOWING)
        if int(code) == 0:
            assert abs(float(rec.stress[0]) - 0.001) < 1e-8


def test_sigma_zero_has_no_mean_drift(small):
    """At sigma = 0 the protocol is symmetric under the mirror x -> -x (which maps the shift
    to -shift): the mirrored packing must creep by exactly minus the original's strain,
    cycle by cycle, so the ensemble mean drift is zero; any x bias in the Lees-Edwards
    shift, the feedback or the breathing would break this."""
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.0, delta=0.08)
    mirrored = ShearState(
        jnp.stack([(1.0 - state.s[:, 0]) % 1.0, state.s[:, 1]], 1), -state.shift, -state.wraps
    )
    strains = []
    for st in (state, mirrored):
        _, _, status, rec = protocol.run_cycles(scene, st, nb, packing, params, 2)
        assert int(status) == 0
        strains.append(np.asarray(rec.strain))
    assert np.abs(strains[0]).max() > 1e-6  # it does move
    np.testing.assert_allclose(strains[1], -strains[0], rtol=0, atol=1e-9)


def test_dense_packing_holds_stress():
    """Packing fraction 1.1 (overlaps of order 0.1 r_min): prepared, relaxed at sigma and
    cycled to the default tolerances, the stress held after the cycle."""
    scene = Homogeneous(n=100, increments=6)
    packing, state, nb, _ = scene.prepare(1, setup=Setup(packing_fraction=1.1))
    params = scene.make_params(sigma=0.01, delta=0.05)
    state, nb, info, steps, status = protocol.relax_state(scene, state, packing, params, nb)
    assert status == 0
    _, _, code, rec = protocol.run_cycles(scene, state, nb, packing, params, 1)
    assert int(code) == 0
    assert abs(float(rec.stress[0]) - 0.01) < 1e-8


@pytest.mark.parametrize("ratio", [1.4, 3.0])
def test_other_radius_ratios_match_numpy_and_cycle(ratio):
    """Radii uniform in [1, ratio]: forces, energy and stress of a random (overlapping)
    placement in a sheared box against the all-pairs numpy reference, then a relaxed
    packing that cycles and holds its stress."""
    scene = Homogeneous(n=100, increments=6, radius_ratio=ratio)
    packing, state = scene.random_packing(2)
    radii = np.asarray(packing.radii)
    assert radii.min() >= 1.0 and radii.max() <= ratio and radii.max() > 0.9 * ratio
    state = state._replace(shift=jnp.asarray(3.1))
    nb = scene.allocate(state, packing, scene.make_params())
    box = boxes.box_matrix(packing.lengths, state.shift, jnp.ones(2))
    u, g_s, g_box = disks.energy_and_gradients(state.s, nb.nbrs, box, packing.radii, 1.0)
    lx, ly = (float(v) for v in packing.lengths)
    r = np.asarray(boxes.cartesian(state.s, box))
    u_ref, f_ref, sxy_ref = reference.energy_forces_stress(r, radii, lx, ly, 3.1)
    assert u_ref > 1.0
    # float64 sums of O(100) terms of O(1): ~1e-13 relative.
    np.testing.assert_allclose(float(u), u_ref, rtol=1e-12)
    f = -np.asarray(g_s) @ np.linalg.inv(np.asarray(box))
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-11 * np.abs(f_ref).max())
    np.testing.assert_allclose(float(boxes.shear_stress(g_box, box)), sxy_ref, rtol=1e-11)

    packing, state, nb, _ = scene.prepare(2)
    assert np.asarray(packing.radii).max() > 0.9 * ratio  # the scene's own radius ratio
    params = scene.make_params(sigma=0.002, delta=0.05)
    state, nb, info, steps, status = protocol.relax_state(scene, state, packing, params, nb)
    assert status == 0
    _, _, code, rec = protocol.run_cycles(scene, state, nb, packing, params, 1)
    assert int(code) == 0 and abs(float(rec.stress[0]) - 0.002) < 1e-8


def test_neighbor_overflow_is_reallocated_and_rerun_identically(small):
    """A list far too small overflows inside the compiled chunk; the host grows it and
    reruns the chunk, and the result equals a run that never overflowed."""
    from jaxcreep.disks import with_layout

    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.003, delta=0.08)
    tiny = with_layout(nb, 16, nb.nbrs.cell_list_capacity)
    calls = []

    def grow(n):
        calls.append(n.nbrs.max_occupancy)
        return disks.grown(n)

    def run(n):
        out = protocol.run_cycles(scene, state, n, packing, params, 1)
        return out[2], out

    status, out, used = disks.with_reallocation(run, grow, tiny, "test")
    assert calls[:2] == [16, 32] and used.nbrs.max_occupancy >= 16 * 2 ** len(calls)
    assert status == 0
    _, _, status_ok, rec_ok = protocol.run_cycles(scene, state, nb, packing, params, 1)
    assert int(status_ok) == 0
    np.testing.assert_array_equal(np.asarray(out[3].strain), np.asarray(rec_ok.strain))
    np.testing.assert_array_equal(np.asarray(out[3].positions), np.asarray(rec_ok.positions))


def test_float32_tolerance_below_its_floor_is_refused(small):
    """float32 resolves forces only to about 4 V0 l eps: asking for less is refused up front,
    and (bypassing the check) FIRE really stalls there instead of converging."""
    scene, packing, state, nb = small

    def cast(tree):
        return jax.tree.map(
            lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
        )

    pk, st = cast(packing), cast(state)
    nb32 = cast(nb)
    floor = scene.force_floor(pk, scene.make_params(jnp.float32))
    assert 1e-5 < floor < 2e-5  # l = 28, eps = 2^-23
    with pytest.raises(ValueError, match="force_tol must be >= .* in float32"):
        protocol.relax_state(scene, st, pk, scene.make_params(jnp.float32, sigma=0.003), nb32)
    ok = scene.make_params(jnp.float32, sigma=0.003, force_tol=3 * floor, stress_tol=1e-6)
    assert protocol.relax_state(scene, st, pk, ok, nb32)[4] == 0
    below = ok._replace(force_tol=jnp.float32(floor / 3))
    capped = dataclasses.replace(scene, max_steps=5000)
    out = protocol.relax_at(capped, st, nb32, pk, below, jnp.float32(0.0))
    assert int(out.status) & Status.NOT_CONVERGED
    assert float(out.info.max_force) > floor / 3
