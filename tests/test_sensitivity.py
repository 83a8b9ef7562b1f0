"""Gradients: implicit and pathwise against central differences on an elastic branch; the
smoothed estimator against a finite difference of the ensemble mean."""

import numpy as np
import pytest

from jaxcreep import boxes, protocol, sensitivity
from jaxcreep.scenes.homogeneous import Homogeneous

TIGHT = dict(force_tol=1e-12, stress_tol=1e-12)
SIGMA, DELTA = 0.003, 0.002  # a small breathing step: elastic for this packing (checked)


@pytest.fixture(scope="module")
def branch(small):
    """The small packing at sigma = 0.003 (start x0), and the equilibrium at maximum
    expansion 1 + Delta reached from it (the observable's point), both to 1e-12."""
    scene, packing, state, nb = small
    params = scene.make_params(sigma=SIGMA, **TIGHT)
    x0, nb, *_ = protocol.relax_state(scene, state, packing, params, nb)
    strain, top = _top(scene, x0, nb, packing, SIGMA, DELTA)
    return scene, packing, nb, x0, top, strain


def _top(scene, start, nb, packing, sigma, delta):
    """Equilibrium strain at (sigma, scale 1 + delta) relaxed from ``start``."""
    p = scene.make_params(sigma=sigma, delta=delta, **TIGHT)
    st, _, _, _, status = protocol.relax_state(scene, start, packing, p, nb, phase=1.0)
    assert status == 0
    return float(boxes.strain(st.shift, st.wraps, packing.lengths)), st


def _central(branch, h):
    """Central differences of the top strain in sigma and Delta, and the largest move of a
    disk between the two sides (a plastic event would move some disk by ~r_min)."""
    scene, packing, nb, x0, top, _ = branch
    grads, moved = [], 0.0
    for dsig, ddel in ((h, 0.0), (0.0, h)):
        sides = [_top(scene, top, nb, packing, SIGMA + k * dsig, DELTA + k * ddel) for k in (1, -1)]
        grads.append((sides[0][0] - sides[1][0]) / (2 * h))
        ds = np.asarray(sides[0][1].s - sides[1][1].s)
        moved = max(moved, float(np.abs((ds - np.round(ds)) * np.asarray(packing.lengths)).max()))
    return np.array(grads), moved


@pytest.fixture(scope="module")
def differences(branch):
    """Central differences at h and h/2, Richardson-combined (error O(h^4))."""
    (d1, m1), (d2, m2) = _central(branch, 1e-5), _central(branch, 5e-6)
    # Elastic between the sides: disks move by O(h) (a plastic event moves one by ~1), and
    # the two step sizes agree to O(h^2).
    assert max(m1, m2) < 1e-3
    np.testing.assert_allclose(d2, d1, rtol=1e-6)
    return (4 * d2 - d1) / 3


def test_implicit_matches_central_differences(branch, differences):
    scene, packing, nb, x0, top, _ = branch
    params = scene.make_params(sigma=SIGMA, delta=DELTA, **TIGHT)
    g = sensitivity.implicit(scene, top, nb, packing, params, phase=1.0)
    assert g.names == ("sigma", "delta") and abs(g.value[0]) > 0.1 and abs(g.value[1]) > 0.1
    # float64, equilibria to 1e-12 and CG to 1e-10: 1e-6 relative leaves a wide margin.
    np.testing.assert_allclose(g.value, differences, rtol=1e-6)
    at_boundary = sensitivity.implicit(scene, top, nb, packing, params, phase=0.0)
    assert at_boundary.value[1] == 0.0  # no breathing at a cycle boundary


def test_pathwise_matches_central_differences(branch, differences):
    """jax.grad through 3000 rematerialised FIRE steps from x0 to the top equilibrium."""
    scene, packing, nb, x0, top, strain = branch
    params = scene.make_params(sigma=SIGMA, delta=DELTA, **TIGHT)
    g = sensitivity.pathwise(scene, x0, nb, packing, params, steps=3000, phases=[1.0])
    start = float(boxes.strain(x0.shift, x0.wraps, packing.lengths))
    assert g.info["deps"] == pytest.approx(strain - start, abs=1e-10)
    np.testing.assert_allclose(g.value, differences, rtol=1e-6)


def test_pathwise_refuses_a_truncated_relaxation(branch):
    scene, packing, nb, x0, top, _ = branch
    params = scene.make_params(sigma=SIGMA, delta=DELTA, **TIGHT)
    with pytest.raises(ArithmeticError, match="raise steps"):
        sensitivity.pathwise(scene, x0, nb, packing, params, steps=20, phases=[1.0])


