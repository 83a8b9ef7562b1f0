"""Energy, forces and stress against the plain-numpy all-pairs reference."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import reference
from conftest import requires_native

from jaxcreep import boxes, disks, native, protocol, schedules


def _config(n=60, seed=1, shift=7.3, stretch=(1 / 1.1, 1.1)):
    """A random overlapping configuration in a tilted, deformed box."""
    rng = np.random.default_rng(seed)
    radii = rng.uniform(1.0, 2.0, n)
    side = disks.square_box_side(n, 0.9)
    lengths = jnp.array([side, side])
    s = jnp.asarray(rng.uniform(0, 1, (n, 2)))
    box = boxes.box_matrix(lengths, jnp.asarray(shift), jnp.asarray(stretch))
    return s, box, jnp.asarray(radii), lengths


def _jax_efs(s, box, radii, v0=1.0):
    nb = disks.allocate_neighbors(s, box, box, disks.ListLayout(5.0))
    u, (g_s, g_box) = jax.value_and_grad(disks.energy_on, argnums=(0, 2))(s, nb, box, radii, v0)
    f = -g_s @ jnp.linalg.inv(box)
    return float(u), np.asarray(f), float(boxes.shear_stress(g_box, box))


@pytest.mark.parametrize("shift", [0.0, 7.3, -12.0])
def test_energy_forces_stress_match_numpy(shift):
    s, box, radii, _ = _config(shift=shift)
    r = np.asarray(boxes.cartesian(s, box))
    lx, ly, dx = float(box[0, 0]), float(box[1, 1]), float(box[0, 1])
    u_ref, f_ref, sxy_ref = reference.energy_forces_stress(r, np.asarray(radii), lx, ly, dx)
    u, f, sxy = _jax_efs(s, box, radii)
    assert u_ref > 1.0  # the configuration really overlaps
    # float64: sums of O(100) terms of O(1) agree to ~1e-13 relative.
    np.testing.assert_allclose(u, u_ref, rtol=1e-12)
    np.testing.assert_allclose(f, f_ref, atol=1e-11 * np.abs(f_ref).max())
    np.testing.assert_allclose(sxy, sxy_ref, rtol=1e-11)


def test_v0_scales_energy():
    s, box, radii, _ = _config()
    u1, f1, s1 = _jax_efs(s, box, radii, 1.0)
    u2, f2, s2 = _jax_efs(s, box, radii, 100.0)
    np.testing.assert_allclose([u2, s2], [100 * u1, 100 * s1], rtol=1e-13)


def test_shear_stress_is_finite_difference_of_energy():
    """sigma_m = (1/A) dU/dgamma for the affine shear x -> x + gamma y."""
    s, box, radii, _ = _config(shift=3.0)
    r = np.asarray(boxes.cartesian(s, box))
    lx, ly, dx = float(box[0, 0]), float(box[1, 1]), float(box[0, 1])

    def energy(gamma):
        rg = r.copy()
        rg[:, 0] += gamma * rg[:, 1]
        return reference.energy_forces_stress(rg, np.asarray(radii), lx, ly, dx + gamma * ly)[0]

    h = 1e-5
    fd = (energy(h) - energy(-h)) / (2 * h) / (lx * ly)
    _, _, sxy = _jax_efs(s, box, radii)
    # Central difference error ~ h^2 U''' / A, roundoff ~ eps U / (h A): both < 1e-8.
    np.testing.assert_allclose(sxy, fd, rtol=1e-6)


def test_translation_invariance():
    s, box, radii, _ = _config()
    u0, f0, s0 = _jax_efs(s, box, radii)
    moved = jnp.mod(s + jnp.array([0.123, 0.456]), 1.0)
    u1, f1, s1 = _jax_efs(moved, box, radii)
    np.testing.assert_allclose([u1, s1], [u0, s0], rtol=1e-12)
    np.testing.assert_allclose(f1, f0, atol=1e-11 * np.abs(f0).max())


def test_remap_by_lx_changes_nothing():
    lengths = jnp.array([30.0, 30.0])
    s, _, radii, _ = _config(n=60)
    shift = jnp.asarray(20.0)  # > l_x / 2: remapped to -10
    stretch = jnp.ones(2)
    box = boxes.box_matrix(lengths, shift, stretch)
    s2, shift2, wraps, k = boxes.remap(s, shift, jnp.zeros((), jnp.int32), lengths)
    assert int(k) == 1 and int(wraps) == 1 and float(shift2) == pytest.approx(-10.0)
    box2 = boxes.box_matrix(lengths, shift2, stretch)
    np.testing.assert_allclose(
        np.asarray(boxes.fractional(boxes.cartesian(s, box), box2)), np.asarray(s2), atol=1e-12
    )
    u0, f0, sxy0 = _jax_efs(s, box, radii)
    u1, f1, sxy1 = _jax_efs(s2, box2, radii)
    np.testing.assert_allclose([u1, sxy1], [u0, sxy0], rtol=1e-12)
    np.testing.assert_allclose(f1, f0, atol=1e-11 * np.abs(f0).max())
    assert float(boxes.strain(shift2, wraps, lengths)) == pytest.approx(20.0 / 30.0)


def test_neighbor_list_equals_all_pairs_through_a_cycle(small):
    """At every increment of a cycle (box changes, rebuilds, remaps) the list misses nothing."""
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.004, delta=0.12)
    phases = np.asarray(schedules.breathing_phases(scene.increments))
    radii = np.asarray(packing.radii)
    for phase in [0.0, *phases]:
        state, nb, info, steps, status = protocol.relax_state(
            scene, state, packing, params, nb, phase
        )
        assert status == 0
        scale = jnp.asarray(1.0 + 0.12 * phase)
        box = boxes.box_matrix(
            packing.lengths, state.shift, boxes.deformation(scale, scene.direction)
        )
        r = np.asarray(boxes.cartesian(state.s, box))
        u_ref, f_ref, sxy_ref = reference.energy_forces_stress(
            r, radii, float(box[0, 0]), float(box[1, 1]), float(box[0, 1])
        )
        u = float(disks.energy_on(state.s, nb.nbrs, box, packing.radii))
        np.testing.assert_allclose(u, u_ref, rtol=1e-12)
        # Equilibrium: the all-pairs forces vanish and the all-pairs stress is sigma.
        assert np.abs(f_ref).max() < 10 * float(params.force_tol)
        assert abs(sxy_ref - float(params.sigma)) < 10 * float(params.stress_tol)


@pytest.mark.parametrize("kernel", ["native", "xla"])
@pytest.mark.parametrize("shift", [0.0, 7.3, -12.0])
def test_closed_form_gradients_equal_autodiff(shift, kernel):
    """disks.energy_and_gradients (what the solvers use: the compiled kernel on the CPU, the
    XLA version elsewhere) against jax.grad of jax-md's energy."""
    from jaxcreep import native

    s, box, radii, _ = _config(shift=shift)
    nb = disks.allocate_neighbors(s, box, box, disks.ListLayout(5.0))
    u_ad, (g_s_ad, g_box_ad) = jax.value_and_grad(disks.energy_on, argnums=(0, 2))(
        s, nb, box, radii, 2.5
    )
    if kernel == "native" and not native.available(s.dtype, nb.idx.dtype):
        pytest.skip("the compiled kernels are not built here")
        u, g_s, g_box = jax.jit(disks.energy_and_gradients)(s, nb, box, radii, 2.5)
    else:
        u, g_s, g_box = disks._pairs_xla(s, nb.idx, box, radii, 2.5)
    assert float(u_ad) > 1.0
    # Same sums in another order: float64 round-off of O(100) terms.
    np.testing.assert_allclose(float(u), float(u_ad), rtol=1e-13)
    np.testing.assert_allclose(g_s, g_s_ad, rtol=0, atol=1e-12 * float(jnp.abs(g_s_ad).max()))
    np.testing.assert_allclose(g_box, g_box_ad, rtol=0, atol=1e-12 * float(jnp.abs(g_box_ad).max()))


