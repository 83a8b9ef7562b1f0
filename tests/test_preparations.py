"""The store of prepared packings (:mod:`jaxcreep.preparations`): a sweep that reads its
seeds' descents from the store gives the numbers of the sweep that computed them, the key
holds what the preparation reads and nothing else, and a wrong entry is refused."""

import shutil

import numpy as np
import pytest

from jaxcreep import io, preparations, sweep
from jaxcreep.scenes.homogeneous import Homogeneous, Setup

# The descent from above at N = 100, seed 3 (FIRE; flows at 0.024, as in test_homogeneous).
SETUP = Setup(from_above=True, critical_start=0.024, critical_step=0.001)


def _sweep(run_kwargs, out, store):
    return sweep.run(
        run_kwargs["scene"],
        out,
        seeds=[run_kwargs["seed"]],
        setup=SETUP,
        sigma=[0.003, 0.004],
        delta=[0.08],
        cycles=2,
        chunk=2,
        progress=False,
        preparations=str(store),
    )


def test_a_sweep_from_the_store_repeats_the_sweep_that_filled_it(run_kwargs, tmp_path, monkeypatch):
    """The first sweep descends and writes the entry; the second reads it (a call of
    ``prepare`` would fail) and its records, sigma_c and final states equal the first's bit
    for bit."""
    store = tmp_path / "store"
    first = _sweep(run_kwargs, tmp_path / "a.h5", store)
    entries = sorted(store.glob("*.h5"))
    assert [p.name.split("-")[:2] for p in entries] == [["homogeneous", "seed3"]]

    def refuse(*args, **kwargs):
        raise AssertionError("prepare was called although the store holds the seed")

    monkeypatch.setattr(Homogeneous, "prepare", refuse)
    second = _sweep(run_kwargs, tmp_path / "b.h5", store)
    assert first["seeds"]["sigma_c"] == second["seeds"]["sigma_c"]
    _, a = io.read(tmp_path / "a.h5")
    _, b = io.read(tmp_path / "b.h5")
    for key in ("cycles/strain", "cycles/stress", "state/s", "state/shift", "seeds/sigma_c"):
        np.testing.assert_array_equal(a[key], b[key])
    attrs, data = io.read(entries[0])
    assert attrs["seed"] == run_kwargs["seed"] and attrs["seconds"] > 0
    assert data["seed_data/sigma_c"] == first["seeds"]["sigma_c"][0]


def test_the_key_holds_what_the_preparation_reads(run_kwargs):
    """sigma and a Delta within the allocation's 0.15 do not change the preparation (two
    descents from different such Params end in the same state, bit for bit) nor the entry;
    the seed, the descent's step, flow_strain, N and a Delta beyond 0.15 change the entry."""
    scene, seed = run_kwargs["scene"], run_kwargs["seed"]
    p1 = scene.make_params(sigma=0.004, delta=0.02)
    p2 = scene.make_params(sigma=0.01, delta=0.1)
    a = scene.prepare(seed, p1, SETUP)
    b = scene.prepare(seed, p2, SETUP)
    np.testing.assert_array_equal(a.state.s, b.state.s)
    assert float(a.state.shift) == float(b.state.shift)
    assert a.seed_data == b.seed_data

    def path(scene=scene, seed=seed, params=p1, setup=SETUP):
        return preparations.entry("store", scene, seed, params, setup)[0]

    assert path() == path(params=p2)
    others = [
        path(seed=seed + 1),
        path(setup=Setup(from_above=True, critical_start=0.024, critical_step=0.0005)),
        path(setup=Setup()),
        path(params=scene.make_params(flow_strain=0.3)),
        path(params=scene.make_params(delta=0.2)),
        path(scene=Homogeneous(n=120, increments=6)),
    ]
    assert len({path(), *others}) == 1 + len(others)


def test_the_key_holds_the_sources_and_an_unwritable_store_only_warns(
    run_kwargs, tmp_path, monkeypatch
):
    """Another digest of the package's sources is another entry; a preparation whose entry
    cannot be written is returned with a warning, equal to one made without a store."""
    scene, seed = run_kwargs["scene"], run_kwargs["seed"]
    params, setup = scene.make_params(), Setup()
    before = preparations.entry(tmp_path, scene, seed, params, setup)[0]
    monkeypatch.setattr(preparations._cache, "sources_digest", lambda: "another")
    assert preparations.entry(tmp_path, scene, seed, params, setup)[0] != before

    def fail(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(io, "write_atomic", fail)
    with pytest.warns(UserWarning, match="could not be written to the store.*disk full"):
        prepared = preparations.prepare(scene, seed, params, setup, tmp_path / "store")
    assert not list((tmp_path / "store").glob("*.h5"))
    plain = scene.prepare(seed, params, setup)
    np.testing.assert_array_equal(prepared.state.s, plain.state.s)


def test_an_entry_of_other_inputs_is_refused(run_kwargs, tmp_path):
    """An entry renamed to another key's file is refused by name, not used."""
    scene, seed = run_kwargs["scene"], run_kwargs["seed"]
    store = tmp_path / "store"
    params = scene.make_params()
    setup = Setup()
    prepared = preparations.prepare(scene, seed, params, setup, store)
    (made,) = store.glob("*.h5")
    other = preparations.entry(store, scene, seed + 1, params, setup)[0]
    shutil.copy(made, other)
    with pytest.raises(io.FileProblem, match="other inputs"):
        preparations.prepare(scene, seed + 1, params, setup, store)
    again = preparations.prepare(scene, seed, params, setup, store)
    np.testing.assert_array_equal(again.state.s, prepared.state.s)
    np.testing.assert_array_equal(again.packing.radii, prepared.packing.radii)
