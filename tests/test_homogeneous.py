"""The homogeneous protocol: feedback, zero breathing, compiled once, checkpoints."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcreep import boxes, io, protocol, runner, schedules
from jaxcreep.scenes.homogeneous import Homogeneous
from jaxcreep.solvers import SlowShift
from jaxcreep.status import SimulationError, Status


def test_delta_zero_gives_no_creep(small):
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.004, delta=0.0)
    state, nb, *_ = protocol.relax_state(scene, state, packing, params, nb)
    _, _, status, rec = protocol.run_cycles(scene, state, nb, packing, params, 2)
    assert int(status) == 0
    strain0 = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    # An equilibrium stays put when nothing changes: not one FIRE step is taken.
    np.testing.assert_array_equal(np.asarray(rec.steps), 0)
    np.testing.assert_array_equal(np.asarray(rec.strain), strain0)


def test_feedback_holds_sigma_after_every_increment(small):
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.005, delta=0.1)
    moved = 0.0
    for phase in np.asarray(schedules.breathing_phases(scene.increments)):
        before = float(state.shift)
        state, nb, info, steps, status = protocol.relax_state(
            scene, state, packing, params, nb, phase
        )
        assert status == 0
        assert abs(float(info.sigma_m) - 0.005) < float(params.stress_tol)
        assert float(info.max_force) < float(params.force_tol)
        moved += abs(float(state.shift) - before)
    assert moved > 1e-3  # the feedback really had to move the shift


@pytest.mark.parametrize(
    "direction, expected", [("compress_x", (1 / 1.1, 1.1)), ("stretch_x", (1.1, 1 / 1.1))]
)
def test_box_schedule_directions(direction, expected):
    stretch = np.asarray(boxes.deformation(jnp.asarray(1.1), direction))
    np.testing.assert_allclose(stretch, expected, rtol=1e-15)
    box = np.asarray(boxes.box_matrix(jnp.array([10.0, 20.0]), jnp.asarray(3.0), stretch))
    np.testing.assert_allclose(np.linalg.det(box), 200.0, rtol=1e-14)  # area preserved
    np.testing.assert_allclose(box[0, 1] / box[1, 1], 3.0 / 20.0 / stretch[1] ** 2, rtol=1e-14)


def test_stretch_x_holds_sigma(small):
    scene, packing, state, nb = small
    other = Homogeneous(n=100, increments=scene.increments, direction="stretch_x")
    params = other.make_params(sigma=0.004, delta=0.08)
    state, nb, info, steps, status = protocol.relax_state(other, state, packing, params, nb, 1.0)
    assert status == 0 and abs(float(info.sigma_m) - 0.004) < float(params.stress_tol)
    assert steps > 0


def test_second_parameter_set_compiles_nothing(small):
    scene, packing, state, nb = small
    p1 = scene.make_params(sigma=0.003, delta=0.05)
    p2 = scene.make_params(sigma=0.004, delta=0.07, force_tol=1e-9)
    out = protocol.run_cycles(scene, state, nb, packing, p1, 1, 1)
    jax.block_until_ready(out)
    before = protocol.run_cycles._cache_size()
    out = protocol.run_cycles(scene, state, nb, packing, p2, 1, 1)
    jax.block_until_ready(out)
    assert protocol.run_cycles._cache_size() == before


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(delta=-1.0), "delta"),
        (dict(delta=-1.5), "delta"),
        (dict(sigma=float("nan")), "sigma"),
        (dict(sigma=float("inf")), "sigma"),
        (dict(cycles=0), "cycles"),
        (dict(transient=-1), "transient"),
        (dict(transient=1, cycles=1), "transient"),
        (dict(force_tol=-1.0), "force_tol"),
        (dict(seed=-2), "seed"),
    ],
)
def test_bad_parameters_name_themselves(tmp_path, kwargs, name):
    args = dict(sigma=0.004, delta=0.05, cycles=1, transient=0, progress=False)
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        runner.run(Homogeneous(n=100), tmp_path / "x.h5", **args)
    assert not (tmp_path / "x.h5").exists()
    with pytest.raises(ValueError, match=r"^n must be"):
        Homogeneous(n=-5)


def test_foreign_file_is_refused(tmp_path):
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(ValueError, match="not an HDF5 file written by jaxcreep"):
        io.read(text)
    import h5py

    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(ValueError, match="not written by jaxcreep"):
        runner.run(Homogeneous(n=100), other, cycles=1, transient=0, progress=False)
    assert h5py.File(other, "r")["x"].shape == (3,)  # untouched


@pytest.fixture(scope="module")
def complete_run(tmp_path_factory, run_kwargs):
    path = tmp_path_factory.mktemp("run") / "full.h5"
    runner.run(out=path, **run_kwargs)
    return io.read(path)


def test_file_layout(complete_run, run_kwargs):
    attrs, data = complete_run
    assert attrs["scene"] == "homogeneous" and attrs["kind"] == "run"
    for key in (
        "n",
        "sigma",
        "delta",
        "seed",
        "cycles",
        "force_tol",
        "stress_tol",
        "packing_fraction",
        "jaxcreep_version",
    ):
        assert key in attrs
    c = run_kwargs["cycles"]
    for key in ("strain", "stress", "energy", "status"):
        assert data[f"cycles/{key}"].shape == (c + 1,)
    np.testing.assert_array_equal(data["cycles/status"], 0)
    np.testing.assert_allclose(data["cycles/stress"], run_kwargs["sigma"], atol=attrs["stress_tol"])
    assert data["state/positions"].shape == (100, 2)
    assert data["packing/radii"].shape == (100,)
    assert int(data["points/status"]) == 0 and int(data["points/failed_cycle"]) == -1
    lx, ly = data["packing/lengths"]
    shift = data["state/shift"]
    assert abs(shift) <= lx / 2
    # The stored Cartesian state is the stored fractional state in the stored box.
    box = np.array([[lx, shift], [0, ly]])
    np.testing.assert_allclose(data["state/positions"], data["state/s"] @ box.T, atol=1e-12)
    # The summary is the mean strain increase after the transient, with its s.e.
    deps = np.diff(data["cycles/strain"])[attrs["transient"] :]
    np.testing.assert_allclose(data["summary/deps"], deps.mean(), rtol=1e-14)
    np.testing.assert_allclose(
        data["summary/deps_err"], deps.std(ddof=1) / np.sqrt(deps.size), rtol=1e-12
    )


def test_interrupted_run_resumes_identically(tmp_path, monkeypatch, complete_run, run_kwargs):
    path = tmp_path / "resumed.h5"
    calls = {"n": 0}
    save = io.write_atomic

    def save_then_die(*a, **k):
        save(*a, **k)
        calls["n"] += 1
        if calls["n"] == 2:  # loading + first chunk written
            raise KeyboardInterrupt

    monkeypatch.setattr(io, "write_atomic", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        runner.run(out=path, **run_kwargs)
    assert io.read(path)[0]["completed_cycles"] == 1
    monkeypatch.setattr(io, "write_atomic", save)
    runner.run(out=path, **run_kwargs)
    attrs, data = io.read(path)
    assert attrs["completed_cycles"] == run_kwargs["cycles"]
    np.testing.assert_array_equal(data["cycles/strain"], complete_run[1]["cycles/strain"])
    np.testing.assert_array_equal(data["state/s"], complete_run[1]["state/s"])


def test_a_finished_run_extends_to_more_cycles(tmp_path, complete_run, run_kwargs):
    """Asked for more cycles, a finished file goes on from its last state: the result is the
    uninterrupted longer run's, and the change is recorded."""
    path = tmp_path / "extended.h5"
    runner.run(out=path, **dict(run_kwargs, cycles=1))
    runner.run(out=path, **run_kwargs)
    attrs, data = io.read(path)
    assert attrs["cycles"] == run_kwargs["cycles"] == attrs["completed_cycles"]
    assert attrs["cycles_changes"] == f"cycle 1: 1 -> {run_kwargs['cycles']}; "
    np.testing.assert_array_equal(data["cycles/strain"], complete_run[1]["cycles/strain"])
    np.testing.assert_array_equal(data["state/s"], complete_run[1]["state/s"])
    # A finished file asked for another transient is summarized anew (and says so on disk).
    runner.run(out=path, **dict(run_kwargs, transient=1))
    attrs, data = io.read(path)
    assert attrs["transient"] == 1
    np.testing.assert_allclose(data["summary/deps"], np.diff(data["cycles/strain"])[1:].mean())
    before = path.read_bytes()
    with pytest.raises(ValueError, match="cycles must be at least 3: .* has completed 3"):
        runner.run(out=path, **dict(run_kwargs, cycles=2))
    assert path.read_bytes() == before


