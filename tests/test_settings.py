"""The run settings: one frozen object, validated where it is made, the same run whether it
is given whole or field by field."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxcreep import runner
from jaxcreep.scenes.homogeneous import Homogeneous
from jaxcreep.settings import RunSettings, split
from jaxcreep.solvers import Quasistatic, SlowShift


@pytest.mark.parametrize(
    "fields, name",
    [
        (dict(cycles=0), "cycles"),
        (dict(chunk=1.5), "chunk"),
        (dict(cycles=3, transient=3), "transient"),
        (dict(solver="rk4"), "solver"),
    ],
)
def test_bad_settings_are_refused_naming_the_field(fields, name):
    with pytest.raises(ValueError, match=f"^{name} must be"):
        RunSettings(**fields)


def test_settings_are_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        RunSettings().cycles = 3


def test_split_takes_the_settings_fields_and_leaves_the_parameters():
    """Loose solver options change the settings' solver (else the scene's default); an
    option of another solver is refused, naming it."""
    scene = Homogeneous(n=100)
    base = RunSettings(cycles=4, solver="slow-shift")
    settings, rest = split(dict(sigma=0.004, chunk=2, eta=0.3), base, scene)
    assert settings == RunSettings(cycles=4, chunk=2, solver=SlowShift.make(eta=0.3))
    assert rest == dict(sigma=0.004)
    assert split(dict(move_tol=0.1), None, scene)[0].solver == Quasistatic.make(move_tol=0.1)
    refused = r"^period: no option of solver 'quasistatic'.*'slow-shift'"
    with pytest.raises(ValueError, match=refused):
        split(dict(period=1e5), None, scene)
    with pytest.raises(ValueError, match="^eta: no option of solver 'fire'"):
        split(dict(eta=0.3), RunSettings(solver="fire"), scene)
    with pytest.raises(ValueError, match="^transient must be"):
        split(dict(transient=4), base, scene)


def test_a_settings_object_runs_what_its_fields_run(tmp_path, run_kwargs):
    """``run(settings=RunSettings(...))`` and the same fields as keywords write the same
    file: attributes and every cycle's record, bit for bit."""
    kw = dict(run_kwargs)
    fields = {k: kw.pop(k) for k in ("cycles", "chunk", "progress")}
    loose = runner.run(out=tmp_path / "loose.h5", solver="fire", **fields, **kw)
    whole = runner.run(
        out=tmp_path / "whole.h5", settings=RunSettings(solver="fire", **fields), **kw
    )
    assert loose["completed_cycles"] == whole["completed_cycles"] == fields["cycles"]
    for k, v in loose["cycles"].items():
        np.testing.assert_array_equal(v, whole["cycles"][k], err_msg=k)
    from jaxcreep import io

    attrs_loose, attrs_whole = io.read(tmp_path / "loose.h5")[0], io.read(tmp_path / "whole.h5")[0]
    assert attrs_loose == attrs_whole


def test_solver_attributes_are_those_files_carry():
    """What a resume compares: each solver's file attributes as version 0.4.0 wrote them (the
    overdamped period actually run is an even number of Euler steps)."""
    from jaxcreep.scenes.layered import Layered
    from jaxcreep.solvers import Fire, Overdamped, Quasistatic

    hom, lay = Homogeneous(n=100), Layered(n=120)
    assert Fire().attrs(hom) == dict(solver="fire")
    slow = dict(solver="slow-shift", shift_step=1e-3, eta=0.03, period=1e4, time_tol=0.05)
    assert SlowShift.make().attrs(hom) == slow
    od = Overdamped.make(period=500.55).attrs(lay)
    assert od == dict(
        solver="overdamped", dt=0.1, period=500.55, hold=1e6, period_used=od["period_used"]
    )
    assert od["period_used"] == pytest.approx(500.6, rel=1e-14)
    held = Overdamped.make(hold_shift_step=1e-3).attrs(hom)
    assert list(held) == ["solver", "eta", "dt", "period", "hold", "hold_shift_step", "period_used"]
    assert SlowShift.make(move_tol=0.1).attrs(hom) == dict(slow, move_tol=0.1)
    qs = dict(solver="quasistatic", shift_step=3e-3, move_tol=0.03)
    assert Quasistatic.make().attrs(hom) == qs
    batched = jax.tree.map(lambda a: jnp.full(3, a), SlowShift.make())
    assert "float64[3]" in repr(batched)
    with pytest.raises(ValueError, match="^solver must be a solver's name"):
        RunSettings(solver=SlowShift)
