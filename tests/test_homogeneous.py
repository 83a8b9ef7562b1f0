"""The homogeneous protocol: feedback, zero breathing, compiled once, checkpoints."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcreep import boxes, io, runner
from jaxcreep.scenes import homogeneous as hom
from jaxcreep.status import SimulationError


def test_delta_zero_gives_no_creep(small):
    packing, state, nb, config = small
    params = hom.make_params(sigma=0.004, delta=0.0)
    state, nb, *_ = hom.relax_state(state, packing, config, params, nb)
    _, _, status, rec = hom.run_cycles(state, nb, packing, params, config, 2)
    assert int(status) == 0
    strain0 = float(boxes.strain(state.shift, state.wraps, packing.lengths))
    # An equilibrium stays put when nothing changes: not one FIRE step is taken.
    np.testing.assert_array_equal(np.asarray(rec.steps), 0)
    np.testing.assert_array_equal(np.asarray(rec.strain), strain0)


def test_feedback_holds_sigma_after_every_increment(small):
    packing, state, nb, config = small
    params = hom.make_params(sigma=0.005, delta=0.1)
    scales = hom.schedules.breathing_scales(params.delta, config.increments)
    moved = 0.0
    for scale in np.asarray(scales):
        before = float(state.shift)
        state, nb, info, steps, status = hom.relax_state(state, packing, config, params, nb, scale)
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
    packing, state, nb, config = small
    other = hom.HomogeneousConfig(n=100, increments=config.increments, direction="stretch_x")
    params = hom.make_params(sigma=0.004, delta=0.08)
    state, nb, info, steps, status = hom.relax_state(state, packing, other, params, nb, 1.08)
    assert status == 0 and abs(float(info.sigma_m) - 0.004) < float(params.stress_tol)
    assert steps > 0


def test_second_parameter_set_compiles_nothing(small):
    packing, state, nb, config = small
    p1 = hom.make_params(sigma=0.003, delta=0.05)
    p2 = hom.make_params(sigma=0.004, delta=0.07, force_tol=1e-9)
    out = hom.run_cycles(state, nb, packing, p1, config, 1, 1)
    jax.block_until_ready(out)
    before = hom.run_cycles._cache_size()
    out = hom.run_cycles(state, nb, packing, p2, config, 1, 1)
    jax.block_until_ready(out)
    assert hom.run_cycles._cache_size() == before


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(n=-5), "n"),
        (dict(delta=-1.0), "delta"),
        (dict(delta=-1.5), "delta"),
        (dict(sigma=float("nan")), "sigma"),
        (dict(sigma=float("inf")), "sigma"),
        (dict(cycles=0), "cycles"),
        (dict(force_tol=-1.0), "force_tol"),
    ],
)
def test_bad_parameters_name_themselves(tmp_path, kwargs, name):
    args = dict(n=100, sigma=0.004, delta=0.05, cycles=1, progress=False)
    args.update(kwargs)
    with pytest.raises(ValueError, match=rf"^{name} must be"):
        runner.homogeneous(tmp_path / "x.h5", **args)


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
        runner.homogeneous(other, n=100, cycles=1, progress=False)
    assert h5py.File(other, "r")["x"].shape == (3,)  # untouched


@pytest.fixture(scope="module")
def complete_run(tmp_path_factory, run_kwargs):
    path = tmp_path_factory.mktemp("run") / "full.h5"
    runner.homogeneous(path, **run_kwargs)
    return io.read(path)


def test_file_layout(complete_run, run_kwargs):
    attrs, data = complete_run
    assert attrs["scene"] == "homogeneous"
    for key in (
        "n",
        "sigma",
        "delta",
        "seed",
        "cycles",
        "force_tol",
        "stress_tol",
        "jaxcreep_version",
    ):
        assert key in attrs
    c = run_kwargs["cycles"]
    for key in ("strain", "stress", "energy", "status"):
        assert data[f"cycles/{key}"].shape == (c + 1,)
    np.testing.assert_array_equal(data["cycles/status"], 0)
    np.testing.assert_allclose(data["cycles/stress"], run_kwargs["sigma"], atol=attrs["stress_tol"])
    assert data["state/positions"].shape == (100, 2)
    assert data["state/radii"].shape == (100,)
    lx, ly, shift = data["state/box"]
    assert abs(shift) <= lx / 2
    # The stored Cartesian state is the stored fractional state in the stored box.
    box = np.array([[lx, shift], [0, ly]])
    np.testing.assert_allclose(
        data["state/positions"], data["state/fractional"] @ box.T, atol=1e-12
    )


def test_interrupted_run_resumes_identically(tmp_path, monkeypatch, complete_run, run_kwargs):
    path = tmp_path / "resumed.h5"
    calls = {"n": 0}
    save = runner._save

    def save_then_die(*a, **k):
        save(*a, **k)
        calls["n"] += 1
        if calls["n"] == 2:  # preparation + first chunk written
            raise KeyboardInterrupt

    monkeypatch.setattr(runner, "_save", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        runner.homogeneous(path, **run_kwargs)
    assert io.read(path)[0]["completed_cycles"] == 1
    monkeypatch.setattr(runner, "_save", save)
    runner.homogeneous(path, **run_kwargs)
    attrs, data = io.read(path)
    assert attrs["completed_cycles"] == run_kwargs["cycles"]
    np.testing.assert_array_equal(data["cycles/strain"], complete_run[1]["cycles/strain"])
    np.testing.assert_array_equal(data["state/fractional"], complete_run[1]["state/fractional"])


def test_other_parameters_never_overwrite(tmp_path, run_kwargs):
    path = tmp_path / "run.h5"
    runner.homogeneous(path, **dict(run_kwargs, cycles=1))
    before = path.read_bytes()
    with pytest.raises(ValueError, match="sigma: file has"):
        runner.homogeneous(path, **dict(run_kwargs, cycles=1, sigma=0.0041))
    assert path.read_bytes() == before


def test_flowing_is_reported_not_returned(small, tmp_path, run_kwargs):
    packing, state, nb, config = small
    params = hom.make_params(sigma=0.05, flow_strain=0.2)
    *_, status = hom.relax_state(state, packing, config, params, nb)
    assert status & hom.Status.FLOWING
    with pytest.raises(SimulationError, match="flowing"):
        runner.homogeneous(tmp_path / "f.h5", **dict(run_kwargs, sigma=0.05, flow_strain=0.2))
    attrs, _ = io.read(tmp_path / "f.h5")
    assert attrs["failure_status"] & hom.Status.FLOWING
    assert attrs["failure"].startswith("relaxation at sigma")


def test_critical_stress_cli_prints_sigma_c(capsys):
    from jaxcreep.cli import main

    assert main(["critical-stress", "--n", "100", "--seed", "3", "--sigma-step", "0.002"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("sigma_c = ")
    assert 0.0 < float(last.split("=")[1]) < 0.02


def test_cli_rejects_bad_input(capsys, tmp_path):
    from jaxcreep.cli import main

    assert main(["homogeneous", "--n", "-3", "--out", str(tmp_path / "a.h5"), "--quiet"]) == 2
    assert "n must be" in capsys.readouterr().err