def test_other_parameters_never_overwrite(tmp_path, run_kwargs):
    path = tmp_path / "run.h5"
    runner.run(out=path, **dict(run_kwargs, cycles=1, transient=0))
    before = path.read_bytes()
    with pytest.raises(ValueError, match="sigma: file has"):
        runner.run(out=path, **dict(run_kwargs, cycles=1, transient=0, sigma=0.0041))
    assert path.read_bytes() == before


def test_flowing_is_reported_not_returned(small, tmp_path, run_kwargs):
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.05, flow_strain=0.2)
    *_, status = protocol.relax_state(scene, state, packing, params, nb)
    assert status & Status.FLOWING
    with pytest.raises(SimulationError, match="flowing"):
        runner.run(out=tmp_path / "f.h5", **dict(run_kwargs, sigma=0.05, flow_strain=0.2))
    attrs, data = io.read(tmp_path / "f.h5")
    assert attrs["failure_status"] & Status.FLOWING
    assert int(data["points/failed_cycle"]) == 0
    # The same command again does not resume a failed run: it says why it failed.
    with pytest.raises(SimulationError, match="relaxation at sigma = 0.05 before cycling"):
        runner.run(out=tmp_path / "f.h5", **dict(run_kwargs, sigma=0.05, flow_strain=0.2))
    assert attrs["failure"].startswith("relaxation at sigma")