def test_pressure_is_the_numpy_virial(small):
    """The pair virial pressure P = -(1/2A) sum V'(d) d of a state held at sigma in a sheared,
    deformed box: the XLA forces' Info, the engine's (where built) and the sum of the
    per-disk shares (disks.pair_virials) against the all-pairs numpy sum."""
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.004, delta=0.1)
    out = protocol.relax_at(scene, state, nb, packing, params, 0.5)
    assert int(out.status) == 0
    box = boxes.box_matrix(packing.lengths, out.x.shift, boxes.deformation(jnp.asarray(1.05)))
    r = np.asarray(boxes.cartesian(out.x.s, box))
    lx, ly, shift = float(box[0, 0]), float(box[1, 1]), float(box[0, 1])
    ref = reference.pressure(r, np.asarray(packing.radii), lx, ly, shift)
    assert 0.05 < ref < 1.0  # a jammed packing, compressed
    xla = scene.system(packing, params, (), 0.5, out.x, False).forces(out.x, out.aux, True)[1]
    # float64 sums of O(300) terms of O(0.1): 1e-12 relative.
    np.testing.assert_allclose(float(xla.pressure), ref, rtol=1e-12)
    if native.available("float64", "int32"):
        np.testing.assert_allclose(float(out.info.pressure), ref, rtol=1e-12)
    w = disks.pair_virials(out.x.s, out.aux.nbrs, box, packing.radii)
    np.testing.assert_allclose(float(jnp.sum(w)) / (lx * ly), ref, rtol=1e-12)


