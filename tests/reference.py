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
