"""The Lees-Edwards box: tilt, area-preserving deformation, remapping, strain, stress.

The box matrix is upper triangular, ``B = D @ [[l_x0, shift], [0, l_y0]]``
with ``D = diag(a_x, a_y)``, ``a_x a_y = 1`` the breathing deformation. Real
positions are ``r = B @ s`` for fractional ``s``; the periodic image across
the y boundary is offset by ``B[0, 1]`` in x (a Lees-Edwards shift).

``shift`` is kept in the reference (undeformed) frame, so the box at any
stage of a cycle is a pure function of ``(shift, D)``; on a square box
(``D = 1``) it is the paper's delta and the strain is ``shift / l_y0``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

#: Deformation direction of the first half cycle: x shrinks by 1 + Delta and y grows
#: (the paper's model of swelling particles), or the opposite.
DIRECTIONS = ("compress_x", "stretch_x")


def deformation(scale: jax.Array, direction: str = "compress_x") -> jax.Array:
    """Area-preserving stretch factors (a_x, a_y) of a breathing stage.

    Args:
      scale: 1 + Delta(t), scalar, >= 1 during a cycle.
      direction: ``"compress_x"``: ``l_x / scale, l_y * scale``;
        ``"stretch_x"``: ``l_x * scale, l_y / scale``.

    Returns:
      Array (2,) with a_x a_y = 1.
    """
    if direction == "compress_x":
        return jnp.stack([1.0 / scale, scale])
    if direction == "stretch_x":
        return jnp.stack([scale, 1.0 / scale])
    raise ValueError(f"direction must be one of {DIRECTIONS}, got {direction!r}")


def box_matrix(lengths: jax.Array, shift: jax.Array, stretch: jax.Array) -> jax.Array:
    """Box matrix of a Lees-Edwards box.

    Args:
      lengths: reference side lengths (l_x0, l_y0), shape (2,).
      shift: reference-frame Lees-Edwards shift, scalar.
      stretch: deformation (a_x, a_y), shape (2,).

    Returns:
      ``[[a_x l_x0, a_x shift], [0, a_y l_y0]]``, shape (2, 2).
    """
    zero = jnp.zeros_like(shift)
    ref = jnp.stack([jnp.stack([lengths[0], shift]), jnp.stack([zero, lengths[1]])])
    return stretch[:, None] * ref


def remap_count(shift: jax.Array, lengths: jax.Array) -> jax.Array:
    """Multiples k of l_x0 to remove so that the shift lies in [-l_x0/2, l_x0/2]."""
    return jnp.round(shift / lengths[0])


def relabel(s: jax.Array, k: jax.Array) -> jax.Array:
    """Fractional coordinates of the same real positions after the shift loses k l_x0.

    A shift changed by ``k l_x0`` describes the same periodic lattice: the
    fractional x coordinates absorb it as ``s_x -> s_x + k s_y`` (mod 1).

    Args:
      s: fractional positions, shape (N, 2).
      k: number of l_x0 removed from the shift (scalar, float).

    Returns:
      Fractional positions in [0, 1), shape (N, 2).
    """
    s = s.at[:, 0].add(k * s[:, 1])
    return s - jnp.floor(s)


def remap(
    s: jax.Array, shift: jax.Array, wraps: jax.Array, lengths: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Bring the shift into [-l_x0/2, l_x0/2] without changing the lattice.

    ``wraps`` counts the multiples removed, so the unwrapped shift is
    ``shift + wraps * l_x0``.

    Args:
      s: fractional positions, shape (N, 2).
      shift: reference-frame shift, scalar.
      wraps: int32 count of l_x0 already removed.
      lengths: (l_x0, l_y0).

    Returns:
      (s, shift, wraps, k) describing the same real configuration; k is the
      number of l_x0 removed now.
    """
    k = remap_count(shift, lengths)
    return relabel(s, k), shift - k * lengths[0], wraps + k.astype(wraps.dtype), k


def strain(shift: jax.Array, wraps: jax.Array, lengths: jax.Array) -> jax.Array:
    """Unwrapped strain epsilon = delta / l_y on the square (reference) box."""
    return (shift + wraps.astype(shift.dtype) * lengths[0]) / lengths[1]


