"""Stiff and extreme cases: a correct result or a clear error, never a hang or a silent NaN."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcreep import disks, runner
from jaxcreep.scenes import homogeneous as hom
from jaxcreep.status import SimulationError, Status


def test_large_breathing_amplitude_runs_and_holds_sigma(small):
    packing, state, nb, config = small
    params = hom.make_params(sigma=0.003, delta=0.3)
    nb = hom.allocate(state, packing, config, 0.3)
    state, nb, info, steps, status = hom.relax_state(state, packing, config, params, nb)
    _, _, status, rec = hom.run_cycles(state, nb, packing, params, config, 1)
    assert int(status) == 0
    np.testing.assert_allclose(float(rec.stress[0]), 0.003, atol=float(params.stress_tol))


@pytest.mark.parametrize("v0", [0.01, 100.0])
def test_soft_and_stiff_contacts_converge(small, v0):
    """The FIRE step scales as V0^-1/2, so stiffness changes the time scale, not stability."""
    packing, state, nb, config = small
    # Same stress in units of V0: sigma = 0.003 V0.
    params = hom.make_params(
        sigma=0.003 * v0, delta=0.05, v0=v0, force_tol=1e-8 * v0, stress_tol=1e-8 * v0
    )
    state, nb, info, steps, status = hom.relax_state(state, packing, config, params, nb)
    assert status == 0
    assert abs(float(info.sigma_m) - 0.003 * v0) < 1e-8 * v0


def test_nan_inside_the_loop_is_located(small, tmp_path):
    """A NaN radius poisons the forces: reported as NAN, with where it happened."""
    packing, state, nb, config = small
    bad = packing._replace(radii=packing.radii.at[5].set(jnp.nan))
    params = hom.make_params(sigma=0.003, delta=0.05)
    with pytest.raises(SimulationError, match="nan"):
        hom.relax_state(state, bad, config, params, nb)
    _, _, status, rec = hom.run_cycles(state, nb, bad, params, config, 1)
    assert int(status) & Status.NAN
    assert int(rec.failed_increment[0]) == 0


def test_below_jamming_cannot_hold_stress(tmp_path):
    """At packing fraction 0.6 there is no rigidity: the shift runs away and it is reported."""
    with pytest.raises(SimulationError, match="flowing|not_converged"):
        runner.homogeneous(
            tmp_path / "loose.h5",
            n=100,
            sigma=0.002,
            delta=0.05,
            cycles=1,
            packing_fraction=0.6,
            progress=False,
            config=hom.HomogeneousConfig(n=100, increments=6, max_steps=20_000),
        )


def test_too_few_disks_for_the_box_is_refused():
    with pytest.raises(ValueError, match="n must be large enough"):
        hom.random_packing(0, 16, radius_ratio=2.0)


def test_neighbor_overflow_is_reallocated_and_rerun_identically(small):
    """A list far too small overflows inside the compiled chunk; the host grows it and
    reruns the chunk, and the result equals a run that never overflowed."""
    from jaxcreep.disks import with_layout

    packing, state, nb, config = small
    params = hom.make_params(sigma=0.003, delta=0.08)
    tiny = with_layout(nb, 16, nb.nbrs.cell_list_capacity)
    calls = []

    def grow(n):
        calls.append(n.nbrs.max_occupancy)
        return hom.grow(n, state, packing, config, params)

    def run(n):
        out = hom.run_cycles(state, n, packing, params, config, 1)
        return out[2], out

    status, out, used = disks.with_reallocation(run, grow, tiny, "test")
    assert calls == [16] and used.nbrs.max_occupancy > 16 and status == 0
    _, _, status_ok, rec_ok = hom.run_cycles(state, nb, packing, params, config, 1)
    assert int(status_ok) == 0
    np.testing.assert_array_equal(np.asarray(out[3].strain), np.asarray(rec_ok.strain))
    np.testing.assert_array_equal(np.asarray(out[3].positions), np.asarray(rec_ok.positions))


def test_float32_tolerance_below_its_floor_is_refused(small):
    """float32 resolves forces only to about 4 V0 l eps: asking for less is refused up front,
    and (bypassing the check) FIRE really stalls there instead of converging."""
    packing, state, nb, config = small

    def cast(tree):
        return jax.tree.map(
            lambda a: a.astype(jnp.float32) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
        )

    pk, st = cast(packing), cast(state)
    nb32 = hom.Neighbors(cast(nb.nbrs), nb.box_ref.astype(jnp.float32))
    floor = hom.force_floor(pk, hom.make_params(jnp.float32))
    assert 1e-5 < floor < 2e-5  # l = 28, eps = 2^-23
    with pytest.raises(ValueError, match="force_tol must be >= .* in float32"):
        hom.relax_state(st, pk, config, hom.make_params(jnp.float32, sigma=0.003), nb32)
    ok = hom.make_params(jnp.float32, sigma=0.003, force_tol=3 * floor, stress_tol=1e-6)
    assert hom.relax_state(st, pk, config, ok, nb32)[4] == 0
    below = ok._replace(force_tol=jnp.float32(floor / 3))
    capped = dataclasses.replace(config, max_steps=5000)
    out = hom.relax_jit(st, nb32, pk, below, jnp.float32(1.0), capped)
    assert int(out[4]) & Status.NOT_CONVERGED
    assert float(out[2].max_force) > floor / 3