@requires_native
def test_native_kernel_derivative_and_batch_equal_the_xla_version():
    """The compiled kernel's custom_vjp (for jax.grad through the solver) and its vmap rule
    (one call per replica) against the XLA version."""
    s, box, radii, _ = _config(shift=7.3)
    nb = disks.allocate_neighbors(s, box, box, disks.ListLayout(5.0))

    def loss(fn):
        return lambda s, box: sum(jnp.sum(jnp.sin(a)) for a in fn(s, box))

    native = loss(lambda s, box: disks.energy_and_gradients(s, nb, box, radii, 2.5))
    xla = loss(lambda s, box: disks._pairs_xla(s, nb.idx, box, radii, 2.5))
    for a, b in zip(jax.grad(native, (0, 1))(s, box), jax.grad(xla, (0, 1))(s, box), strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10 * float(jnp.abs(b).max()))
    batch = jnp.stack([s, jnp.roll(s, 1, axis=0)])
    out = jax.vmap(lambda q: disks.energy_and_gradients(q, nb, box, radii, 2.5))(batch)
    for k in range(2):
        one = disks.energy_and_gradients(batch[k], nb, box, radii, 2.5)
        for a, b in zip(out, one, strict=True):
            np.testing.assert_array_equal(a[k], b)


def test_largest_hessian_eigenvalue_matches_dense():
    """Power iteration on Hessian-vector products against numpy's eigvalsh of the full Hessian."""
    from jaxcreep import hessian

    s, box, radii, _ = _config(n=40, shift=3.0)
    nb = disks.allocate_neighbors(s, box, box, disks.ListLayout(5.0))
    inv = boxes.inverse(box)
    dense = jax.hessian(lambda r: disks.energy_on(r @ inv.T, nb, box, radii))(
        boxes.cartesian(s, box)
    )
    eigs = np.linalg.eigvalsh(np.asarray(dense).reshape(80, 80))
    # A random overlapping configuration is no equilibrium: its Hessian has
    # negative eigenvalues, and power iteration finds the largest in magnitude.
    lam_ref = eigs[np.argmax(np.abs(eigs))]
    hvp = hessian.pair_hvp(s, nb, box, radii)
    est = hessian.max_eigenvalue(hvp, s.shape, jax.random.PRNGKey(0), tol=1e-12, max_iter=5000)
    assert bool(est.converged) and abs(lam_ref) > 1.0
    # The Rayleigh quotient converges quadratically in the vector error.
    np.testing.assert_allclose(float(est.value), lam_ref, rtol=1e-8)
    assert abs(float(est.value)) <= abs(lam_ref) * (1 + 1e-12)


def _listed(idx, count, n):
    """The pairs of a native list as a set, checking its layout (i < j, no repeats, empty = n)."""
    idx = np.asarray(idx)
    k = min(int(count), idx.shape[1])
    pairs = [tuple(p) for p in idx[:, :k].T.tolist()]
    assert all(i < j < n for i, j in pairs) and len(set(pairs)) == len(pairs)
    assert np.all(idx[:, k:] == n)
    return set(pairs)


@requires_native
@pytest.mark.parametrize("n", [60, 200])
@pytest.mark.parametrize(
    "shift, stretch", [(0.0, (1.0, 1.0)), (7.3, (1 / 1.1, 1.1)), (-12.0, (1.15, 1 / 1.15))]
)
def test_native_build_lists_exactly_the_pairs_within_reach(n, shift, stretch):
    """The native build against brute force over explicit Lees-Edwards images (tests/reference.py):
    every pair closer than reach_i + reach_j, once; with a uniform reach, jax-md's own list."""
    from jaxcreep import native

    s, box, radii, _ = _config(n=n, shift=shift, stretch=stretch)
    r = np.asarray(boxes.cartesian(s, box))
    lx, ly, dx = float(box[0, 0]), float(box[1, 1]), float(box[0, 1])
    reach = disks.pair_reach(radii, 1.0)
    idx, count = jax.jit(native.build)(s, box, reach, jnp.zeros((2, 20 * n), jnp.int32))
    expect = {(i, j) for i, j, _ in reference.pairs(r, np.asarray(reach), lx, ly, dx)}
    assert len(expect) > 2 * n and _listed(idx, count, n) == expect
    uniform = jnp.full(n, 2.5)
    idx, count = native.build(s, box, uniform, jnp.zeros((2, 20 * n), jnp.int32))
    jaxmd = disks.allocate_neighbors(s, box, box, disks.ListLayout(5.0))
    expect = {tuple(sorted(p)) for p in np.asarray(jaxmd.idx).T.tolist() if p[0] < n}
    assert _listed(idx, count, n) == expect