def test_critical_stress_cli_prints_sigma_c(capsys):
    from jaxcreep.cli import main

    assert main(["critical-stress", "--n", "100", "--seed", "3", "--sigma-step", "0.002"]) == 0
    *_, p_line, last = capsys.readouterr().out.strip().splitlines()
    assert last.startswith("sigma_c = ")
    assert 0.0 < float(last.split("=")[1]) < 0.02
    assert p_line.startswith("p = ") and 0.0 < float(p_line.split("=")[1]) < 1.0


def test_cli_rejects_bad_input(capsys, tmp_path):
    from jaxcreep.cli import main

    assert main(["homogeneous", "--n", "-3", "--out", str(tmp_path / "a.h5"), "--quiet"]) == 2
    assert "n must be" in capsys.readouterr().err
    args = ["homogeneous", "--n", "100", "--transient", "-1", "--out", str(tmp_path / "b.h5")]
    assert main([*args, "--quiet"]) == 2
    assert "transient must be" in capsys.readouterr().err


def test_static_yield_holds_below_and_flows_above(small):
    """The static yield (the sigma = 0 packing loaded in steps): every stress but the last
    held and the last flowed; the returned state is an equilibrium at sigma_s; its pressure
    is the state's. (Static against dynamic yield is a measurement at N = 2000 over seeds,
    benchmarks/local_rheology.py, not a test: at N = 100 and one seed the order of the two
    is decided by round-off; the XLA path gives 0.008 static against 0.014 dynamic here.)"""
    from jaxcreep.scenes.homogeneous_measurements import static_yield

    scene, packing, state, nb = small
    res = static_yield(scene, packing, state, nb, sigma_step=0.002)
    assert list(res.arrested) == [True] * (len(res.arrested) - 1) + [False]
    assert res.sigma_c == pytest.approx(0.002 * (len(res.arrested) - 1))
    params = scene.make_params(sigma=res.sigma_c)
    out = protocol.relax_at(scene, res.state, res.nb, packing, params)
    assert int(out.status) == 0 and int(out.steps) == 0  # already the equilibrium there
    assert float(out.info.pressure) == pytest.approx(res.pressure, rel=1e-12)
    with pytest.raises(RuntimeError, match="held up to sigma_max"):
        static_yield(scene, packing, state, nb, sigma_step=0.001, sigma_max=0.002)


