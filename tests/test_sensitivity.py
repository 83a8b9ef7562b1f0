"""Gradients: implicit and pathwise against central differences on an elastic branch; the
finite differences of the ensemble mean (factorial, central, restarts, the one call) against
single runs and sweeps rebuilt by hand; find_delta on a known rate curve."""

import jax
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
    the layered scene (finite differences only) is refused at the call, naming what it
    declares."""
    from jaxcreep.scenes.layered import Layered

    slope = Layered(n=120)
    for estimator in (sensitivity.implicit, sensitivity.pathwise):
        with pytest.raises(
            ValueError, match="not declared by the layered scene .*factorial: top_du"
        ):
            estimator(slope, None, None, None, None)


def test_find_delta_reaches_the_target_of_a_known_rate_curve():
    """find_delta with Adam on a rate curve f(Delta) = 2 Delta^2 whose estimator returns
    the exact rate and slope: from Delta = 0.05 it lands on f = 0.02 (Delta = 0.1) within
    1e-3, inside the bounds, the history one row per iteration."""

    def exact(delta):
        d = float(delta[0])
        return sensitivity.Gradient("exact", "f", ("delta",), np.array([4 * d]), np.zeros(1),
                                    dict(mean=2 * d * d, mean_se=0.0))  # fmt: skip

    design = sensitivity.find_delta(exact, 0.02, 0.05, iterations=400)
    assert abs(design.delta[-1] - 0.1) < 1e-3 and design.delta.shape == (400,)
    assert abs(design.rate[-1] - 0.02) < 5e-4 and np.all(design.delta <= 0.15)


#: The finite-difference estimators' tests: N = 64 at a point where its packings creep.
FD_SCENE = Homogeneous(n=64, increments=6)
FD_AT = dict(sigma=0.004, delta=0.12)
FD_RUN = dict(progress=False, chunk=1)


def test_a_sweep_from_starts_repeats_the_run_they_were_taken_from(tmp_path):
    """Two points run 2 cycles; a sweep loaded from their last states at the same parameters
    runs the same next 2 cycles as the file extended to 4, bit for bit (the load from an
    equilibrium at the same stress moves nothing)."""
    from jaxcreep import runner, sweep

    grid = sweep.points_grid(FD_SCENE, [0, 1], **{k: [v, v] for k, v in FD_AT.items()})
    a = sweep.run(FD_SCENE, tmp_path / "a.h5", points=grid, cycles=2, **FD_RUN)
    starts = runner.last_states(FD_SCENE, a["path"])
    b = sweep.run(FD_SCENE, tmp_path / "b.h5", points=grid, starts=starts, cycles=2, **FD_RUN)
    a = sweep.run(FD_SCENE, tmp_path / "a.h5", points=grid, cycles=4, **FD_RUN)
    moved = np.diff(a["cycles"]["strain"][:, 2:], axis=1)
    assert np.all(np.abs(moved).max(axis=1) > 1e-4)  # both points creep
    np.testing.assert_array_equal(np.diff(b["cycles"]["strain"], axis=1), moved)
    one = runner.Starts(*(jax.tree.map(lambda a: a[:1], t) for t in starts))
    with pytest.raises(ValueError, match="starts must hold one state per point"):
        sweep.run(FD_SCENE, tmp_path / "c.h5", points=grid, starts=one, cycles=1, **FD_RUN)


def test_central_is_the_difference_of_single_runs(tmp_path):
    """sensitivity.central's per-seed estimate is (deps(sigma + h) - deps(sigma - h)) / 2 h
    of single runs of the same seeds (jaxcreep.run, a separate path through the runner),
    to round-off; the value and s.e. are their mean and scatter over seeds."""
    import jaxcreep

    h = 0.0005
    g = sensitivity.central(
        FD_SCENE, tmp_path, FD_AT, {"sigma": h}, seeds=[0, 1], cycles=2, transient=1, **FD_RUN
    )
    per_seed = []
    for seed in (0, 1):
        side = [
            jaxcreep.run(
                FD_SCENE, tmp_path / f"s{seed}_{sign}.h5", seed=seed, cycles=3, transient=1,
                sigma=FD_AT["sigma"] + sign * h, delta=FD_AT["delta"], **FD_RUN,
            )["summary"]["deps"]
            for sign in (1, -1)
        ]  # fmt: skip
        per_seed.append((side[0] - side[1]) / (2 * h))
    np.testing.assert_allclose(g.info["per_seed"][:, 0], per_seed, rtol=1e-10, atol=1e-12)
    assert abs(g.value[0] - np.mean(per_seed)) < 1e-9
    assert abs(g.se[0] - np.std(per_seed, ddof=1) / np.sqrt(2)) < 1e-9
    assert g.info["runs"] == 4 and g.info["cycles_run"] == 12


def test_restarts_are_pairs_started_from_the_base_runs(tmp_path):
    """sensitivity.restarts' pairs, rebuilt by hand through the public sweep API: the base
    runs to 1 and 2 cycles, a sweep at sigma +- h from each of their last states; the
    estimate of every pair and cycle to round-off, its seed blocks and its cost."""
    from jaxcreep import runner, sweep

    h = 0.0005
    g = sensitivity.restarts(
        FD_SCENE, tmp_path / "r", FD_AT, {"sigma": h}, seeds=[0, 1], cycles=2, states=(1, 2, 1),
        **FD_RUN,
    )  # fmt: skip
    grid = sweep.points_grid(FD_SCENE, [0, 1], **{k: [v, v] for k, v in FD_AT.items()})
    hand = np.zeros((2, 2, 2))  # seed, sample, cycle
    for j, cycles in enumerate((1, 2)):
        base = sweep.run(FD_SCENE, tmp_path / "base.h5", points=grid, cycles=cycles, **FD_RUN)
        starts = runner.last_states(FD_SCENE, base["path"])
        for sign in (1, -1):
            side = sweep.points_grid(
                FD_SCENE, [0, 1], sigma=[FD_AT["sigma"] + sign * h] * 2, delta=[FD_AT["delta"]] * 2
            )
            res = sweep.run(
                FD_SCENE, tmp_path / f"p{j}{sign}.h5", points=side, starts=starts, cycles=2,
                **FD_RUN,
            )  # fmt: skip
            hand[:, j] += sign * np.diff(res["cycles"]["strain"], axis=1) / (2 * h)
    np.testing.assert_allclose(g.info["pairs"][0], hand, rtol=1e-10, atol=1e-9)
    assert np.any(np.abs(hand) > 1.0)  # the pairs differ: the test can fail
    np.testing.assert_allclose(g.info["per_seed"][:, 0], hand.mean(axis=(1, 2)), atol=1e-9)
    np.testing.assert_allclose(g.info["by_cycle"][0], hand.mean(axis=1).mean(axis=0), atol=1e-9)
    late_minus_early = hand[..., 1].mean(axis=1) - hand[..., 0].mean(axis=1)
    assert abs(g.info["drift"][0] - late_minus_early.mean()) < 1e-9
    assert g.info["runs"] == 2 + 8 and g.info["cycles_run"] == 2 * 2 + 8 * 2


def test_finite_differences_refuse_bad_arguments(tmp_path):
    for kwargs, match in [
        (dict(steps={}), "steps must name at least one"),
        (dict(steps={"gx": 0.01}), "parameter must be one of"),
        (dict(steps={"sigma": 0.0}), "step of sigma must be"),
        (dict(steps={"sigma": 1e-3}, seeds=[3]), "at least 2 seeds"),
    ]:
        args = dict(at=FD_AT, seeds=2, **FD_RUN) | kwargs
        for estimator in (sensitivity.central, sensitivity.restarts):
            with pytest.raises(ValueError, match=match):
                estimator(FD_SCENE, tmp_path, **args)
    with pytest.raises(ValueError, match="flowed or failed"):
        sensitivity.central(
            FD_SCENE, tmp_path, {"sigma": 0.05, "delta": 0.05}, {"sigma": 1e-3}, seeds=2,
            cycles=1, transient=0, **FD_RUN,
        )  # fmt: skip


def test_gradient_checks_its_step_and_counts_its_cost(tmp_path):
    """sensitivity.gradient: the default steps are 10 % of the point's values, the check is
    the same estimator at the halved steps on the same seeds (its paired difference per seed),
    and the cost counts both; a point at 0 without a step is refused, naming the parameter;
    the default estimator is the factorial stencil."""
    kw = dict(seeds=[0, 1], cycles=2, transient=1, **FD_RUN)
    g = sensitivity.gradient(FD_SCENE, tmp_path, at=FD_AT, estimator="central", **kw)
    half = sensitivity.central(
        FD_SCENE, tmp_path, FD_AT, {k: 0.05 * v for k, v in FD_AT.items()}, **kw
    )
    full = sensitivity.central(FD_SCENE, tmp_path, FD_AT, {k: 0.1 * v for k, v in FD_AT.items()},
                               **kw)  # fmt: skip
    np.testing.assert_allclose(g.value, full.value, rtol=1e-12)
    np.testing.assert_allclose(g.info["check"]["value"], half.value, rtol=1e-12)
    paired = full.info["per_seed"] - half.info["per_seed"]
    np.testing.assert_allclose(g.info["check"]["difference"], paired.mean(axis=0), atol=1e-9)
    assert g.info["check"]["steps"] == {"sigma": 0.0002, "delta": 0.006}
    assert g.info["cost"]["runs"] == 16 and g.info["cost"]["cycles_run"] == 48
    with pytest.raises(ValueError, match=r"steps: give the half step of \['sigma'\]"):
        sensitivity.gradient(FD_SCENE, tmp_path, at={"delta": 0.1}, **kw)
    with pytest.raises(ValueError, match="estimator must be one of"):
        sensitivity.gradient(FD_SCENE, tmp_path, at=FD_AT, estimator="smoothed", **kw)
    default = sensitivity.gradient(FD_SCENE, tmp_path, at=FD_AT, check=False, **kw)
    steps = {k: 0.1 * v for k, v in FD_AT.items()}
    corners = sensitivity.factorial(FD_SCENE, tmp_path, FD_AT, steps, **kw)
    assert default.estimator == "factorial"
    np.testing.assert_array_equal(default.info["per_seed"], corners.info["per_seed"])


def test_gradient_of_the_slope_is_its_surface_advance(tmp_path, layered_kwargs, capsys):
    """The layered scene through the same call: d(surface advance)/d g_x by central
    differences is the difference of single runs' top_du over 2 h; `jaxcreep
    slope-sensitivity` prints the same estimate, and refuses a name it cannot differentiate."""
    import jaxcreep
    from jaxcreep.cli import main

    lk = dict(layered_kwargs)
    scene, setup = lk.pop("scene"), lk.pop("setup")
    at = {k: lk.pop(k) for k in ("gx", "delta0", "y0")}
    h, seed = 1e-4, lk.pop("seed")
    for k in ("cycles", "transient", "chunk", "progress"):
        lk.pop(k)
    g = sensitivity.gradient(
        scene, tmp_path, at=at, steps={"gx": h}, seeds=[seed, seed + 1], check=False,
        cycles=2, transient=1, setup=setup, **FD_RUN,
    )  # fmt: skip
    side = [
        jaxcreep.run(
            scene, tmp_path / f"l{sign}.h5", seed=seed, setup=setup, cycles=3, transient=1,
            **dict(at, gx=at["gx"] + sign * h), **FD_RUN,
        )["summary"]["top_du"]
        for sign in (1, -1)
    ]  # fmt: skip
    assert abs(g.info["per_seed"][0, 0] - (side[0] - side[1]) / (2 * h)) < 1e-6
    assert "check" not in g.info and g.info["cost"]["runs"] == 4
    cli = ["slope-sensitivity", "--n", "120", "--increments", "6", "--lx", "14", "--yb", "10",
           "--gy", str(scene.DEFAULTS["gy"]),
           "--bin-width", "10", "--gx", str(at["gx"]), "--delta0", str(at["delta0"]), "--y0",
           str(at["y0"]), "--wrt", "gx", "--h-gx", str(h), "--estimator", "central", "--seed",
           str(seed), "--seeds", "2", "--cycles", "2", "--transient", "1", "--no-check",
           "--quiet", "--out", str(tmp_path / "cli")]  # fmt: skip
    assert main(cli) == 0  # its own runs of the seeds seed, seed + 1
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.endswith(f"d/dgx = {g.value[0]:.6g} +- {g.se[0]:.2g}")
    assert main([*cli[:-2], "--wrt", "gy", "--out", str(tmp_path / "cli")]) == 2
    assert "--wrt must be one of" in capsys.readouterr().err
    assert main([*cli[:-2], "--seed", "-1", "--out", str(tmp_path / "cli")]) == 2
    assert "--seed" in capsys.readouterr().err


def test_pooled_parts_are_one_call_on_all_their_seeds(tmp_path):
    """sensitivity.pooled of calls on seeds [0, 1] and [2, 3] gives what one call on seeds
    0-3 gives (its own runs of the four seeds): the derivatives, their s.e., the rate and its
    s.e. to round-off, the cost summed; parts of other names are refused."""
    kw = dict(cycles=2, transient=1, check=False, **FD_RUN)
    steps = {"sigma": 0.0005}
    whole = sensitivity.gradient(FD_SCENE, tmp_path / "all", FD_AT, steps, seeds=4, **kw)
    parts = [
        sensitivity.gradient(FD_SCENE, tmp_path, FD_AT, steps, seeds=s, **kw)
        for s in ([0, 1], [2, 3])
    ]
    p = sensitivity.pooled(*parts)
    assert np.ptp(whole.info["per_seed"]) > 0
    np.testing.assert_allclose(p.value, whole.value, rtol=1e-12)
    np.testing.assert_allclose(p.se, whole.se, rtol=1e-10)
    np.testing.assert_allclose([p.info["mean"], p.info["mean_se"]],
                               [whole.info["mean"], whole.info["mean_se"]], rtol=1e-10)  # fmt: skip
    assert p.info["cost"]["runs"] == whole.info["cost"]["runs"] == 8
    # A progress bar and a preparations folder change no number: the same file, read back.
    shown = dict(kw, progress=True, preparations=tmp_path / "prep")
    again = sensitivity.gradient(FD_SCENE, tmp_path, FD_AT, steps, seeds=[0, 1], **shown)
    assert again.info["path"] == parts[0].info["path"]
    np.testing.assert_array_equal(again.value, parts[0].value)
    other = sensitivity.gradient(FD_SCENE, tmp_path, FD_AT, {"delta": 0.01}, seeds=2, **kw)
    with pytest.raises(ValueError, match="same estimator, names, steps and cycles"):
        sensitivity.pooled(parts[0], other)
    with pytest.raises(ValueError, match="two or more"):
        sensitivity.pooled(parts[0])


def test_factorial_is_the_contrast_of_its_corners(tmp_path):
    """sensitivity.factorial at P = 2: each derivative is the signed mean of the four corners'
    rates over h (single runs of the same seed, a separate path), the mixed one the product
    contrast; at P = 1 it is sensitivity.central to round-off."""
    import itertools

    import jaxcreep

    steps = {"sigma": 0.0005, "delta": 0.01}
    kw = dict(cycles=2, transient=1, **FD_RUN)
    g = sensitivity.factorial(FD_SCENE, tmp_path, FD_AT, steps, seeds=[0, 1], **kw)
    corners = list(itertools.product((1, -1), repeat=2))
    rate = np.array([
        [
            jaxcreep.run(
                FD_SCENE, tmp_path / f"f{seed}{a}{b}.h5", seed=seed, cycles=3, transient=1,
                sigma=FD_AT["sigma"] + a * steps["sigma"],
                delta=FD_AT["delta"] + b * steps["delta"], **FD_RUN,
            )["summary"]["deps"]
            for a, b in corners
        ]
        for seed in (0, 1)
    ])  # fmt: skip
    s = np.array(corners, float)
    hand = rate @ s / (4 * np.array(list(steps.values())))
    np.testing.assert_allclose(g.info["per_seed"], hand, rtol=1e-10, atol=1e-9)
    assert np.any(np.abs(hand) > 1.0)  # the corners differ: the test can fail
    mixed = (rate @ (s[:, 0] * s[:, 1]) / (4 * 0.0005 * 0.01)).mean()
    assert abs(g.info["mixed"][("sigma", "delta")] - mixed) < 1e-6 * max(1.0, abs(mixed))
    one = sensitivity.factorial(FD_SCENE, tmp_path, FD_AT, {"sigma": 0.0005}, seeds=[0, 1], **kw)
    two = sensitivity.central(FD_SCENE, tmp_path, FD_AT, {"sigma": 0.0005}, seeds=[0, 1], **kw)
    np.testing.assert_allclose(one.info["per_seed"], two.info["per_seed"], rtol=1e-12)
    assert g.info["runs"] == 8 and g.info["cycles_run"] == 24


def test_preparation_is_the_difference_of_single_runs_at_two_packing_fractions(tmp_path, capsys):
    """sensitivity.preparation in the packing fraction: per seed (deps(phi + h) - deps(phi - h))
    / 2 h of single runs prepared at the two settings (jaxcreep.run with its setup, a separate
    path), to round-off; gradient with a grid and a material step gives the factorial's grid
    derivatives and the preparation's, the check halving both, and so does `jaxcreep
    sensitivity --h-packing-fraction`; restarts and names that are neither are refused."""
    import dataclasses

    import jaxcreep
    from jaxcreep.cli import main

    h, phi = 0.01, FD_SCENE.Setup().packing_fraction
    kw = dict(seeds=[1, 2], cycles=2, transient=1, **FD_RUN)
    g = sensitivity.preparation(FD_SCENE, tmp_path, FD_AT, {"packing_fraction": h}, **kw)
    per_seed = []
    for seed in (1, 2):
        side = [
            jaxcreep.run(
                FD_SCENE, tmp_path / f"s{seed}_{sign}.h5", seed=seed, cycles=3, transient=1,
                setup=dataclasses.replace(FD_SCENE.Setup(), packing_fraction=phi + sign * h),
                **FD_AT, **FD_RUN,
            )["summary"]["deps"]
            for sign in (1, -1)
        ]  # fmt: skip
        per_seed.append((side[0] - side[1]) / (2 * h))
    assert np.ptp(per_seed) > 0 and np.all(np.abs(per_seed) > 1e-3)  # the sides differ
    np.testing.assert_allclose(g.info["per_seed"][:, 0], per_seed, rtol=1e-10, atol=1e-12)
    assert abs(g.se[0] - np.std(per_seed, ddof=1) / np.sqrt(2)) < 1e-9
    assert g.names == ("packing_fraction",) and g.info["runs"] == 4
    both = sensitivity.gradient(
        FD_SCENE, tmp_path, FD_AT, {"sigma": 0.0005, "packing_fraction": h}, **kw
    )
    grid = sensitivity.factorial(FD_SCENE, tmp_path, FD_AT, {"sigma": 0.0005}, **kw)
    halved = sensitivity.preparation(FD_SCENE, tmp_path, FD_AT, {"packing_fraction": h / 2}, **kw)
    assert both.names == ("sigma", "packing_fraction")
    np.testing.assert_allclose(both.value, [grid.value[0], g.value[0]], rtol=1e-12)
    np.testing.assert_allclose(both.info["check"]["value"][1], halved.value[0], rtol=1e-12)
    assert both.info["cost"]["runs"] == 2 * (4 + 4)
    cli = ["sensitivity", "--n", "64", "--increments", "6", "--sigma", "0.004", "--delta",
           "0.12", "--h-sigma", "0.0005", "--h-packing-fraction", str(h), "--seed", "1",
           "--seeds", "2", "--cycles", "2", "--transient", "1", "--out", str(tmp_path),
           "--quiet"]  # fmt: skip
    assert main(cli) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed[-1].endswith(f"d/dpacking_fraction = {g.value[0]:.6g} +- {g.se[0]:.2g}")
    with pytest.raises(ValueError, match="restarts estimator takes grid parameters only"):
        sensitivity.gradient(FD_SCENE, tmp_path, FD_AT, {"packing_fraction": h},
                             estimator="restarts", **kw)  # fmt: skip
    with pytest.raises(ValueError, match="steps must be one of"):
        sensitivity.gradient(FD_SCENE, tmp_path, FD_AT, {"radius_ratio": 0.1}, **kw)
    with pytest.raises(ValueError, match="packing_fraction"):
        sensitivity.preparation(FD_SCENE, tmp_path, FD_AT, {"packing_fraction": 2.0}, **kw)