def test_smoothed_is_unbiased_for_the_smoothed_gradient():
    """A known function with replica-to-replica scatter (a random phase per replica, the
    analogue of a packing): f_m(t) = sin(3 t) + t^2 + 0.3 sin(7 t + phi_m). The smoothed
    estimator targets d/dt E_xi E_m f(t + w xi) = 3 cos(3 t) exp(-9 w^2 / 2) + 2 t; at
    200 pairs it must land within 3 standard errors at each point, and the errors must be
    small enough to resolve the slope."""
    phases = np.random.default_rng(1).uniform(0, 2 * np.pi, 200)

    def evaluate(points, replicas):
        t = points[:, 0]
        return np.sin(3 * t) + t**2 + 0.3 * np.sin(7 * t + phases[replicas])

    w = 0.2
    for t in (-0.7, 0.1, 0.9):
        g = sensitivity.smoothed(evaluate, [t], [w], pairs=200, seed=2, names=("t",))
        exact = 3 * np.cos(3 * t) * np.exp(-9 * w**2 / 2) + 2 * t
        assert abs(g.value[0] - exact) < 3 * g.se[0], (t, g.value, g.se, exact)
        assert g.se[0] < 0.2 * abs(exact)


def test_smoothed_matches_the_ensemble_finite_difference(tmp_path):
    """d<delta eps>/d sigma at three points of the creep-rate curve (N = 64, Delta = 0.1,
    5 cycles after one transient): the smoothed estimate (16 antithetic pairs on seeds 0-15,
    width 0.0005) against a central difference of the ensemble mean over sigma +- 0.001 on 16
    independent seeds (1000-1015, each seed on both sides), within two combined standard
    errors. (At this size both are noisy, of order 5 per unit sigma; the benchmark
    benchmarks/sensitivity.py resolves the slopes at N = 200.) The runs are FIRE's, on which
    benchmarks/sensitivity.py measured the estimator's bias (docs/sensitivity.md)."""
    scene = Homogeneous(n=64, increments=6)
    rates = sensitivity.homogeneous_rates(
        tmp_path, scene, 6, 1, {"delta": 0.1}, names=("sigma",), progress=False, solver="fire"
    )
    h, pairs = 0.001, 16
    seeds = np.concatenate([np.arange(pairs), np.arange(pairs)]) + 1000
    for sigma in (0.001, 0.002, 0.003):
        g = sensitivity.smoothed(rates, [sigma], [0.0005], pairs=pairs, names=("sigma",))
        v = rates(np.array([[sigma + h]] * pairs + [[sigma - h]] * pairs), seeds)
        per_seed = (v[:pairs] - v[pairs:]) / (2 * h)
        fd, fd_se = per_seed.mean(), per_seed.std(ddof=1) / np.sqrt(pairs)
        assert np.isfinite(fd) and g.se[0] > 0 and fd_se > 0
        assert abs(g.value[0] - fd) < 2 * np.hypot(g.se[0], fd_se), (sigma, g.value, fd, fd_se)


def test_smoothed_refuses_flowing_points(tmp_path):
    scene = Homogeneous(n=64, increments=6)
    rates = sensitivity.homogeneous_rates(
        tmp_path, scene, 2, 0, {"delta": 0.05}, names=("sigma",), progress=False
    )
    with pytest.raises(ValueError, match="flowed or failed"):
        sensitivity.smoothed(rates, [0.05], [0.001], pairs=2, names=("sigma",))
    with pytest.raises(ValueError, match="width of sigma must be"):
        sensitivity.smoothed(rates, [0.004], [0.0], pairs=2, names=("sigma",))
    with pytest.raises(ValueError, match="one value per name"):
        sensitivity.smoothed(rates, [0.004], [0.001], pairs=2)


def test_sensitivity_cli_prints_the_gradient(capsys, small):
    """`jaxcreep sensitivity --estimator implicit` on the tests' packing size: the elastic
    compliance d eps/d sigma (positive) and 0 for Delta at a cycle boundary."""
    from jaxcreep.cli import main

    args = ["sensitivity", "--estimator", "implicit", "--n", "100", "--seed", "3"]
    assert main([*args, "--sigma", "0.003", "--increments", "6"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("implicit (equilibrium strain at phase 0): d/dsigma = ")
    d_sigma = float(last.split("d/dsigma = ")[1].split(",")[0])
    assert d_sigma > 0 and last.endswith("d/ddelta = 0")


def test_estimators_refuse_a_scene_that_does_not_declare_them(tmp_path):
    """The implicit and pathwise estimators serve the scenes whose ``gradients`` list them;
    the layered scene (smoothed only) is refused at the call, naming what it declares, and
    each smoothed evaluator refuses the other scene's observable."""
    from jaxcreep.scenes.layered import Layered

    slope = Layered(n=120)
    for estimator in (sensitivity.implicit, sensitivity.pathwise):
        with pytest.raises(
            ValueError, match="not declared by the layered scene .*smoothed: top_du"
        ):
            estimator(slope, None, None, None, None)
    with pytest.raises(ValueError, match="differentiates 'deps'; the layered scene's"):
        sensitivity.homogeneous_rates(tmp_path, slope, 2, 0, {}, names=("gx",))
    with pytest.raises(ValueError, match="differentiates 'top_du'; the homogeneous scene's"):
        sensitivity.layered_advances(tmp_path, Homogeneous(n=100), 2, {}, names=("sigma",))
