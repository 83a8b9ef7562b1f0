"""The overdamped solver (the paper's dynamics): stability bound, fixed points, failures."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxcreep import boxes, overdamped
from jaxcreep.scenes import homogeneous as hom
from jaxcreep.status import Status


@pytest.fixture(scope="module")
def held(small):
    """The small packing relaxed at sigma = 0.003 (quasistatic)."""
    packing, state, nb, config = small
    params = hom.make_params(sigma=0.003, delta=0.0)
    state, nb, *_ = hom.relax_state(state, packing, config, params, nb)
    return packing, state, nb, config, params


def test_time_step_above_the_euler_bound_is_refused(held):
    packing, state, nb, config, params = held
    bound = overdamped.stability_bound(state, nb, packing, params)
    assert 0.05 < bound < 1.0  # lambda_max of order 2 V0 z
    ok = overdamped.make_dynamics(dt=0.5 * bound, period=100.0)
    assert overdamped.check_time_step(state, nb, packing, params, ok) == pytest.approx(bound)
    with pytest.raises(ValueError, match="dt must be <="):
        overdamped.check_time_step(
            state, nb, packing, params, overdamped.make_dynamics(dt=bound, period=100.0)
        )
    with pytest.raises(ValueError, match="period must be in"):
        overdamped.make_dynamics(dt=0.1, period=0.1)


def test_equilibrium_at_held_stress_stays_put(held):
    """Delta = 0 at the stress it was relaxed at: a fixed point of both equations."""
    packing, state, nb, config, params = held
    dyn = overdamped.make_dynamics(dt=0.1, period=300.0)
    st, _, status, rec = overdamped.run_cycles(state, nb, packing, params, dyn, config, 2)
    assert int(status) == 0 and np.all(np.asarray(rec.steps) == 3000)
    strain0 = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    np.testing.assert_allclose(np.asarray(rec.strain), strain0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(rec.stress), 0.003, rtol=0, atol=1e-8)


def test_nan_is_located_at_its_step(held):
    packing, state, nb, config, params = held
    bad = packing._replace(radii=packing.radii.at[7].set(jnp.nan))
    dyn = overdamped.make_dynamics(dt=0.1, period=100.0)
    _, _, status, rec = overdamped.run_cycles(state, nb, bad, params, dyn, config, 2)
    assert int(status) & Status.NAN
    assert int(rec.failed_increment[0]) == 1  # the first Euler step sees it
    assert int(rec.steps[1]) == 0  # and nothing runs after it


def test_other_parameter_values_compile_nothing(held):
    packing, state, nb, config, params = held
    args = (state, nb, packing)
    overdamped.run_cycles(*args, params, overdamped.make_dynamics(dt=0.1, period=50.0), config, 1)
    before = overdamped.run_cycles._cache_size()
    p = hom.make_params(sigma=0.002, delta=0.01)
    dyn = overdamped.make_dynamics(eta=0.05, dt=0.08, period=80.0)
    _, _, status, rec = overdamped.run_cycles(*args, p, dyn, config, 1)
    assert int(status) == 0 and int(rec.steps[0]) == 1000
    assert overdamped.run_cycles._cache_size() == before


def test_small_breathing_stays_in_its_basin(held):
    """Delta = 0.002 (elastic): the overdamped cycle ends off the minimum (it lags the box
    along slow modes), but a relaxation brings it back to the very start; no event."""
    packing, state, nb, config, params = held
    p = hom.make_params(sigma=0.003, delta=0.002)
    dyn = overdamped.make_dynamics(dt=0.1, period=2000.0)
    st, _, status, rec = overdamped.run_cycles(state, nb, packing, p, dyn, config, 1)
    assert int(status) == 0
    strain0 = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    assert abs(float(rec.strain[0]) - strain0) > 1e-4  # the lag is real and visible
    back, _, _, steps, code = hom.relax_state(st, packing, config, params, nb)
    assert code == 0 and steps > 0
    strain = float(boxes.strain(back.shift, back.wraps, packing.lengths))
    assert abs(strain - strain0) < 1e-8
    np.testing.assert_allclose(back.s, state.s, rtol=0, atol=1e-6)
