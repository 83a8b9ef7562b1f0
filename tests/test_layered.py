"""The layered scene: wall, gravity, frozen buffer, breathing with depth, the creep profile."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from conftest import requires_native

from jaxcreep import io, protocol, runner, schedules
from jaxcreep.physics import layered as lay
from jaxcreep.scenes import layered_measurements as lay_m
from jaxcreep.scenes.layered import Layered


def _tilted(slope, **values):
    scene, packing, state, nb = slope
    params = scene.make_params(**values)
    out, rec0 = protocol.load(scene, state, nb, packing, params)
    assert int(out.status) == 0
    return scene, packing, out.x, out.aux, params


def _cycle(slope, **values):
    scene, packing, state, nb, params = _tilted(slope, **values)
    new_state, _, status, rec = protocol.run_cycles(scene, state, nb, packing, params, 1)
    assert int(status) == 0
    return packing, state, new_state, rec


#: The numpy reference weighs a disk pi (mass radius)^2: the mass radius of each convention.
MASS_RADIUS = dict(pi_r2=1.0, r2=1.0 / np.sqrt(np.pi))


@pytest.mark.parametrize("weight", lay.WEIGHTS)
def test_forces_match_numpy_with_wall_and_gravity(slope, weight):
    """The System's forces under each weight convention against the all-pairs numpy forces,
    whose weight pi r_m^2 (g_x, -g_y) takes the mass radius r_m = R_i (pi_r2) or
    R_i / sqrt(pi) (r2), of the base radii while the contacts breathe."""
    scene, packing, state, nb = slope
    scene = dataclasses.replace(scene, weight=weight)
    params = scene.make_params(gx=0.0007, gy=0.01, delta0=0.1, y0=30.0)
    rng = np.random.default_rng(0)
    # Off equilibrium, with some disks pushed into the wall.
    s = state.s.at[:, 1].add(jnp.asarray(rng.normal(0, 0.02, 120)) / packing.lengths[1])
    moved = lay.SlopeState(s, state.images)
    # Breathing at phase 0.5 of a uniform amplitude 0.1: radii 1.05 times the base.
    context = (jnp.where(packing.frozen, 0.0, 0.1), jnp.asarray(0.0))
    radii_now = packing.radii * (1.0 + context[0] * 0.5)
    aux = scene.allocate(moved, packing, params)
    system = scene.system(packing, params, context, 0.5, moved, False)
    f, info = system.forces(moved, aux, True)
    r = np.asarray(lay.unwrapped(moved, packing))
    f_ref, _, _ = reference.slope_forces(
        r,
        np.asarray(radii_now),
        np.asarray(packing.frozen),
        float(packing.lengths[0]),
        0.0007,
        0.01,
        mass_radii=np.asarray(packing.radii) * MASS_RADIUS[weight],
    )
    assert (r[:, 1] < np.asarray(radii_now)).any()  # the wall really acts
    np.testing.assert_allclose(np.asarray(f), f_ref, atol=1e-12 * np.abs(f_ref).max())
    # The forces are minus the gradient of the System's energy (in real coordinates).
    g = jax.grad(lambda s: system.energy(lay.SlopeState(s, moved.images), aux))(moved.s)
    g = np.where(np.asarray(packing.frozen)[:, None], 0.0, np.asarray(g) / packing.lengths)
    np.testing.assert_allclose(np.asarray(f), -g, atol=1e-12 * np.abs(f_ref).max())


def _stage(scene, packing, params, context, state, nb, compiled):
    return scene.relax_stage(packing, params, context, state, nb, 0.5, compiled)


_stage_jit = jax.jit(_stage, static_argnames=("scene", "compiled"))


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=requires_native)])
def test_r2_weight_at_g_is_pi_r2_weight_at_g_over_pi(slope, compiled):
    """R_i^2 (g_x, -g_y) is pi R_i^2 (g_x / pi, -g_y / pi): the same forces to round-off, and
    the same 60 FIRE steps of a breathing stage, in the XLA loop and in the compiled engine
    (which gets the masses as per-disk data). A wrong mass would differ by a factor pi."""
    scene, packing, state, nb = slope
    scene = dataclasses.replace(scene, max_steps=60)
    r2 = dataclasses.replace(scene, weight="r2")
    shape = dict(delta0=0.1, y0=30.0)
    p_r2 = r2.make_params(gx=0.0007, gy=0.01, **shape)
    p_pi = scene.make_params(gx=0.0007 / np.pi, gy=0.01 / np.pi, **shape)
    context = scene.context(state, packing, p_pi)
    out = [
        _stage_jit(s, packing, p, context, state, nb, compiled)
        for s, p in ((r2, p_r2), (scene, p_pi))
    ]
    assert all(int(o.steps) == 60 for o in out)
    np.testing.assert_allclose(np.asarray(out[0].x.s), np.asarray(out[1].x.s), rtol=0, atol=1e-13)
    np.testing.assert_array_equal(np.asarray(out[0].x.images), np.asarray(out[1].x.images))
    if not compiled:
        f = [
            np.asarray(s.system(packing, p, context, 0.5, state, False).forces(state, nb, True)[0])
            for s, p in ((r2, p_r2), (scene, p_pi))
        ]
        np.testing.assert_allclose(f[0], f[1], rtol=0, atol=1e-14 * np.abs(f[1]).max())


def test_an_unknown_weight_convention_is_refused():
    for make in (lambda: Layered(n=120, weight="pi"), lambda: lay.masses(jnp.ones(3), "pi")):
        with pytest.raises(ValueError, match=r"weight must be one of \('pi_r2', 'r2'\); got 'pi'"):
            make()


def test_wall_and_buffer_balance_the_weight(slope):
    scene, packing, state, nb, params = _tilted(slope, gx=0.0005, gy=0.01)
    r = np.asarray(lay.unwrapped(state, packing))
    frozen = np.asarray(packing.frozen)
    radii = np.asarray(packing.radii)
    f, buffer, wall = reference.slope_forces(
        r, radii, frozen, float(packing.lengths[0]), 0.0005, 0.01
    )
    weight = np.pi * (radii[~frozen] ** 2).sum() * np.array([0.0005, -0.01])
    # Mobile-mobile pair forces cancel: buffer + wall + weight = sum of residual forces.
    total = buffer + wall + weight
    assert np.abs(weight).max() > 1.0
    np.testing.assert_allclose(total, 0.0, atol=(~frozen).sum() * float(params.force_tol))


def test_deposition_continues_past_one_budget_and_refuses_beyond_its_rounds():
    """The 120-disk deposition needs between 6000 and 12000 FIRE steps: with max_steps 6000
    it settles in a second budget to max|F| < force_tol (numpy forces under (0, -g_y));
    with 1000 the SETTLE_ROUNDS budgets run out and it raises, naming the deposition."""
    from jaxcreep.scenes import layered as scene_module
    from jaxcreep.scenes.layered import Setup
    from jaxcreep.status import SimulationError

    setup = Setup(lx=14.0, yb=10.0)
    prep = Layered(n=120, increments=6, max_steps=6000).prepare(1, setup=setup)
    params = Layered(n=120).make_params()
    r = np.asarray(lay.unwrapped(prep.state, prep.packing))
    radii = np.asarray(prep.packing.radii)
    f, _, _ = reference.slope_forces(r, radii, np.zeros(len(r), bool), 14.0, 0.0, float(params.gy))
    assert 0 < np.abs(f).max() < float(params.force_tol)
    assert scene_module.SETTLE_ROUNDS * 1000 < 6000
    with pytest.raises(SimulationError, match="deposition"):
        Layered(n=120, increments=6, max_steps=1000).prepare(1, setup=setup)


def test_frozen_never_move_and_nothing_below_the_wall(slope):
    packing, start, end, rec = _cycle(slope, gx=0.0005, delta0=0.12, y0=30.0)
    frozen = np.asarray(packing.frozen)
    assert frozen.sum() > 5
    r0 = np.asarray(lay.unwrapped(start, packing))
    np.testing.assert_array_equal(np.asarray(rec.x)[0][frozen], r0[frozen, 0])
    np.testing.assert_array_equal(np.asarray(rec.y)[0][frozen], r0[frozen, 1])
    np.testing.assert_array_equal(np.asarray(rec.x_max)[0][frozen], r0[frozen, 0])
    assert (np.asarray(rec.y) > 0).all() and (np.asarray(rec.y_max) > 0).all()
    assert int(rec.steps[0]) > 0


def test_delta0_zero_gives_exactly_no_advance(slope):
    packing, start, end, rec = _cycle(slope, gx=0.0005, delta0=0.0)
    np.testing.assert_array_equal(np.asarray(rec.steps), 0)
    np.testing.assert_array_equal(
        np.asarray(rec.x)[0], np.asarray(lay.unwrapped(start, packing))[:, 0]
    )


def test_no_downslope_gravity_no_mean_advance(slope):
    """With g_x = 0 the slope has mirror symmetry x -> -x, so it cannot drift on average.

    The mirrored packing must advance by exactly minus the original's advance
    (disk by disk, to round-off): any x bias of the wall, the buffer, the
    breathing or the solver would break this.
    """
    scene, packing, state, nb = slope
    mirrored = lay.SlopeState(
        jnp.stack([jnp.mod(1.0 - state.s[:, 0], 1.0), state.s[:, 1]], axis=1), -state.images
    )
    # The strongest breathing from just above the buffer (y0 = 12, Delta0 = 0.15): weaker
    # settings can leave a deposit's cycle elastic (moves of 1e-6 at y0 = 20, Delta0 = 0.12
    # on the XLA path's deposit), which would leave the mirror test little to compare.
    params = scene.make_params(gx=0.0, delta0=0.15, y0=12.0)
    adv = []
    for st in (state, mirrored):
        _, _, status, rec = protocol.run_cycles(scene, st, nb, packing, params, 1)
        assert int(status) == 0 and int(rec.steps[0]) > 0
        adv.append(np.asarray(rec.x)[0] - np.asarray(lay.unwrapped(st, packing))[:, 0])
    assert np.abs(adv[0]).max() > 1e-3  # breathing really moved disks
    np.testing.assert_allclose(adv[1], -adv[0], atol=1e-7)
    mobile = ~np.asarray(packing.frozen)
    assert abs(adv[0][mobile].mean() + adv[1][mobile].mean()) < 1e-7


def test_depth_profile():
    y = jnp.array([0.0, 40.0, 45.0, 70.0, 95.0, 120.0])
    d = np.asarray(schedules.depth_profile(y, 0.1, 45.0, 95.0))
    np.testing.assert_allclose(d, [0, 0, 0, 0.05, 0.1, 0.1], atol=1e-15)


@pytest.fixture(scope="module")
def layered_run(tmp_path_factory, layered_kwargs):
    path = tmp_path_factory.mktemp("lay") / "run.h5"
    runner.run(out=path, **layered_kwargs)
    return io.read(path)


def test_profile_recomputed_from_the_file(layered_run, layered_kwargs):
    attrs, data = layered_run
    assert attrs["scene"] == "layered" and attrs["completed_cycles"] == 3
    for key in ("n", "lx", "gx", "gy", "delta0", "y0", "yb", "cycles", "seed", "force_tol"):
        assert key in attrs
    x, y, frozen = data["cycles/x"], data["cycles/y"], data["packing/frozen"]
    assert x.shape == (4, 120) and y.shape == (4, 120)
    np.testing.assert_array_equal(data["cycles/status"], 0)
    # Independent recomputation: per cycle after the transient, bin mobile disks by height.
    t, w = layered_kwargs["transient"], layered_kwargs["setup"].bin_width
    centers = data["summary/y"]
    for b, yc in enumerate(centers):
        per_cycle = []
        for c in range(t, 3):
            sel = (~frozen) & (np.abs(y[c] - yc) < w / 2 + 1e-12)
            sel &= ~np.isclose(y[c], yc + w / 2)  # right edges belong to the next bin
            per_cycle.append((x[c + 1] - x[c])[sel].mean())
        np.testing.assert_allclose(
            data["summary/du"][b], np.mean(per_cycle), rtol=1e-12, atol=1e-15
        )
        np.testing.assert_allclose(
            data["summary/du_err"][b],
            np.std(per_cycle, ddof=1) / np.sqrt(len(per_cycle)),
            rtol=1e-12,
            atol=1e-15,
        )
    assert data["packing/radii"].shape == (120,) and data["state/positions"].shape == (120, 2)
    # The pressure profile: the disks' virial shares in each bin over its area, cycle ends
    # after the transient; the shares themselves against the all-pairs numpy sum.
    virial, radii = data["cycles/virial"], data["packing/radii"]
    r_end = np.stack([x[3], y[3]], axis=1)
    np.testing.assert_allclose(
        virial[3], reference.slope_virials(r_end, radii, 14.0), rtol=1e-10, atol=1e-12
    )
    for b, yc in enumerate(centers):
        ends = []
        for c in range(t + 1, 4):
            inside = (y[c] >= yc - w / 2) & (y[c] < yc + w / 2)
            ends.append(virial[c][inside].sum() / (14.0 * w))
        np.testing.assert_allclose(data["summary/pressure"][b], np.mean(ends), rtol=1e-12)
    # The surface advance: the top fifth of the mobile disks by height at each cycle's start.
    per_cycle = []
    for c in range(t, 3):
        heights = y[c][~frozen]
        top = heights >= np.quantile(heights, 0.8)
        per_cycle.append((x[c + 1] - x[c])[~frozen][top].mean())
    np.testing.assert_allclose(data["summary/top_du"], np.mean(per_cycle), rtol=1e-12, atol=1e-15)


def test_layered_resumes_identically(tmp_path, monkeypatch, layered_run, layered_kwargs):
    path = tmp_path / "resumed.h5"
    calls = {"n": 0}
    save = io.write_atomic

    def save_then_die(*a, **k):
        save(*a, **k)
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(io, "write_atomic", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        runner.run(out=path, **layered_kwargs)
    monkeypatch.setattr(io, "write_atomic", save)
    runner.run(out=path, **layered_kwargs)
    _, data = io.read(path)
    np.testing.assert_array_equal(data["cycles/x"], layered_run[1]["cycles/x"])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(y0=5.0), "y0 must be at least yb"),
        (dict(gy=0.0), "gy must be"),
        (dict(gy=-0.01), "gy must be"),
        (dict(setup=lay.Setup(lx=6.0)), "lx must be at least"),
        (dict(y0=500.0), "y0 must be below the free surface"),
        (dict(setup=lay.Setup(lx=14.0, yb=200.0), y0=210.0), "yb must be below"),
        (dict(delta0=0.5), "delta0 must be"),
        (dict(transient=3), "transient must be"),
    ],
)
def test_bad_layered_parameters(tmp_path, layered_kwargs, kwargs, message):
    with pytest.raises(ValueError, match=message):
        runner.run(out=tmp_path / "x.h5", **dict(layered_kwargs, **kwargs))
    assert not (tmp_path / "x.h5").exists()


def test_rest_angle_cli_prints_ratio(capsys):
    from jaxcreep.cli import main

    args = ["rest-angle", "--n", "120", "--lx", "14", "--seed", "1", "--step", "0.02"]
    assert main(args) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("gx_over_gy = ")
    assert 0.0 < float(last.split("=")[1]) < 0.5


def test_layered_plot(tmp_path, layered_run, layered_kwargs):
    from jaxcreep.cli import main

    path = tmp_path / "a.h5"
    runner.run(out=path, **dict(layered_kwargs, cycles=2))
    png = tmp_path / "a.png"
    assert main(["plot", str(path), str(path), "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_layered_second_parameter_set_compiles_nothing(slope):
    scene, packing, state, nb = slope
    p1 = scene.make_params(gx=0.0001, delta0=0.05, y0=30.0)
    p2 = scene.make_params(gx=0.0002, delta0=0.08, y0=25.0, force_tol=1e-9)
    protocol.run_cycles(scene, state, nb, packing, p1, 1)[2].block_until_ready()
    before = protocol.run_cycles._cache_size()
    protocol.run_cycles(scene, state, nb, packing, p2, 1)[2].block_until_ready()
    assert protocol.run_cycles._cache_size() == before
    protocol.load(scene, state, nb, packing, p1)[0].status.block_until_ready()
    before = protocol.load._cache_size()
    protocol.load(scene, state, nb, packing, p2)[0].status.block_until_ready()
    assert protocol.load._cache_size() == before


def test_breathing_lists_miss_no_contact(slope):
    """The list of a breathing cycle is built with each disk's own largest radius of that
    cycle (Scene.cycle_reach); the cycle's equilibria at maximum expansion and at its end are
    equilibria of the all-pairs numpy forces too (no contact missed)."""
    scene, packing, state, nb, params = _tilted(slope, gx=0.0005, delta0=0.12, y0=20.0)
    frozen, lx = np.asarray(packing.frozen), float(packing.lengths[0])
    delta_i, _ = scene.context(state, packing, params)
    _, _, status, rec = protocol.run_cycles(scene, state, nb, packing, params, 1)
    assert int(status) == 0 and int(rec.steps[0]) > 0
    assert float(jnp.max(delta_i)) > 0.1  # the top disks really breathe
    for phase, (x, y) in ((1.0, (rec.x_max, rec.y_max)), (0.0, (rec.x, rec.y))):
        radii_now = np.asarray(packing.radii * (1.0 + delta_i * phase))
        r = np.stack([np.asarray(x[0]), np.asarray(y[0])], axis=1)
        f, _, _ = reference.slope_forces(
            r, radii_now, frozen, lx, 0.0005, 0.01, mass_radii=np.asarray(packing.radii)
        )
        assert np.abs(f).max() < 10 * float(params.force_tol)


def test_failure_height_of_a_constructed_slide():
    """A block sliding on a plane at y = 30 over a still base (with noise), and a shear band
    from 30 to 40: the failure height is found within a bin, at half the top displacement."""
    rng = np.random.default_rng(0)
    y = rng.uniform(10.0, 70.0, 4000)
    slide = np.where(y > 30.0, 1.0, 0.0) + rng.normal(0.0, 0.02, y.size)
    assert abs(lay_m.failure_height(y, slide, bin_width=2.0) - 30.0) < 2.0
    band = np.clip((y - 30.0) / 10.0, 0.0, 1.0)
    assert abs(lay_m.failure_height(y, band, bin_width=1.0) - 35.0) < 1.0
    with pytest.raises(ValueError, match="dx must hold a displacement"):
        lay_m.failure_height(y, np.zeros_like(y))


def test_rest_angle_keeps_the_failed_state(slope):
    """rest_angle returns the last stable state and where the flowing relaxation ended; the
    slope gave way above the buffer."""
    scene, packing, state, nb = slope
    res = lay_m.rest_angle(scene, packing, state, nb, gy=0.01, step=0.1)
    assert res.flowed and res.failed is not None
    mobile = ~np.asarray(packing.frozen)
    r0 = np.asarray(lay.unwrapped(res.state, packing))
    r1 = np.asarray(lay.unwrapped(res.failed, packing))
    height = lay_m.failure_height(r0[mobile, 1], (r1 - r0)[mobile, 0], bin_width=5.0)
    assert 10.0 <= height <= r0[:, 1].max()


def test_overdamped_rest_angle_settles_each_ratio_to_equilibrium(slope):
    """The paper's progressive tilt: each ratio held under explicit Euler until nothing moves.
    The last stable state is an equilibrium of the all-pairs numpy forces at that ratio; the
    next ratio flowed downslope; a hold too short to settle is unstable (NOT_CONVERGED)."""
    from jaxcreep.solvers import Overdamped
    from jaxcreep.status import Status

    scene, packing, state, nb = slope
    dyn = Overdamped.make(dt=0.1, hold=1e5)
    res = lay_m.rest_angle(scene, packing, state, nb, gy=0.01, step=0.05, solver=dyn)
    assert res.flowed and res.gx_over_gy > 0
    params = scene.make_params()
    r = np.asarray(lay.unwrapped(res.state, packing))
    frozen = np.asarray(packing.frozen)
    f, _, _ = reference.slope_forces(
        r, np.asarray(packing.radii), frozen, float(packing.lengths[0]),
        res.gx_over_gy * 0.01, 0.01,
    )  # fmt: skip
    assert np.abs(f[~frozen]).max() < 2 * float(params.force_tol)
    dx = np.asarray(lay.unwrapped(res.failed, packing))[~frozen, 0] - r[~frozen, 0]
    assert dx.mean() > float(params.flow_distance)
    seen = []
    short = dataclasses.replace(dyn, hold=jnp.asarray(5.0))  # 50 Euler steps: not enough to settle
    lay_m.rest_angle(
        scene, packing, state, nb, gy=0.01, step=0.05, solver=short,
        progress=lambda ratio, status, steps: seen.append((ratio, status)),
    )  # fmt: skip
    assert seen[-1][1] & Status.NOT_CONVERGED and len(seen) >= 2
