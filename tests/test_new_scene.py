"""The scene interface is complete: a third scene written only against it (tests/box_scene.py,
from the list in docs/how-it-works.md, "Writing a new scene") runs through the public driver
and sweep, and its physics checks out independently (plain numpy, all pairs).

The fields the shared code reads by name (``Packing.lengths``, ``State.s``, the Params
``force_tol``, ``dt_max``, ``v0``, the Record's ``status`` and ``failed_increment``) are part
of the interface (:data:`jaxcreep.scene.REQUIRED_FIELDS`, checked at a scene's definition).
"""

import numpy as np
import pytest
from box_scene import Box

from jaxcreep import io, runner, sweep
from jaxcreep.scene import Scene

N, INCREMENTS, DELTA = 32, 4, 0.05


def pair_energy_forces(s, radii, side, v0=1.0):
    """U = V0 sum_pairs (R_i + R_j - d)^2 over overlaps and F_i = -dU/dr_i, all pairs, plain
    numpy (minimum image in the square periodic box of side ``side``)."""
    d = (s[:, None, :] - s[None, :, :]) * side
    d -= side * np.round(d / side)
    dist = np.linalg.norm(d, axis=-1)
    np.fill_diagonal(dist, np.inf)
    overlap = np.clip(radii[:, None] + radii[None, :] - dist, 0.0, None)
    u = 0.5 * v0 * np.sum(overlap**2)
    f = np.sum((2.0 * v0 * overlap / dist)[..., None] * d, axis=1)
    return u, f


def max_force(s, radii, side):
    return float(np.max(np.linalg.norm(pair_energy_forces(s, radii, side)[1], axis=-1)))


@pytest.fixture(scope="module")
def scene():
    return Box(n=N, increments=INCREMENTS)


@pytest.fixture(scope="module")
def runs(scene, tmp_path_factory):
    """One cycle at delta = DELTA and one at delta = 0: {delta: (result, attrs, data)}."""
    out = {}
    for delta in (DELTA, 0.0):
        path = tmp_path_factory.mktemp(f"box{delta}") / "box.h5"
        result = runner.run(
            scene, path, seed=0, cycles=1, chunk=1, progress=False, solver="fire", delta=delta
        )
        out[delta] = (result, *io.read(path))
    return out


def test_box_is_a_scene(scene):
    assert issubclass(Box, Scene) and not Box.__abstractmethods__
    assert isinstance(scene, Scene) and scene.name == "box"
    # The class check runs, and can fail: DEFAULTS out of the Params' order is refused.
    with pytest.raises(TypeError, match="DEFAULTS"):
        type("Bad", (Box,), dict(DEFAULTS=dict(v0=1.0, delta=0.0, force_tol=1e-10, dt_max=0.4)))
    with pytest.raises(TypeError, match="does not set the class attribute"):
        type("Bare", (Scene,), {})


def test_run_one_cycle(runs):
    result, attrs, data = runs[DELTA]
    assert result["status"] == 0 and result["completed_cycles"] == 1
    assert attrs["scene"] == "box" and attrs["completed_cycles"] == 1
    assert attrs["delta"] == DELTA and attrs["solver"] == "fire"
    assert data["cycles/s"].shape == (2, N, 2) and np.isfinite(data["summary/msd"])


def test_sweep_two_points(scene, runs, tmp_path):
    path = tmp_path / "sweep.h5"
    result = sweep.run(
        scene, path, delta=[0.02, DELTA], seeds=1, cycles=1, chunk=1, progress=False, solver="fire"
    )
    assert list(result["status"]) == [0, 0] and path.exists()
    attrs, data = io.read(path)
    assert attrs["kind"] == "sweep" and attrs["points"] == 2
    assert set(result["cycles"]) == set(Box.sweep_records)
    assert np.all(np.isfinite(data["summary/msd"]))
    # The sweep's delta = DELTA point is the single run's, to round-off.
    single = runs[DELTA][0]["cycles"]["energy"]
    np.testing.assert_allclose(result["cycles"]["energy"][1], single, rtol=1e-9)


def test_cycle_ends_in_equilibrium(scene, runs):
    """Max |F_i| of the end state below force_tol, from forces computed here in numpy; the
    recorded energy is the pair energy computed here; so is the summary's msd."""
    result, attrs, data = runs[DELTA]
    radii, side = data["packing/radii"], float(data["packing/lengths"][0])
    s0, s1 = data["cycles/s"]
    assert max_force(s1, radii, side) < attrs["force_tol"]
    u, _ = pair_energy_forces(s1, radii, side)
    assert u > 0  # a jammed packing: the check of the forces is not trivial
    np.testing.assert_allclose(data["cycles/energy"][1], u, rtol=1e-10)
    ds = s1 - s0
    dr = (ds - np.round(ds)) * side
    np.testing.assert_allclose(result["summary"]["msd"], np.mean(np.sum(dr**2, -1)), atol=1e-14)


def test_delta_zero_is_a_fixed_point(runs):
    """With delta = 0 every stage is the same equilibrium: the cycle moves nothing."""
    _, _, data = runs[0.0]
    s0, s1 = data["cycles/s"]
    ds = s1 - s0
    assert np.max(np.abs(ds - np.round(ds))) < 1e-13
    np.testing.assert_allclose(data["cycles/energy"][1], data["cycles/energy"][0], rtol=1e-12)


def test_expansion_raises_the_energy(runs):
    """delta > 0: the state at maximum expansion is an equilibrium of the swollen radii, away
    from the end state, and its energy is above the end's."""
    _, attrs, data = runs[DELTA]
    radii, side = data["packing/radii"], float(data["packing/lengths"][0])
    top, end = data["cycles/s_top"][1], data["cycles/s"][1]
    swollen = radii * (1.0 + DELTA)
    assert max_force(top, swollen, side) < attrs["force_tol"]
    ds = top - end
    assert np.max(np.abs(ds - np.round(ds))) * side > 1e-6
    u_top, _ = pair_energy_forces(top, swollen, side)
    u_end, _ = pair_energy_forces(end, radii, side)
    assert u_top > u_end