def shear_stress(grad_box: jax.Array, box: jax.Array) -> jax.Array:
    """sigma_m = (1/A) dU/dgamma for the affine shear x -> x + gamma y.

    Under that shear ``B[0, 1]`` grows by ``gamma l_y``, so
    ``dU/dgamma = l_y dU/dB01`` and ``sigma_m = dU/dB01 / l_x``.

    Args:
      grad_box: dU/dB at fixed fractional positions, shape (2, 2).
      box: box matrix, shape (2, 2).

    Returns:
      sigma_m, scalar (units V0 / r_min^2 ... energy per area).
    """
    return grad_box[0, 1] / box[0, 0]


def pressure(grad_box: jax.Array, box: jax.Array) -> jax.Array:
    """P = -(1/2A) sum_pairs V'(d) d, the pair virial pressure.

    With ``dU/dB = sum_pairs dV/dr (x) wrap(s_i - s_j)`` at fixed fractional
    positions, ``sum_pairs V'(d) d = sum_pairs dV/dr . r = sum_ab (dU/dB)_ab B_ab``.

    Args:
      grad_box: dU/dB at fixed fractional positions, shape (2, 2).
      box: upper-triangular box matrix, shape (2, 2); A = B00 B11.

    Returns:
      P, scalar (V0 / r_min^2 units, positive under compression).
    """
    virial = grad_box[0, 0] * box[0, 0] + grad_box[0, 1] * box[0, 1] + grad_box[1, 1] * box[1, 1]
    return -virial / (2.0 * box[0, 0] * box[1, 1])


def inverse(box: jax.Array) -> jax.Array:
    """Inverse of an upper-triangular 2x2 box matrix, in closed form.

    Cheaper inside the solver loop than ``jnp.linalg.inv`` (a LAPACK call per
    step on CPU) and exact for the triangular form.
    """
    a, b, c = box[0, 0], box[0, 1], box[1, 1]
    zero = jnp.zeros_like(a)
    return jnp.stack([jnp.stack([1.0 / a, -b / (a * c)]), jnp.stack([zero, 1.0 / c])])


def apply(m: jax.Array, v: jax.Array) -> jax.Array:
    """``m @ v`` for every row vector of ``v`` (``v @ m.T``), m upper triangular (2, 2).

    Written out element by element: under ``vmap`` XLA:CPU lowers the matrix
    product to a batched dot that costs 3x these passes (measured at 16 x 500).

    Args:
      m: upper-triangular matrix, shape (2, 2).
      v: vectors, shape (..., 2).

    Returns:
      Shape (..., 2).
    """
    return jnp.stack([m[0, 0] * v[..., 0] + m[0, 1] * v[..., 1], m[1, 1] * v[..., 1]], -1)


def apply_transpose(m: jax.Array, v: jax.Array) -> jax.Array:
    """``m.T @ v`` for every row vector of ``v`` (``v @ m``), m upper triangular (2, 2)."""
    return jnp.stack([m[0, 0] * v[..., 0], m[0, 1] * v[..., 0] + m[1, 1] * v[..., 1]], -1)


def product(a: jax.Array, b: jax.Array) -> jax.Array:
    """``a @ b`` of two upper-triangular (2, 2) matrices, element by element (see :func:`apply`)."""
    zero = jnp.zeros_like(a[0, 0])
    return jnp.stack(
        [
            jnp.stack([a[0, 0] * b[0, 0], a[0, 0] * b[0, 1] + a[0, 1] * b[1, 1]]),
            jnp.stack([zero, a[1, 1] * b[1, 1]]),
        ]
    )


def cartesian(s: jax.Array, box: jax.Array) -> jax.Array:
    """Real positions r = B s, shape (N, 2)."""
    return apply(box, s)


def fractional(r: jax.Array, box: jax.Array) -> jax.Array:
    """Fractional positions s = B^{-1} r wrapped into [0, 1), shape (N, 2)."""
    s = apply(inverse(box), r)
    return s - jnp.floor(s)
