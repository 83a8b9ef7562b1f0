"""Breathing schedules: the quasistatic stages of one expansion/contraction cycle."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
from jax.typing import DTypeLike

if TYPE_CHECKING:
    import numpy as np


def breathing_phases(increments: int, dtype: DTypeLike = jnp.float64) -> jax.Array:
    """Phases lambda of one cycle, 0 -> 1 -> 0 in ``increments`` steps each way.

    Stage k of the first half is ``k / n`` (k = 1..n); the second half runs back
    to exactly 0, so a cycle ends on the undeformed state.

    Args:
      increments: n, quasistatic increments per half cycle (static).
      dtype: float dtype.

    Returns:
      Array (2 n,); the last entry is 0.
    """
    k = jnp.concatenate([jnp.arange(1, increments + 1), jnp.arange(increments - 1, -1, -1)])
    return (k / increments).astype(dtype)


def breathing_scales(delta: float | jax.Array, increments: int) -> jax.Array:
    """Scale factors ``1 + Delta lambda`` of one cycle (see :func:`breathing_phases`).

    Args:
      delta: breathing amplitude Delta (> -1), traced scalar.
      increments: n (static).

    Returns:
      Array (2 n,) of scales; the last entry is 1.
    """
    return 1.0 + delta * breathing_phases(increments, jnp.result_type(delta))


def depth_profile(
    y: jax.Array | np.ndarray,
    delta0: float | jax.Array | np.ndarray,
    y0: float | jax.Array | np.ndarray,
    surface: float | jax.Array | np.ndarray,
) -> jax.Array:
    """Breathing amplitude Delta(y): Delta0 at the surface, linear to 0 at y0, 0 below.

    Args:
      y: heights, any shape.
      delta0: amplitude at the free surface.
      y0: height where the amplitude reaches 0 (y0 < surface).
      surface: height of the free surface.

    Returns:
      Delta(y), the shape of ``y``.
    """
    return jnp.multiply(delta0, jnp.clip((y - y0) / (surface - y0), 0.0, 1.0))
