"""A point whose state comes back after a chunk is not integrated further: its cycles are
copied from the chunk it repeats (``RunSettings.stop_repeats``), with the numbers of the run
integrated to the end, and the file says from which cycle."""

import numpy as np
import pytest

from jaxcreep import batch, io, runner, sweep
from jaxcreep.settings import RunSettings

# sigma, Delta: at N = 100 (seeds 0-2) Delta = 0.005 locks within a few cycles, Delta = 0.08
# at sigma = 0.003 creeps on in some seeds.
GRID = dict(sigma=[0.001, 0.003], delta=[0.005, 0.02, 0.08])
CYCLES, CHUNK = 8, 2


@pytest.fixture(scope="module", params=["fire", "slow-shift"])
def pair(request, small, tmp_path_factory, monkeypatch_module):
    """The same sweep with and without stopping repeats: (stopped, integrated, actives)
    with ``actives`` the per-point cycles the stopped run's chunks were asked to run."""
    scene = small[0]
    actives = []
    original = batch.run

    def spy(*args, **kwargs):
        actives.append(np.asarray(args[7]))
        return original(*args, **kwargs)

    out = {}
    for stop in (True, False):
        path = tmp_path_factory.mktemp(f"rep{stop}") / "sweep.h5"
        if stop:
            monkeypatch_module.setattr(batch, "run", spy)
        out[stop] = sweep.run(
            scene,
            path,
            seeds=3,
            cycles=CYCLES,
            chunk=CHUNK,
            progress=False,
            solver=request.param,
            stop_repeats=stop,
            **GRID,
        )
        monkeypatch_module.setattr(batch, "run", original)
    return out[True], out[False], actives


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as m:
        yield m


def test_repeating_points_are_found_and_stop(pair):
    stopped, integrated, actives = pair
    found = stopped["repeat_cycle"] >= 0
    grid = stopped["grid"].params
    # the smallest amplitude locks, some points still creep, nothing is found when off
    assert np.all(found[grid["delta"] == 0.005]) and not np.all(found)
    assert np.all(integrated["repeat_cycle"] == -1) and np.all(integrated["repeat_period"] == 0)
    assert np.all(stopped["repeat_period"][found] == CHUNK)
    assert np.all(stopped["repeat_cycle"][found] % CHUNK == 0)
    # every chunk after a point's repeat was found asked it for no cycle; the others ran
    for k, active in enumerate(actives):
        end = (k + 1) * CHUNK  # the cycle this chunk ends at
        after = found & (stopped["repeat_cycle"] < end - CHUNK + 1)
        assert np.all(active[: len(found)][after] == 0)
        assert np.all(active[: len(found)][~after] == CHUNK)
    assert any(np.any(a == 0) for a in actives)


def test_copied_cycles_are_the_integrated_ones(pair):
    """The copies equal the integrated records to the round-off of a periodic state
    (positions come back to ~1e-14 r_min, so strain, stress and energy to ~1e-14 of their
    unit), far inside what a wrong copy would miss by (a cycle's strain or the loading's)."""
    stopped, integrated, _ = pair
    for name in ("strain", "stress", "energy", "pressure"):
        a, b = stopped["cycles"][name], integrated["cycles"][name]
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-11, err_msg=name)
    np.testing.assert_allclose(
        stopped["summary"]["deps"], integrated["summary"]["deps"], rtol=0, atol=1e-12
    )


def test_the_file_says_which_cycles_were_copied_and_a_resume_goes_on(pair, small, tmp_path):
    stopped, _, _ = pair
    attrs, data = io.read(stopped["path"])
    np.testing.assert_array_equal(data["points/repeat_cycle"], stopped["repeat_cycle"])
    np.testing.assert_array_equal(data["points/repeat_period"], stopped["repeat_period"])
    # the same sweep run to CYCLES - CHUNK and then extended reaches the same records
    solver = attrs["solver"]
    path = tmp_path / "resumed.h5"
    kw = dict(seeds=3, chunk=CHUNK, progress=False, solver=solver, **GRID)
    sweep.run(small[0], path, cycles=CYCLES - CHUNK, **kw)
    resumed = sweep.run(small[0], path, cycles=CYCLES, **kw)
    np.testing.assert_array_equal(resumed["repeat_cycle"], stopped["repeat_cycle"])
    for name, rows in stopped["cycles"].items():
        np.testing.assert_array_equal(resumed["cycles"][name], rows, err_msg=name)


def test_repeated_compares_positions_shift_and_counts(small):
    scene, packing, state, _ = small
    lift = lambda tree: type(tree)(*(np.asarray(v)[None] for v in tree))  # noqa: E731
    before, pk = lift(state), lift(packing)
    assert runner.repeated(scene, before, before, pk, 1e-9).tolist() == [True]
    s = before.s.copy()
    s[0, 5, 0] += 3e-9 / float(packing.lengths[0])
    moved = before._replace(s=s)
    assert runner.repeated(scene, before, moved, pk, 1e-9).tolist() == [False]
    assert runner.repeated(scene, before, moved, pk, 1e-8).tolist() == [True]
    shifted = before._replace(shift=before.shift + 2e-9)
    assert runner.repeated(scene, before, shifted, pk, 1e-9).tolist() == [False]
    wrapped = before._replace(wraps=before.wraps + 1)
    assert runner.repeated(scene, before, wrapped, pk, 1.0).tolist() == [False]


def test_repeat_tol_must_be_positive():
    with pytest.raises(ValueError, match="repeat_tol"):
        RunSettings(repeat_tol=0.0)


def test_a_padded_batch_is_compared_point_by_point(tmp_path):
    """Three points on two CPU devices are padded to four on the mesh: the repeat test
    compares the points themselves (it failed with a vmap of 4 states against 3 packings)."""
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = tmp_path / "padded.h5"
    args = ["sweep", "--n", "100", "--increments", "6", "--sigma", "0.001", "--delta"]
    args += ["0.005,0.01,0.02", "--cycles", "4", "--chunk", "2", "--solver", "fire"]
    args += ["--cpu-devices", "2", "--quiet", "--out", str(out)]
    res = subprocess.run(
        [sys.executable, "-m", "jaxcreep.cli", *args], env=env, capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr[-2000:]
    attrs, data = io.read(out)
    assert attrs["points"] == 3 and attrs["completed_cycles"] == 4
    assert np.any(data["points/repeat_cycle"] >= 0), res.stdout
