"""Independent plain-numpy references: all pairs, explicit Lees-Edwards images."""

import itertools

import numpy as np


def lattice(lx, ly, shift):
    """Lattice vectors of a Lees-Edwards box: (l_x, 0) and (shift, l_y)."""
    return np.array([lx, 0.0]), np.array([shift, ly])


def pairs(r, radii, lx, ly, shift):
    """Every overlapping (i, j, image) with i < j or a self image, by brute force over images.

    Returns:
      list of (i, j, d_vec) with d_vec = r_i - (r_j + image), |d_vec| < R_i + R_j.
    """
    a1, a2 = lattice(lx, ly, shift)
    out = []
    n = len(r)
    for i in range(n):
        for j in range(i + 1, n):
            for kx, ky in itertools.product(range(-2, 3), range(-2, 3)):
                d = r[i] - (r[j] + kx * a1 + ky * a2)
                if np.linalg.norm(d) < radii[i] + radii[j]:
                    out.append((i, j, d))
    return out


def energy_forces_stress(r, radii, lx, ly, shift, v0=1.0):
    """U, forces (N, 2), and sigma_xy = (1/A) sum V'(d) x y / d, all pairs.

    V = v0 (d - R_i - R_j)^2 for d < R_i + R_j.
    """
    u = 0.0
    f = np.zeros_like(r)
    sxy = 0.0
    for i, j, dv in pairs(r, radii, lx, ly, shift):
        d = np.linalg.norm(dv)
        sig = radii[i] + radii[j]
        u += v0 * (d - sig) ** 2
        dvdd = 2 * v0 * (d - sig)
        fij = -dvdd * dv / d
        f[i] += fij
        f[j] -= fij
        sxy += dvdd * dv[0] * dv[1] / d
    return u, f, sxy / (lx * ly)


def slope_forces(r, radii, frozen, lx, gx, gy, v0=1.0, mass_radii=None, wall_stiffness=10.0):
    """Forces on the disks of a slope: pairs (periodic in x only), wall at y = 0, gravity.

    ``radii`` are the current (breathing) radii of the contacts and the wall;
    the weights use ``mass_radii`` (default: the same radii).

    Returns:
      (forces (N, 2) with frozen disks set to 0, pair forces exerted by frozen
      disks on mobile ones summed (2,), wall force on mobile disks summed (2,)).
    """
    n = len(r)
    f = np.zeros_like(r)
    from_buffer = np.zeros(2)
    for i in range(n):
        for j in range(i + 1, n):
            base = r[i] - r[j]
            base[0] -= lx * np.round(base[0] / lx)  # unwrapped x may differ by many l_x
            for kx in (-1, 0, 1):
                d = base - np.array([kx * lx, 0.0])
                dist = np.linalg.norm(d)
                sig = radii[i] + radii[j]
                if dist < sig:
                    fij = 2 * v0 * (sig - dist) * d / dist
                    f[i] += fij
                    f[j] -= fij
                    if frozen[j] and not frozen[i]:
                        from_buffer += fij
                    if frozen[i] and not frozen[j]:
                        from_buffer -= fij
    wall = np.where(r[:, 1] < radii, 2 * wall_stiffness * v0 * (radii - r[:, 1]), 0.0)
    f[:, 1] += wall
    mass = np.pi * (radii if mass_radii is None else mass_radii) ** 2
    f[:, 0] += mass * gx
    f[:, 1] -= mass * gy
    f[frozen] = 0.0
    wall_mobile = np.array([0.0, wall[~frozen].sum()])
    return f, from_buffer, wall_mobile


def pressure(r, radii, lx, ly, shift, v0=1.0):
    """P = -(1/2A) sum_pairs V'(d) d over every overlapping pair (all images)."""
    total = 0.0
    for i, j, dv in pairs(r, radii, lx, ly, shift):
        d = np.linalg.norm(dv)
        total += 2 * v0 * (d - radii[i] - radii[j]) * d
    return -total / (2 * lx * ly)


def slope_virials(r, radii, lx, v0=1.0):
    """Per-disk shares w_i = -(1/4) sum_j V'(d_ij) d_ij of a strip periodic in x only (the
    2D virial's 1/2, and half of each pair to each disk)."""
    w = np.zeros(len(r))
    for i in range(len(r)):
        for j in range(i + 1, len(r)):
            base = r[i] - r[j]
            base[0] -= lx * np.round(base[0] / lx)  # unwrapped x may differ by many l_x
            for kx in (-1, 0, 1):
                d = np.linalg.norm(base - np.array([kx * lx, 0.0]))
                if d < radii[i] + radii[j]:
                    term = -0.5 * v0 * (d - radii[i] - radii[j]) * d
                    w[i] += term
                    w[j] += term
    return w
