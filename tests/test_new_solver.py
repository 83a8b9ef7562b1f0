"""The solver interface is complete: a solver written only against it (tests/scaled_fire.py)
runs a cycle through ``jaxcreep.run``, a sweep and the command line with its own option,
and its physics checks out independently (plain numpy forces; FIRE itself at dt_scale 1)."""

import numpy as np
import pytest
import reference
from scaled_fire import ScaledFire

from jaxcreep import boxes, io, runner, solvers, sweep
from jaxcreep.cli import main


def test_registered_and_offered_by_both_scenes(run_kwargs, layered_kwargs):
    assert solvers.SOLVERS["scaled-fire"] is ScaledFire
    assert "scaled-fire" in solvers.offered(run_kwargs["scene"])
    assert "scaled-fire" in solvers.offered(layered_kwargs["scene"])  # it needs no shift
    with pytest.raises(ValueError, match=r"dt_scale must be in \(0.0, 1.0\]"):
        ScaledFire.make(dt_scale=2.0)


def test_a_run_by_it_ends_in_equilibrium_and_its_file_names_it(tmp_path, run_kwargs):
    """One cycle at dt_scale 0.5: the end state is an equilibrium of the numpy all-pairs
    forces at the file's stress (max|F| below force_tol, up to float64 round-off), the file
    stores the solver and its option; at dt_scale 1 it is FIRE, bit for bit."""
    kw = dict(run_kwargs, cycles=1)
    res = runner.run(out=tmp_path / "s.h5", solver="scaled-fire", dt_scale=0.5, **kw)
    attrs, data = io.read(tmp_path / "s.h5")
    assert attrs["solver"] == "scaled-fire" and attrs["dt_scale"] == 0.5
    assert int(res["status"]) == 0
    scene = kw["scene"]
    lengths = np.asarray(data["packing/lengths"])
    shift = float(res["cycles"]["shift"][-1])
    box = np.asarray(boxes.box_matrix(lengths, shift, np.ones(2)))
    r = np.asarray(res["cycles"]["positions"][-1])
    _, f, _ = reference.energy_forces_stress(
        r, np.asarray(data["packing/radii"]), box[0, 0], box[1, 1], box[0, 1]
    )
    assert np.abs(f).max() < float(scene.make_params().force_tol) * (1 + 1e-6)
    one = runner.run(out=tmp_path / "one.h5", solver="scaled-fire", dt_scale=1.0, **kw)
    fire = runner.run(out=tmp_path / "fire.h5", solver="fire", **kw)
    np.testing.assert_array_equal(one["cycles"]["strain"], fire["cycles"]["strain"])
    assert not np.array_equal(res["cycles"]["steps"], fire["cycles"]["steps"])


def test_a_sweep_and_the_command_line_take_it(tmp_path, run_kwargs, capsys):
    kw = {k: v for k, v in run_kwargs.items() if k not in ("sigma", "seed")}
    res = sweep.run(
        out=tmp_path / "w.h5", sigma=[0.003, 0.004], seeds=1, solver=ScaledFire.make(), **kw
    )
    assert np.all(np.asarray(res["status"]) == 0)
    assert io.read(tmp_path / "w.h5")[0]["solver"] == "scaled-fire"
    out = tmp_path / "c.h5"
    args = ["homogeneous", "--n", "100", "--increments", "6", "--cycles", "1", "--quiet"]
    assert main([*args, "--solver", "scaled-fire", "--dt-scale", "0.25", "--out", str(out)]) == 0
    assert io.read(out)[0]["dt_scale"] == 0.25
    capsys.readouterr()
    assert main([*args, "--solver", "scaled-fire", "--dt-scale", "0", "--out", str(out)]) == 2
    assert "dt_scale must be in" in capsys.readouterr().err
