"""The slow-shift solver: the disks relaxed at fixed shift, the shift moved until sigma_m =
sigma; checked against the numpy reference stress, against FIRE on an elastic step, and
the compiled fixed-shift relaxation against the XLA loop."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from conftest import requires_native

from jaxcreep import boxes, protocol, relax, runner, slow_shift, solver, solvers
from jaxcreep.solvers import Overdamped, SlowShift
from jaxcreep.status import Status


@functools.partial(jax.jit, static_argnames=("scene", "compiled"))
def _slow(scene, state, nb, packing, params, slow, phase, time, compiled):
    context = scene.context(state, packing, params)
    frame = solver.Frame(packing, params, context, compiled)
    return slow.increment(scene, frame, phase, state, nb, time, None, 0)[0]


@functools.partial(jax.jit, static_argnames=("scene", "compiled"))
def _fixed(scene, state, nb, packing, params, phase, compiled):
    context = scene.context(state, packing, params)
    system = scene.system(packing, params, context, phase, state, compiled, fixed_shift=True)
    fire = relax.fire_params(params.dt_max, params.v0)
    return relax.relax(system, state, nb, fire, scene.max_steps)


def _compiled(nb):
    from jaxcreep import disks

    return bool(disks.native_lists(nb.nbrs))


@pytest.fixture(scope="module")
def held(small):
    """The small packing relaxed by FIRE at sigma = 0.002 in the square box."""
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.002, delta=0.06)
    state, nb, *_ = protocol.relax_state(scene, state, packing, params, nb)
    return scene, packing, state, nb, params


def test_moves_the_shift_until_the_reference_stress_is_sigma(held):
    """From the equilibrium at 0.002, hold 0.0035: the end state is an equilibrium at the
    new stress by the numpy pair sums (max |F| and |sigma_m - sigma| at the tolerances,
    1e-8, up to the float64 round-off of a sum over ~300 pairs), and the shift moved
    forward."""
    scene, packing, state, nb, params = held
    p = params._replace(sigma=jnp.asarray(0.0035))
    slow = SlowShift.make(shift_step=1e-3)
    out = _slow(scene, state, nb, packing, p, slow, 0.0, np.inf, _compiled(nb))
    assert int(out.status) == 0
    assert float(out.x.shift) > float(state.shift)
    _assert_equilibrium(scene, packing, out.x, 0.0035)


def _assert_equilibrium(scene, packing, x, sigma):
    """``x`` is an equilibrium at ``sigma`` by the numpy pair sums: max |F| and |sigma_m -
    sigma| within the tolerances 1e-8, up to the float64 round-off of a sum over ~300
    pairs."""
    lx, ly = (float(v) for v in packing.lengths)
    r = np.asarray(boxes.cartesian(x.s, scene.box(x, packing)))
    _, forces, stress = reference.energy_forces_stress(
        r, np.asarray(packing.radii), lx, ly, float(x.shift)
    )
    assert np.abs(forces).max() < 1e-8 * (1 + 1e-6)
    assert abs(stress - sigma) < 1e-8 * (1 + 1e-6)


def test_an_elastic_step_reaches_fires_minimum(held):
    """A stress step of 1e-5 from an equilibrium: no contact opens or closes, the basin has
    one minimum, and FIRE on disks and shift together finds the same one (to the distance
    the force tolerance allows, max|F| / lambda_min ~ 1e-8 / 1e-3), whether the slow-shift
    solver relaxes the disks by FIRE or by the gradient flow."""
    scene, packing, state, nb, params = held
    p = params._replace(sigma=jnp.asarray(0.00201))
    fire, *_ = protocol.relax_state(scene, state, packing, p, nb)
    for inner in (None, 0.1):  # the disks relaxed by FIRE, or by the gradient flow
        slow = SlowShift.make(shift_step=1e-3, gradient_dt=inner)
        out = _slow(scene, state, nb, packing, p, slow, 0.0, np.inf, _compiled(nb))
        assert int(out.status) == 0
        assert abs(float(out.x.shift) - float(fire.shift)) < 1e-4
        d = np.asarray(out.x.s - fire.s)
        assert np.abs(d - np.round(d)).max() * float(packing.lengths[0]) < 1e-4


def test_an_increment_moves_the_shift_as_the_feedback_does_in_its_time(held):
    """An increment of a ramp: with period 0 the shift is the start's bit for bit and the
    stress is off sigma (no NOT_CONVERGED: it is not held there). On an elastic branch (a
    stress step of 1e-5 from an equilibrium) the residual r = sigma - sigma_m decays in a
    time t as exp(-eta k t), k = d sigma_m / d shift measured by a hold: the moves in that
    time land there to the secant's accuracy on a nearly linear branch (1 per cent) with
    time_tol 0, and within the time the default time_tol may leave otherwise."""
    scene, packing, state, nb, params = held
    ramp = SlowShift.make(period=0.0)
    time = slow_shift.increment_time(ramp.period, scene.increments, False)
    fixed = _slow(scene, state, nb, packing, params, ramp, 0.5, time, _compiled(nb))
    assert int(fixed.status) == 0 and int(fixed.steps) > 0
    assert float(fixed.x.shift) == float(state.shift)
    assert float(fixed.info.max_force) < 1e-8
    assert abs(0.002 - float(fixed.info.sigma_m)) > 1e-6

    p = params._replace(sigma=jnp.asarray(0.00201))
    slow = SlowShift.make(time_tol=0.0)
    r0 = 1e-5  # held was relaxed at 0.002 to stress_tol 1e-8: r0 to 0.1 per cent
    there = _slow(scene, state, nb, packing, p, slow, 0.0, np.inf, _compiled(nb))
    k = r0 / (float(there.x.shift) - float(state.shift))  # d sigma_m / d shift
    t = 0.5 / (0.03 * k)  # r -> r0 exp(-0.5)
    part = _slow(scene, state, nb, packing, p, slow, 0.0, t, _compiled(nb))
    assert int(part.status) == 0
    r = 0.00201 - float(part.info.sigma_m)
    assert r / r0 == pytest.approx(np.exp(-0.5), rel=0.01)
    # The default time_tol may leave that fraction of the time: ln(r / r0) within it.
    default = SlowShift.make()
    part = _slow(scene, state, nb, packing, p, default, 0.0, t, _compiled(nb))
    r = 0.00201 - float(part.info.sigma_m)
    assert abs(np.log(r / r0) + 0.5) <= 0.5 * float(default.time_tol) + 0.01


def test_above_the_yield_stress_it_flows_and_says_so(held):
    scene, packing, state, nb, params = held
    p = params._replace(sigma=jnp.asarray(0.05), flow_strain=jnp.asarray(0.05))
    slow = SlowShift.make(shift_step=1e-2)
    out = _slow(scene, state, nb, packing, p, slow, 0.0, np.inf, _compiled(nb))
    assert int(out.status) == Status.FLOWING
    strain = (float(out.x.shift) - float(state.shift)) / float(packing.lengths[1])
    assert 0.05 < strain <= 0.05 + 1e-2 + 1e-12  # stopped at the first move past the limit


@requires_native
def test_fixed_shift_engine_takes_the_xla_loops_steps(held):
    """The compiled engine with shift_free = 0 against the XLA loop on the fixed-shift
    System: the same steps and state (float64 round-off), the shift untouched in both."""
    scene, packing, state, nb, params = held
    for steps, atol in ((60, 1e-12), (100_000, 1e-8)):
        sc = dataclasses.replace(scene, max_steps=steps)
        ref = _fixed(sc, state, nb, packing, params, 0.5, False)
        out = _fixed(sc, state, nb, packing, params, 0.5, True)
        assert int(out.status) == int(ref.status)
        assert abs(int(out.steps) - int(ref.steps)) <= (0 if steps < 1000 else 2)
        d = np.asarray(out.x.s - ref.x.s)
        assert np.abs(d - np.round(d)).max() < atol
        assert float(out.x.shift) == float(ref.x.shift) == float(state.shift)


def test_scenes_without_a_shift_refuse_it(slope):
    scene = slope[0]
    with pytest.raises(ValueError, match="solver must be one of fire, overdamped"):
        solvers.make("slow-shift", scene)
    with pytest.raises(ValueError, match="shift_step must be in"):
        SlowShift.make(shift_step=0.0)
    with pytest.raises(ValueError, match="period must be in"):
        SlowShift.make(period=-1.0)


def test_run_file_names_the_solver(tmp_path, run_kwargs):
    """A slow-shift run: its file says which solver and settings made it, and it creeps."""
    import h5py

    kw = dict(run_kwargs, cycles=2, chunk=2)
    res = runner.run(out=tmp_path / "s.h5", solver="slow-shift", shift_step=2e-3, **kw)
    with h5py.File(tmp_path / "s.h5") as f:
        assert f.attrs["solver"] == "slow-shift"
        assert f.attrs["shift_step"] == 2e-3 and f.attrs["eta"] == 0.03
    assert int(res["status"]) == 0
    assert np.all(np.isfinite(res["cycles"]["strain"]))


def test_adiabatic_holds_end_where_the_euler_holds_do(held):
    """The paper's dynamics with its holds taken to their adiabatic limit (the slow-shift
    solver's relaxation at the extremes, the ramps still the Euler flow) against the Euler
    holds, over one small cycle (Delta = 0.02, period 300, eta = 0.3) whose holds cross no
    plastic event: the same end state, to the distance the tolerances allow."""
    scene, packing, state, nb, params = held
    p = params._replace(delta=jnp.asarray(0.02))
    euler = Overdamped.make(eta=0.3, period=300.0)
    fast = Overdamped.make(eta=0.3, period=300.0, hold_shift_step=1e-3)
    a = protocol.run_cycles(scene, state, nb, packing, p, 1, solver=euler)
    b = protocol.run_cycles(scene, state, nb, packing, p, 1, solver=fast)
    assert int(a[2]) == int(b[2]) == 0
    assert int(b[3].steps[0]) < int(a[3].steps[0]) / 5  # the holds' time is what goes
    assert abs(float(a[0].shift) - float(b[0].shift)) < 1e-5
    d = np.asarray(a[0].s - b[0].s)
    assert np.abs(d - np.round(d)).max() * float(packing.lengths[0]) < 1e-5
    with pytest.raises(ValueError, match="hold_shift_step: no option of solver 'overdamped' in"):
        from jaxcreep.scenes.layered import Layered

        solvers.make("overdamped", Layered(n=120), hold_shift_step=1e-3)


def test_relax_state_by_the_slow_shift_hold(held):
    """``relax_state`` with the slow-shift settings: the hold at the new stress, an
    equilibrium there; above the yield stress the moves run to the flow limit and the
    status says FLOWING."""
    scene, packing, state, nb, params = held
    slow = SlowShift.make()
    p = params._replace(sigma=jnp.asarray(0.0025))
    st, nb2, info, steps, status = protocol.relax_state(scene, state, packing, p, nb, solver=slow)
    assert status == 0 and steps > 0
    assert abs(float(info.sigma_m) - 0.0025) < 1e-8 and float(info.max_force) < 1e-8
    p = params._replace(sigma=jnp.asarray(0.1), flow_strain=jnp.asarray(0.05))
    *_, status = protocol.relax_state(scene, state, packing, p, nb, solver=slow)
    assert status == Status.FLOWING


def test_the_quasistatic_solver_is_the_slow_shift_solvers_infinite_period(held):
    """The quasistatic solver (the period -> inf limit, no eta) repeats the slow-shift solver
    at period = inf bit for bit over a cycle, at any eta (it drops out of the limit), and
    differs from it at the default finite period."""
    scene, packing, state, nb, params = held
    p = params._replace(delta=jnp.asarray(0.06))

    def strain_steps(solver):
        st, _, status, rec = protocol.run_cycles(scene, state, nb, packing, p, 1, solver=solver)
        assert int(status) == 0
        return float(st.shift), int(rec.steps[0])

    moves = dict(shift_step=3e-3, move_tol=0.03)
    limit = strain_steps(solvers.Quasistatic.make(**moves))
    assert limit == strain_steps(SlowShift.make(period=np.inf, **moves))
    assert limit == strain_steps(SlowShift.make(period=np.inf, eta=3.0, **moves))
    assert limit != strain_steps(SlowShift.make(**moves))
    assert strain_steps(solvers.Quasistatic.make(move_tol=0.0, shift_step=1e-3)) == (
        strain_steps(SlowShift.make(period=np.inf))
    )


@pytest.mark.parametrize(
    "move_tol, inner", [(0.03, None), (1.0, None), (0.03, 0.1)], ids=["fire", "fire", "euler"]
)
def test_loose_relaxations_between_moves_end_in_the_same_equilibrium(held, move_tol, inner):
    """With the disks relaxed only to max|F| < move_tol |sigma - sigma_m| after each move (by
    FIRE, or by the gradient flow of ``gradient_dt``), the hold takes fewer steps and still
    ends in an equilibrium at the new stress by the numpy pair sums (the last relaxation is to
    force_tol), near the one the exact moves reach (the elastic branch has one minimum for a
    stress step of 1.5e-3 here: the same shift to 1e-6 of l_y)."""
    scene, packing, state, nb, params = held
    p = params._replace(sigma=jnp.asarray(0.0035))
    exact = SlowShift.make(gradient_dt=inner)
    exact = _slow(scene, state, nb, packing, p, exact, 0.0, np.inf, _compiled(nb))
    slow = SlowShift.make(move_tol=move_tol, gradient_dt=inner)
    out = _slow(scene, state, nb, packing, p, slow, 0.0, np.inf, _compiled(nb))
    assert int(out.status) == 0
    assert int(out.steps) < int(exact.steps)
    _assert_equilibrium(scene, packing, out.x, 0.0035)
    assert abs(float(out.x.shift) - float(exact.x.shift)) < 1e-6 * float(packing.lengths[1])
