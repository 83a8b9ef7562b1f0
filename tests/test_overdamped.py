"""The overdamped solver (the paper's dynamics): stability bound, fixed points, failures."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
import reference

from jaxcreep import boxes, io, overdamped, protocol, runner
from jaxcreep.physics import layered as lay
from jaxcreep.solvers import Overdamped
from jaxcreep.status import Status


@pytest.fixture(scope="module")
def held(small):
    """The small packing relaxed at sigma = 0.003 (quasistatic)."""
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.003, delta=0.0)
    state, nb, *_ = protocol.relax_state(scene, state, packing, params, nb)
    return scene, packing, state, nb, params


def test_time_step_above_the_euler_bound_is_refused(held):
    scene, packing, state, nb, params = held
    bound = scene.euler_bound(state, nb, packing, params)
    assert 0.05 < bound < 1.0  # lambda_max of order 2 V0 z
    overdamped.check_time_step(0.5 * bound, bound)
    with pytest.raises(ValueError, match="dt must be <="):
        overdamped.check_time_step(bound, bound)
    with pytest.raises(ValueError, match="period must be in"):
        Overdamped.make(dt=0.1, period=0.1)


def test_equilibrium_at_held_stress_stays_put(held):
    """Delta = 0 at the stress it was relaxed at: a fixed point of both equations."""
    scene, packing, state, nb, params = held
    dyn = Overdamped.make(dt=0.1, period=300.0)
    st, _, status, rec = protocol.run_cycles(scene, state, nb, packing, params, 2, solver=dyn)
    assert int(status) == 0 and np.all(np.asarray(rec.steps) == 3000)
    strain0 = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    np.testing.assert_allclose(np.asarray(rec.strain), strain0, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(rec.stress), 0.003, rtol=0, atol=1e-8)


def test_nan_is_located_at_its_step(held):
    scene, packing, state, nb, params = held
    bad = packing._replace(radii=packing.radii.at[7].set(jnp.nan))
    dyn = Overdamped.make(dt=0.1, period=100.0)
    _, _, status, rec = protocol.run_cycles(scene, state, nb, bad, params, 2, solver=dyn)
    assert int(status) & Status.NAN
    assert int(rec.failed_increment[0]) == 1  # the first Euler step sees it
    assert int(rec.steps[1]) == 0  # and nothing runs after it


def test_other_parameter_values_compile_nothing(held):
    scene, packing, state, nb, params = held
    args = (scene, state, nb, packing)
    protocol.run_cycles(*args, params, 1, solver=Overdamped.make(dt=0.1, period=50.0))
    # (hold = 0 below: the ramps only, whose step count is known)
    before = protocol.run_cycles._cache_size()
    p = scene.make_params(sigma=0.002, delta=0.01)
    dyn = Overdamped.make(eta=0.05, dt=0.08, period=80.0, hold=0.0)
    _, _, status, rec = protocol.run_cycles(*args, p, 1, solver=dyn)
    assert int(status) == 0 and int(rec.steps[0]) == 1000
    assert protocol.run_cycles._cache_size() == before


def test_small_breathing_stays_in_its_basin(held):
    """Delta = 0.002 (elastic), no hold: the overdamped cycle ends off the minimum (it lags
    the box along slow modes), but a relaxation brings it back to the very start; no event."""
    scene, packing, state, nb, params = held
    p = scene.make_params(sigma=0.003, delta=0.002)
    dyn = Overdamped.make(dt=0.1, period=2000.0, hold=0.0)  # no hold: the lag
    st, _, status, rec = protocol.run_cycles(scene, state, nb, packing, p, 1, solver=dyn)
    assert int(status) == 0
    strain0 = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    assert abs(float(rec.strain[0]) - strain0) > 1e-4  # the lag is real and visible
    back, _, _, steps, code = protocol.relax_state(scene, st, packing, params, nb)
    assert code == 0 and steps > 0
    strain = float(boxes.strain(back.shift, back.wraps, packing.lengths))
    assert abs(strain - strain0) < 1e-8
    np.testing.assert_allclose(back.s, state.s, rtol=0, atol=1e-6)


@pytest.mark.parametrize("factor, unstable", [(0.9, False), (1.2, True)])
def test_unstable_time_step_is_detected_not_returned(held, factor, unstable):
    """Bypassing the check: above 2/lambda_max Euler oscillates with growing amplitude
    (the energy climbs while the strain looks plausible); the cycle stops as UNSTABLE
    at the step it happened. Just below the bound the same cycle runs clean."""
    scene, packing, state, nb, params = held
    bound = scene.euler_bound(state, nb, packing, params)
    p = scene.make_params(sigma=0.003, delta=0.02)
    dyn = Overdamped.make(dt=factor * bound, period=2000 * bound, hold=0.0)
    _, _, status, rec = protocol.run_cycles(scene, state, nb, packing, p, 1, solver=dyn)
    if unstable:
        assert int(status) & Status.UNSTABLE
        assert 0 < int(rec.failed_increment[0]) < int(overdamped.cycle_steps(dyn))
    else:
        assert int(status) == 0 and int(rec.steps[0]) == int(overdamped.cycle_steps(dyn))


def test_stiff_contacts_move_the_bound_and_the_runner_refuses(held, tmp_path):
    """lambda_max is linear in V0: a hundredfold stiffer contact needs a hundredfold
    smaller dt, and the runner says so before cycling."""
    scene, packing, state, nb, params = held
    bound = scene.euler_bound(state, nb, packing, params)
    stiff = scene.euler_bound(state, nb, packing, params._replace(v0=jnp.asarray(100.0)))
    assert stiff == pytest.approx(bound / 100, rel=1e-4)
    with pytest.raises(ValueError, match=r"dt must be <= 0\.00\d+ here"):
        runner.run(
            scene,
            tmp_path / "stiff.h5",
            sigma=0.3,
            delta=0.02,
            cycles=1,
            transient=0,
            seed=3,
            progress=False,
            v0=100.0,
            force_tol=1e-6,
            stress_tol=1e-6,
            solver="overdamped",
            dt=0.1,
        )


def test_a_new_layered_overdamped_run_passes_its_time_step_check(tmp_path, layered_kwargs):
    """The runner checks the Euler step against each point's bound before the first cycle,
    on the host state of a new run (the layered context updates arrays with jax's .at: it
    failed there on numpy arrays)."""
    kw = dict(layered_kwargs, cycles=1, transient=0)
    res = runner.run(out=tmp_path / "lod.h5", solver="overdamped", period=200.0, hold=0.0, **kw)
    assert res["status"] == 0 and int(res["cycles"]["steps"][1]) == 2000


def test_overdamped_run_file_names_its_solver(tmp_path, run_kwargs):
    kw = dict(run_kwargs, cycles=1, transient=0)
    res = runner.run(out=tmp_path / "od.h5", solver="overdamped", period=500.0, hold=0.0, **kw)
    attrs, data = io.read(tmp_path / "od.h5")
    assert attrs["solver"] == "overdamped"
    assert (attrs["eta"], attrs["dt"], attrs["period"], attrs["hold"]) == (0.03, 0.1, 500.0, 0.0)
    assert attrs["period_used"] == pytest.approx(500.0, rel=1e-14)  # 5000 even steps of 0.1
    assert int(data["cycles/steps"][1]) == 5000 and int(res["cycles"]["status"][1]) == 0
    scene = kw["scene"]
    fire = runner.run_attrs(scene, scene.make_params(), protocol.FIRE, scene.Setup())
    assert fire["solver"] == "fire" and "period" not in fire
    # A period that is no even number of steps is run as the nearest one, and recorded so.
    odd = runner.run_attrs(
        scene, scene.make_params(), Overdamped.make(period=500.55), scene.Setup()
    )
    assert odd["period"] == 500.55 and odd["period_used"] == pytest.approx(500.6, rel=1e-14)


def test_layered_overdamped_converges_to_quasistatic_with_the_period(slope):
    """The layered scene under dr/dt = F. Frozen disks never move; Delta0 = 0 leaves the
    tilted slope at rest; with breathing (Delta0 = 0.01) the advance of the top fifth over
    one cycle without holds approaches the quasistatic cycle's as the period grows: ten times
    the period,
    at least five times closer. The quasistatic reference takes 40 increments per half
    cycle: with the tests' 6, a small slip that the overdamped cycle and finer increments
    both find can be stepped over (measured on one deposit: 6 increments 2.4e-7, 40
    increments 1.4e-3, overdamped at period 2e4 1.8e-3; ratios 8-9x with 40)."""
    scene, packing, state, nb = slope
    params = scene.make_params(gx=0.0005, delta0=0.0, y0=35.0)
    loaded, _ = protocol.load(scene, state, nb, packing, params)
    state, nb = loaded.x, loaded.aux
    overdamped.check_time_step(0.1, scene.euler_bound(state, nb, packing, params))
    r0 = np.asarray(lay.unwrapped(state, packing))
    frozen = np.asarray(packing.frozen)
    top = r0[:, 1] > np.percentile(r0[~frozen, 1], 80)

    def run(delta0, period, where=scene):
        p = params._replace(delta0=jnp.asarray(delta0))
        solver = protocol.FIRE if period is None else Overdamped.make(period=period, hold=0.0)
        _, _, status, rec = protocol.run_cycles(where, state, nb, packing, p, 1, solver=solver)
        assert int(status) == 0
        dx = np.asarray(rec.x[0]) - r0[:, 0]
        np.testing.assert_array_equal(dx[frozen], 0.0)
        return dx[top].mean()

    # At rest: the tilted slope is relaxed to max|F| < force_tol = 1e-8, so in t = 2000 at
    # unit mobility no disk can drift more than 2e-5 (measured: about 1e-6).
    assert abs(run(0.0, 2000.0)) < 1e-8 * 2000
    fine = dataclasses.replace(scene, increments=40)
    quasistatic = run(0.01, None, fine)
    short, long_ = run(0.01, 2000.0), run(0.01, 20000.0)
    assert abs(short - quasistatic) > 1e-4  # the lag is real at the short period
    assert abs(long_ - quasistatic) < abs(short - quasistatic) / 5


def test_hold_ends_at_equilibrium(held):
    """The paper's protocol: each extreme is held until nothing moves. After an elastic
    cycle (Delta = 0.002) with holds, the state is an equilibrium of the all-pairs numpy
    forces at the held stress, and the same as the start (the cycle returns to its minimum);
    without holds it is not. A hold bound too short to converge says NOT_CONVERGED."""
    scene, packing, state, nb, params = held
    p = scene.make_params(sigma=0.003, delta=0.002)
    dyn = Overdamped.make(dt=0.1, period=2000.0, hold=2e5)
    st, _, status, rec = protocol.run_cycles(scene, state, nb, packing, p, 1, solver=dyn)
    assert int(status) == 0 and int(rec.steps[0]) > 20000  # the holds took steps
    box = np.asarray(boxes.box_matrix(packing.lengths, st.shift, jnp.ones(2)))
    r = np.asarray(boxes.cartesian(st.s, box))
    _, f, sxy = reference.energy_forces_stress(
        r, np.asarray(packing.radii), box[0, 0], box[1, 1], box[0, 1]
    )
    assert np.abs(f).max() < 2 * float(p.force_tol)  # converged to max|F| < force_tol
    assert abs(sxy - 0.003) < 2 * float(p.stress_tol)
    strain0 = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    assert abs(float(rec.strain[0]) - strain0) < 1e-6
    short = dataclasses.replace(dyn, hold=jnp.asarray(5.0))  # 50 steps of hold: not enough
    _, _, status, _ = protocol.run_cycles(scene, state, nb, packing, p, 1, solver=short)
    assert int(status) == Status.NOT_CONVERGED