@requires_native
def test_native_build_overflow_condition_and_batch():
    """Too few slots: the count says so and the list holds the first M pairs of the full list
    (so a regrown list repeats the run); need=False keeps the list; under vmap each replica
    is built only where it needs to be."""
    from jaxcreep import native

    s, box, radii, _ = _config(n=100, shift=3.0)
    reach = disks.pair_reach(radii, 1.0)
    full, total = native.build(s, box, reach, jnp.zeros((2, 2000), jnp.int32))
    short, count = native.build(s, box, reach, jnp.zeros((2, 100), jnp.int32))
    assert int(count) == int(total) > 100
    np.testing.assert_array_equal(short, full[:, :100])
    old = jnp.full((2, 2000), 7, jnp.int32)
    kept, count = jax.jit(native.build)(s, box, reach, old, False)
    assert int(count) == 0
    np.testing.assert_array_equal(kept, old)
    s2 = jnp.stack([s, jnp.roll(s, 1, axis=0)])
    olds = jnp.stack([old, old])
    idx, counts = jax.vmap(native.build, (0, None, None, 0, 0))(
        s2, box, reach, olds, jnp.array([False, True])
    )
    np.testing.assert_array_equal(idx[0], old)
    alone, count = native.build(s2[1], box, reach, old)
    np.testing.assert_array_equal(idx[1], alone)
    assert int(counts[0]) == 0 and int(counts[1]) == int(count) > 0


@requires_native
def test_jax_md_lists_reach_the_same_equilibrium(small, monkeypatch):
    """The fallback (no compiled kernel: jax-md's cell-list build, the XLA pair sums and the
    XLA loop, what a machine without a compiler or a GPU runs) and the native path list other
    pairs in another order but relax to the same state."""
    scene, packing, state, nb = small
    params = scene.make_params(sigma=0.003, delta=0.03)

    def relax(nb):
        return protocol.relax_at(scene, state, nb, packing, params, 1.0)

    native_out = relax(nb)
    monkeypatch.setattr(native, "available", lambda dtype, index_dtype: False)
    fallback_nb = scene.allocate(state, packing, params)
    assert fallback_nb.nbrs.update_fn is not nb.nbrs.update_fn  # jax-md's own list
    fallback = relax(fallback_nb)
    assert fallback.aux.nbrs.idx.shape[1] > 1.3 * nb.nbrs.idx.shape[1]  # a uniform cutoff
    assert int(native_out.status) == int(fallback.status) == 0
    # Both converged to max|F| < 1e-8: equal states to far better than a contact's overlap.
    np.testing.assert_allclose(fallback.x.s, native_out.x.s, rtol=0, atol=1e-8)
    np.testing.assert_allclose(float(fallback.x.shift), float(native_out.x.shift), atol=1e-6)


def test_box_products_equal_matrix_products():
    """boxes.apply, apply_transpose and product (written out for the solver) against numpy's
    matrix products, for tilted, deformed boxes and their inverses, batched too."""
    rng = np.random.default_rng(5)
    v = rng.normal(size=(3, 7, 2))
    for shift in (0.0, 7.3, -12.0):
        a = np.asarray(
            boxes.box_matrix(
                jnp.array([20.0, 25.0]), jnp.asarray(shift), jnp.asarray((0.9, 1 / 0.9))
            )
        )
        b = np.asarray(boxes.inverse(jnp.asarray(a)))
        for m in (a, b):
            np.testing.assert_allclose(
                boxes.apply(jnp.asarray(m), v), v @ m.T, rtol=1e-15, atol=1e-15
            )
            np.testing.assert_allclose(
                boxes.apply_transpose(jnp.asarray(m), v), v @ m, rtol=1e-15, atol=1e-15
            )
        np.testing.assert_allclose(
            boxes.product(jnp.asarray(a - 0.1 * np.triu(a)), jnp.asarray(b)),
            (a - 0.1 * np.triu(a)) @ b,
            rtol=1e-15,
            atol=1e-15,
        )
        batched = jax.vmap(boxes.apply, (None, 0))(jnp.asarray(a), v)
        np.testing.assert_allclose(batched, v @ a.T, rtol=1e-15, atol=1e-15)