def test_from_above_starts_at_the_arrested_state_of_the_descent(run_kwargs, tmp_path):
    """With ``from_above`` a run starts from the state in which the descent from above
    arrested (the paper's preparation), loaded from there to sigma: its strain after loading
    is the descent's state loaded at sigma, computed here by the protocol functions, and not
    the stress-free packing's; the seed's sigma_c is recorded."""
    from jaxcreep.scenes.homogeneous import Setup
    from jaxcreep.scenes.homogeneous_measurements import critical_stress

    scene = run_kwargs["scene"]
    kw = dict(run_kwargs, cycles=1, sigma=0.002)
    step = 0.001
    setup = Setup(from_above=True, critical_step=step)
    above = runner.run(out=tmp_path / "a.h5", setup=setup, **kw)
    plain = runner.run(out=tmp_path / "p.h5", **kw)
    prep = scene.prepare(kw["seed"])
    found = critical_stress(scene, prep.packing, prep.state, prep.nb, sigma_step=step)
    assert above["seeds"]["sigma_c"] == pytest.approx(found.sigma_c, abs=1e-12)
    params = scene.make_params(sigma=kw["sigma"], delta=kw["delta"])
    loaded, _ = protocol.load(scene, found.state, found.nb, prep.packing, params)
    strain0 = float(boxes.strain(loaded.x.shift, loaded.x.wraps, prep.packing.lengths))
    assert above["cycles"]["strain"][0] == pytest.approx(strain0, abs=1e-12)
    assert abs(above["cycles"]["strain"][0] - plain["cycles"]["strain"][0]) > 1e-3
    attrs, _ = io.read(tmp_path / "a.h5")
    assert attrs["from_above"] and attrs["critical"] and attrs["critical_step"] == step
    with pytest.raises(ValueError, match="critical_step"):
        Setup(critical_step=0.0)


def test_from_above_by_the_slow_shift_descent(run_kwargs):
    """``critical_solver="slow-shift"`` makes the preparation's descent the slow-shift
    solver's, from ``critical_start``: its sigma_c and arrested state are those of
    :func:`critical_stress` given that solver's hold directly, and not FIRE's descent's;
    another solver, a bad start or step, and a start that does not flow are refused by name."""
    from jaxcreep.scenes.homogeneous import Setup
    from jaxcreep.scenes.homogeneous_measurements import critical_stress

    scene, seed, start, step = run_kwargs["scene"], run_kwargs["seed"], 0.024, 0.001
    setup = Setup(
        from_above=True, critical_start=start, critical_step=step, critical_solver="slow-shift"
    )
    prepared = scene.prepare(seed, setup=setup)
    plain = scene.prepare(seed)
    slow = critical_stress(
        scene, plain.packing, plain.state, plain.nb, start, step, solver=SlowShift.make()
    )
    fire = critical_stress(scene, plain.packing, plain.state, plain.nb, start, step)
    assert prepared.seed_data["sigma_c"] == pytest.approx(slow.sigma_c, abs=1e-12)
    np.testing.assert_allclose(prepared.state.s, slow.state.s, rtol=0, atol=1e-12)
    assert float(prepared.state.shift) == pytest.approx(float(slow.state.shift), abs=1e-12)
    moved = np.max(np.abs(np.asarray(fire.state.s) - np.asarray(slow.state.s)))
    assert slow.sigma_c != fire.sigma_c or moved > 1e-6
    with pytest.raises(ValueError, match="critical_solver"):
        Setup(critical_solver="overdamped")
    with pytest.raises(ValueError, match="critical_start"):
        Setup(critical_start=0.0)
    with pytest.raises(ValueError, match="critical_step"):
        Setup(critical_start=0.01, critical_step=0.02)
    with pytest.raises(RuntimeError, match="critical_start = 0.002.*does not make the system flow"):
        scene.prepare(seed, setup=Setup(critical=True, critical_start=0.002, critical_step=0.001))
